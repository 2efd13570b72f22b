# @package _global_
# Sweep row A2: ablation A2.
defaults:
  - override /ablation: A2
