# @package _global_
# Fully-supervised table, "AdaBins, a: dnr": AdaBins on every condition with the LiDAR GT as it is
# (rain artifacts included). 25 epochs; batch 16 on nuScenes (the dataset config's).
defaults:
  - override /method: supervised
  - override /model: adabins
  - override /mixing: none
  - override /augmentation: none
dataset:
  train_conditions: [day-clear, day-rain, night-clear, night-rain]
data:
  repeat: 1                 # 25 passes over the list (AdaBins' epochs; nuScenes' self-sup: 2)
trainer:
  max_epochs: 25
