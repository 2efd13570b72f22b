# Monodepth2 networks with a ResNet-18 encoder (spec §6), Monodepth2's initialisation.
# ImageNet weights: weights.resnet18 (conf/weights/; real data: torchvision's file by default).
# A dataset's network size, if it has one, is conf/model/size/resnet18_<dataset>.yaml.
defaults:
  - _self_
  - optional size@_here_: resnet18_${dataset}
encoder:
  num_layers: 18
  stage_widths: [64, 64, 128, 256, 512]
  blocks_per_stage: null
  weights: ${weights.resnet18}
min_depth: 0.1
max_depth: 80.0
disp_bias_init: null            # synthetic: -4.6 (about 9 m everywhere at start)
pose:
  rotation_mode: euler
  rotation_scale: 0.01
  translation_scale: 0.01       # synthetic: 1.0
  translation_bias: [0.0, 0.0, 0.0]   # synthetic: [0, 0, -0.8] m/frame (forward motion prior)
# Input normalisation (spec §5.6): "dataset" (0.45/0.225) or md4all's time-dependent "daytime"
# with the dataset's day/night statistics (python -m md4all.data stats computes them).
normalizer:
  _target_: md4all.models.normalization.InputNormalizer
  mode: dataset
  dataset_stats: [0.45, 0.225]
  day_stats: ${dataset.normalization.day}
  night_stats: ${dataset.normalization.night}

depth_net:
  _target_: md4all.models.depth_net.DepthNet
  encoder:
    _target_: md4all.models.resnet.ResNetEncoder
    num_layers: ${model.encoder.num_layers}
    num_input_images: 1
    stage_widths: ${model.encoder.stage_widths}
    blocks_per_stage: ${model.encoder.blocks_per_stage}
    weights: ${model.encoder.weights}
  decoder:
    _target_: md4all.models.depth_decoder.DepthDecoder
    num_ch_enc: ${model.encoder.stage_widths}
    disp_bias_init: ${model.disp_bias_init}
  normalizer: ${model.normalizer}
  min_depth: ${model.min_depth}
  max_depth: ${model.max_depth}

pose_net:
  _target_: md4all.models.pose.PoseNet
  encoder:
    _target_: md4all.models.resnet.ResNetEncoder
    num_layers: ${model.encoder.num_layers}
    num_input_images: 2
    stage_widths: ${model.encoder.stage_widths}
    blocks_per_stage: ${model.encoder.blocks_per_stage}
    weights: ${model.encoder.weights}
  decoder:
    _target_: md4all.models.pose.PoseDecoder
    num_ch_enc: ${model.encoder.stage_widths}
    rotation_scale: ${model.pose.rotation_scale}
    translation_scale: ${model.pose.translation_scale}
    translation_bias: ${model.pose.translation_bias}
  normalizer: ${model.normalizer}
  rotation_mode: ${model.pose.rotation_mode}
