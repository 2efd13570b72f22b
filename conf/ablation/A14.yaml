# @package _global_
# A14 = DDa — md4all-DD dT(nr), the paper's nuScenes model. Needs A4's checkpoint:
# teacher=<A4 run folder or .ckpt>.
defaults:
  - override /method: dd
  - override /augmentation: noise
  - override /mixing: night_rain
model:
  normalizer:
    mode: daytime
