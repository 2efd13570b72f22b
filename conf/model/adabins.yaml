# AdaBins (spec A.1-A.4): EfficientNet-B5 AdvProp encoder, DecoderBN, mini-ViT, 256 adaptive bins;
# 78,257,328 parameters (encoder 28,340,784). ImageNet weights: weights.efficientnet_b5_ap
# (conf/weights/; real data: the public AdvProp file tf_efficientnet_b5_ap-9e82fae8.pth by default).
# The input must give n_query_channels + 1 .. max_tokens patch tokens on the H/2 x W/2 decoder map
# (nuScenes 576x320 -> 180 tokens).
# A dataset's network size, if it has one, is conf/model/size/adabins_<dataset>.yaml.
defaults:
  - _self_
  - optional size@_here_: adabins_${dataset}
encoder:
  width_multiplier: 1.6
  depth_multiplier: 2.2
  head_channels: null           # round(1280 x width): 2048
  weights: ${weights.efficientnet_b5_ap}
decoder:
  features: 2048
  out_channels: 128
bins:
  n_bins: 256
  n_query_channels: 128
  patch_size: 16
  embedding_dim: 128
  num_heads: 4
  num_layers: 4
  dim_feedforward: 1024
  dropout: 0.1
  regressor_hidden: 256
  max_tokens: 500
  norm: linear
min_depth: 1.0e-3               # the bins' range (AdaBins' min_val / max_val)
max_depth: 80.0
# AdaBins normalises with the ImageNet statistics per channel (spec A.7); md4all's supervised
# variant uses no time-dependent normalisation.
normalizer:
  _target_: md4all.models.normalization.InputNormalizer
  mode: dataset
  dataset_stats: [[0.485, 0.456, 0.406], [0.229, 0.224, 0.225]]
  day_stats: ${dataset.normalization.day}
  night_stats: ${dataset.normalization.night}

depth_net:
  _target_: md4all.models.adabins.AdaBins
  encoder:
    _target_: md4all.models.efficientnet.EfficientNet
    width_multiplier: ${model.encoder.width_multiplier}
    depth_multiplier: ${model.encoder.depth_multiplier}
    head_channels: ${model.encoder.head_channels}
    weights: ${model.encoder.weights}
  normalizer: ${model.normalizer}
  n_bins: ${model.bins.n_bins}
  min_depth: ${model.min_depth}
  max_depth: ${model.max_depth}
  decoder_features: ${model.decoder.features}
  decoder_out_channels: ${model.decoder.out_channels}
  n_query_channels: ${model.bins.n_query_channels}
  patch_size: ${model.bins.patch_size}
  embedding_dim: ${model.bins.embedding_dim}
  num_heads: ${model.bins.num_heads}
  num_layers: ${model.bins.num_layers}
  dim_feedforward: ${model.bins.dim_feedforward}
  dropout: ${model.bins.dropout}
  regressor_hidden: ${model.bins.regressor_hidden}
  max_tokens: ${model.bins.max_tokens}
  norm: ${model.bins.norm}
