# @package _global_
# A8 = ADn — md4all-AD dT(n): losses on the easy day frames only.
defaults:
  - override /method: baseline
  - override /augmentation: noise
  - override /mixing: night
model:
  normalizer:
    mode: daytime
