# @package _global_
# Sweep row A8: ablation A8.
defaults:
  - override /ablation: A8
