# @package _global_
# Sweep row A6: ablation A6.
defaults:
  - override /ablation: A6
