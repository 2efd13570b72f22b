# @package _global_
# Sweep row A7: ablation A7.
defaults:
  - override /ablation: A7
