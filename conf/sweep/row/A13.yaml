# @package _global_
# Sweep row A13 (md4all-DD): ablation A13, distilling the sweep's teacher (sweep.teacher).
defaults:
  - override /ablation: A13
method:
  teacher: ${sweep.teacher}
