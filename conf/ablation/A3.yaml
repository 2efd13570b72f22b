# @package _global_
# A3 — Monodepth2 on day-clear only.
defaults:
  - override /method: md2
