# @package _global_
# A5 — A4 + heavy noise on 50 % of the inputs, losses on the clean frames.
defaults:
  - override /method: baseline
  - override /augmentation: noise
