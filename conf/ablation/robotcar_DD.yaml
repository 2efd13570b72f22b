# @package _global_
# RobotCar table: md4all-DD dT(n), x = 50 %, no noise ("w/ LiDAR scaling": the *_med metrics).
# Needs the RobotCar baseline: teacher=<robotcar_baseline run folder or .ckpt>.
defaults:
  - override /method: dd
  - override /mixing: night
model:
  normalizer:
    mode: daytime
