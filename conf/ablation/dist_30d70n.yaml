# @package _global_
# Distribution study (RobotCar): md4all-DD with x = 0.7 night translations (30d70n).
# Needs the baseline: teacher=<baseline run folder or .ckpt>.
defaults:
  - override /method: dd
  - override /mixing: night
mixing:
  x: 0.7
model:
  normalizer:
    mode: daytime
