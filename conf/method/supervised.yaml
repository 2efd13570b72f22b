# Fully-supervised AdaBins on the LiDAR GT (spec A.5-A.8; paper §3.2 and its appendix): SILog +
# 0.1 bin Chamfer on the valid LiDAR pixels, AdamW (lr 3.57e-4, weight decay 0.1, encoder at
# lr/10), OneCycle stepped every iteration, gradient-norm clipping 0.1, flip-averaged test.
# Needs an AdaBins model: model=adabins (tiny on dataset=synthetic: conf/model/size/). The train
# split loads the LiDAR GT (md4all.train sets data.train.load_depth for this method).
# The paper's rows (25 epochs, batch 16 on nuScenes) are ablation=sup_all / sup_day / sup_ad_dTr /
# sup_ad_dnTr.
_target_: md4all.methods.supervised.Supervised
loss:
  _target_: md4all.losses.supervised.SupervisedLoss
  variance_focus: 0.85
  scale: 10.0
  chamfer_weight: 0.1
  min_depth: 1.0e-3
  max_depth: null       # no upper GT bound, as AdaBins trains (A.5); a number ignores GT beyond
lr: 3.57e-4
encoder_lr_factor: 0.1
# A.6 quirk: AdaBins' scalar OneCycle max_lr gives the encoder the full lr (profile=official).
scalar_max_lr: ${profile.adabins_scalar_max_lr}
optimizer:
  _target_: torch.optim.AdamW
  _partial_: true
  weight_decay: 0.1
scheduler:
  _target_: md4all.methods.supervised.one_cycle
  _partial_: true
  pct_start: 0.3
  div_factor: 25.0
  final_div_factor: 100.0
  base_momentum: 0.85
  max_momentum: 0.95
scheduler_interval: step
gradient_clip_norm: 0.1
flip_probability: 0.5
eval_min_depth: ${dataset.eval.min_depth}
eval_max_depth: ${dataset.eval.max_depth}
# Test-time normalisation instead of the depth net's own (null: its own).
eval_normalization: null
val_flip_average: false     # AdaBins' online validation: a single prediction
test_flip_average: true     # AdaBins' evaluate.py: mean of the image and its mirror
monitor: val/all/abs_rel
# The protocol's pp modes: mean of the two depths (AdaBins, A.8) or md4all's ramp (official).
pp_fusion: ${profile.adabins_pp_fusion}
