# The AdaBins size the supervised ablation rows use on dataset=robotcar (model=adabins_${dataset}).
defaults:
  - adabins
  - _self_
