# @package _global_
# Sweep row A12 (md4all-DD): ablation A12, distilling the sweep's teacher (sweep.teacher).
defaults:
  - override /ablation: A12
method:
  teacher: ${sweep.teacher}
