# @package _global_
# Sweep row A14 (md4all-DD): ablation A14, distilling the sweep's teacher (sweep.teacher).
defaults:
  - override /ablation: A14
method:
  teacher: ${sweep.teacher}
