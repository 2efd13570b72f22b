# The small ResNet of the synthetic world (ARCHITECTURE.md §5), selected by dataset=synthetic
# (conf/model/resnet18.yaml): one BasicBlock per stage, widths 32-32-64-128-256, and the three
# initialisation switches that make it learn in minutes.
encoder:
  weights: null                 # no ImageNet file fits these widths: always from scratch
  stage_widths: [32, 32, 64, 128, 256]
  blocks_per_stage: [1, 1, 1, 1]
disp_bias_init: -4.6            # about 9 m everywhere at the start
pose:
  translation_scale: 1.0
  translation_bias: [0.0, 0.0, -0.8]   # a forward-motion prior of 0.8 m per frame
