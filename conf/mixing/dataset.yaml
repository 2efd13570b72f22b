# Every translation the dataset provides (dataset.translations), x = |C|/(|C|+1):
# nuScenes / synthetic: night + rain (66 %), RobotCar: night (50 %).
defaults:
  - none
  - _self_
conditions: ${dataset.translations}
