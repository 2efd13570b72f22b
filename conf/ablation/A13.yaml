# @package _global_
# A13 = DDr — md4all-DD dT(r). Needs A4's checkpoint: teacher=<A4 run folder or .ckpt>.
defaults:
  - override /method: dd
  - override /augmentation: noise
  - override /mixing: rain
model:
  normalizer:
    mode: daytime
