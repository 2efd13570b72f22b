# md4all's baseline: Monodepth2 losses + weak velocity supervision (metric scale), spec §8–§9.
# md4all-AD is this module with translated inputs (mixing=..., ablation=A10 / robotcar_AD).
defaults:
  - _self_
  - optional schedule@_here_: self_supervised_${dataset}
_target_: md4all.methods.self_supervised.SelfSupervised
loss:
  _target_: md4all.losses.self_supervised.SelfSupervisedLoss
  photometric_weight: 1.0
  smoothness_weight: 1.0e-3
  velocity_weight: 0.02
  ssim_weight: 0.85
  automask: true
  identity_tiebreak: false
  smoothness_scale_weighting: true
  upsample_mode: nearest
  padding_mode: zeros
  kernels: fast         # fast: the hand-fused kernels (measured faster, README Benchmark); reference: the Kornia composition
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 2.0e-4
  weight_decay: 0.0
  fused: true          # one fused kernel per step (CPU and CUDA), same maths
scheduler:
  _target_: torch.optim.lr_scheduler.StepLR
  _partial_: true
  step_size: 5
  gamma: 0.5
scheduler_interval: epoch
flip_probability: 0.5
# Monodepth2's time-ordered pose inputs (inverted for past frames); the authors: false.
pose_temporal_ordering: false
# A temporal consistency term between the key depth and the easy frame +1's, carried by the
# predicted pose (not the paper's; conf/ablation/tc_AD.yaml); 0: off.
temporal_consistency_weight: 0.0
# Evaluation: metric depth (velocity gives scale); the median-scaled numbers are logged too.
eval_min_depth: ${dataset.eval.min_depth}
eval_max_depth: ${dataset.eval.max_depth}
# Test-time normalisation instead of the depth net's own (null: its own; A15: {mode: dataset}).
eval_normalization: null
monitor: val/day-clear/abs_rel
