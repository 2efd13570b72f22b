# @package _global_
# Fully-supervised table, "md4all-AD all: dnT(r)", the paper's supervised model: half of day-clear
# swapped for its rain translation with the source frame's LiDAR as GT, plus every real night frame
# (night-clear and night-rain: night LiDAR is reliable); real day-rain frames are not trained on.
defaults:
  - override /method: supervised
  - override /model: adabins
  - override /mixing: rain
  - override /augmentation: none
dataset:
  train_conditions: [day-clear, night-clear, night-rain]
data:
  repeat: 1                 # 25 passes over the list (AdaBins' epochs; nuScenes' self-sup: 2)
trainer:
  max_epochs: 25
