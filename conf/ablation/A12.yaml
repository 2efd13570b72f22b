# @package _global_
# A12 = DDn — md4all-DD dT(n). Needs A4's checkpoint: teacher=<A4 run folder or .ckpt>.
defaults:
  - override /method: dd
  - override /augmentation: noise
  - override /mixing: night
model:
  normalizer:
    mode: daytime
