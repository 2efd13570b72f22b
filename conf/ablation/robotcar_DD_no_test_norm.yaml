# @package _global_
# RobotCar table: md4all-DD without time-dependent normalisation at test time.
# Needs the RobotCar baseline: teacher=<robotcar_baseline run folder or .ckpt>.
defaults:
  - override /method: dd
  - override /mixing: night
model:
  normalizer:
    mode: daytime
method:
  eval_normalization:
    mode: dataset
