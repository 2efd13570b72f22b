# @package _global_
# Sweep row A15 (md4all-DD): ablation A15, distilling the sweep's teacher (sweep.teacher).
defaults:
  - override /ablation: A15
method:
  teacher: ${sweep.teacher}
