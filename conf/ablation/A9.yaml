# @package _global_
# A9 — ADn without time-dependent normalisation.
defaults:
  - override /method: baseline
  - override /augmentation: noise
  - override /mixing: night
