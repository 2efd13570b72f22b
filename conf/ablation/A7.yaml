# @package _global_
# A7 — A6 without translated pose inputs (the pose net always sees the easy frames).
defaults:
  - override /method: baseline
  - override /augmentation: noise
  - override /mixing: night
mixing:
  translate_targets: true
model:
  normalizer:
    mode: daytime
