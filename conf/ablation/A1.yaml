# @package _global_
# A1 — Monodepth2 trained on day-clear + real night (dn).
defaults:
  - override /method: md2
dataset:
  train_conditions: [day-clear, night-clear, night-rain]
