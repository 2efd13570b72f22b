# @package _global_
# Sweep row A3: ablation A3.
defaults:
  - override /ablation: A3
