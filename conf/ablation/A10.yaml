# @package _global_
# A10 = ADa — md4all-AD dT(nr): night and rain translations, x = 66 %.
defaults:
  - override /method: baseline
  - override /augmentation: noise
  - override /mixing: night_rain
model:
  normalizer:
    mode: daytime
