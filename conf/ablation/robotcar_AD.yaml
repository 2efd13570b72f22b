# @package _global_
# RobotCar table: md4all-AD dT(n), x = 50 %, time-dependent normalisation, no noise.
# "w/ LiDAR scaling": read the *_med metrics of the same run.
defaults:
  - override /method: baseline
  - override /mixing: night
model:
  normalizer:
    mode: daytime
