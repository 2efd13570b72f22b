# @package _global_
# Sweep row A10: ablation A10.
defaults:
  - override /ablation: A10
