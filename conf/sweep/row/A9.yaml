# @package _global_
# Sweep row A9: ablation A9.
defaults:
  - override /ablation: A9
