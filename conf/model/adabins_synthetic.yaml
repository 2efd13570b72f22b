# The AdaBins size the supervised ablation rows use on dataset=synthetic (model=adabins_${dataset}).
defaults:
  - adabins_tiny
  - _self_
