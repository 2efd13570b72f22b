# The small CPU preset for the synthetic world (ARCHITECTURE.md §5): one BasicBlock per stage,
# widths 32-32-64-128-256, and the three initialisation switches that make it learn in minutes.
defaults:
  - resnet18
  - _self_
encoder:
  weights: null                 # no ImageNet file fits these widths: always from scratch
  stage_widths: [32, 32, 64, 128, 256]
  blocks_per_stage: [1, 1, 1, 1]
disp_bias_init: -4.6
pose:
  translation_scale: 1.0
  translation_bias: [0.0, 0.0, -0.8]
