# @package _global_
# Sweep row A0: ablation A0.
defaults:
  - override /ablation: A0
