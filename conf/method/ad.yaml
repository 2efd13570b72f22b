# @package _global_
# md4all-AD as the paper trains it: the baseline's losses on the easy frames while the depth net
# sees every translation of the dataset x % of the time (mixing=dataset), with time-dependent
# normalisation; nuScenes adds heavy noise (augmentation=noise, or ablation=A10).
defaults:
  - /method/baseline@method
  - override /mixing: dataset
model:
  normalizer:
    mode: daytime
