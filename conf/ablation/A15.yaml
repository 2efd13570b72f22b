# @package _global_
# A15 — DDa without time-dependent normalisation at test time (dataset statistics for every
# frame). Needs A4's checkpoint: teacher=<A4 run folder or .ckpt>.
defaults:
  - override /method: dd
  - override /augmentation: noise
  - override /mixing: night_rain
model:
  normalizer:
    mode: daytime
method:
  eval_normalization:
    mode: dataset
