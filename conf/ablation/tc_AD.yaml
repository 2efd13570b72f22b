# @package _global_
# tc_AD — not a paper row: md4all-AD dT(nr) (A10) + a temporal consistency term (issue 19): the
# depth of the key input against the depth net's depth of the clean easy next frame, carried
# by the predicted pose (md4all.losses.temporal). Compare with A10 by
#   python -m md4all.evaluate checkpoint=<run> eval.temporal=true
defaults:
  - A10
  - _self_
method:
  temporal_consistency_weight: 0.05
