# @package _global_
# A6 — A5 + translated night (x = 50 %) fed to depth and pose nets, losses on the translated
# frames, time-dependent normalisation (used from A6 on).
defaults:
  - override /method: baseline
  - override /augmentation: noise
  - override /mixing: night
mixing:
  translate_pose: true
  translate_targets: true
model:
  normalizer:
    mode: daytime
