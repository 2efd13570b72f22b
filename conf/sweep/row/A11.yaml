# @package _global_
# Sweep row A11 (md4all-DD): ablation A11, distilling the sweep's teacher (sweep.teacher).
defaults:
  - override /ablation: A11
method:
  teacher: ${sweep.teacher}
