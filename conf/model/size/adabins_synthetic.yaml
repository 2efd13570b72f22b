# The tiny AdaBins of the synthetic world (64x128 inputs), selected by dataset=synthetic
# (conf/model/adabins.yaml): the same architecture with a narrow, shallow EfficientNet, a thin
# decoder and a small mini-ViT (patch 4 on the 32x64 decoder map = 128 tokens, 32 queries, 32 bins).
encoder:
  weights: null                 # no ImageNet file fits this width: always from scratch
  width_multiplier: 0.25
  depth_multiplier: 0.25
  head_channels: 128
decoder:
  features: 256
  out_channels: 32
bins:
  n_bins: 32
  n_query_channels: 32
  patch_size: 4
  embedding_dim: 32
  num_heads: 4
  num_layers: 2
  dim_feedforward: 128
  regressor_hidden: 64
