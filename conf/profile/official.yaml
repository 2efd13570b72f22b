# The authors' code, quirks included (spec §15): reproduces their training and evaluation.
defaults:
  - default
  - _self_
name: official
intrinsics: first
lidar_collision: last
teacher_bn_mode: train
teacher_normalization: student
distillation_space: disparity
mixing_official_order: true
robotcar_intrinsics_height: official
robotcar_filter_full_image: true
robotcar_sdk_interpolation: true
adabins_scalar_max_lr: true
adabins_pp_fusion: ramp
