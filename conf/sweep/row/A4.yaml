# @package _global_
# Sweep row A4: ablation A4.
defaults:
  - override /ablation: A4
