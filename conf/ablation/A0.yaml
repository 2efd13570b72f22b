# @package _global_
# A0 — Monodepth2 trained on all conditions (a: dnr), median-scaled evaluation.
defaults:
  - override /method: md2
dataset:
  train_conditions: [day-clear, day-rain, night-clear, night-rain]
