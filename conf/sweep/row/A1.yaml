# @package _global_
# Sweep row A1: ablation A1.
defaults:
  - override /ablation: A1
