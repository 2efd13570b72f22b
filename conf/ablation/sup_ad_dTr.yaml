# @package _global_
# Fully-supervised table, "md4all-AD rain: dT(r)": day-clear, half of it swapped for its rain
# translation (mixing=rain, x = 50 %), the GT always the source frame's LiDAR.
defaults:
  - override /method: supervised
  - override /model: adabins
  - override /mixing: rain
  - override /augmentation: none
dataset:
  train_conditions: [day-clear]
data:
  repeat: 1                 # 25 passes over the list (AdaBins' epochs; nuScenes' self-sup: 2)
trainer:
  max_epochs: 25
