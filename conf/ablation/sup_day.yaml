# @package _global_
# Fully-supervised table, "AdaBins, d": AdaBins on day-clear only.
defaults:
  - override /method: supervised
  - override /model: adabins
  - override /mixing: none
  - override /augmentation: none
dataset:
  train_conditions: [day-clear]
data:
  repeat: 1                 # 25 passes over the list (AdaBins' epochs; nuScenes' self-sup: 2)
trainer:
  max_epochs: 25
