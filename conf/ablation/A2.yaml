# @package _global_
# A2 — Monodepth2 on day-clear + translated night at x = 15 % (the real day/night ratio), the
# translated frames used like real ones: pose input and losses too (needs translated sweeps).
defaults:
  - override /method: md2
  - override /mixing: night
mixing:
  x: 0.15
  translate_pose: true
  translate_targets: true
