# @package _global_
# Sweep row A5: ablation A5.
defaults:
  - override /ablation: A5
