# md4all-DD: distil a frozen day-trained baseline into a depth net fed easy and translated inputs
# (paper §3.1.3, spec §8.5). Required: teacher=PATH, the baseline's .ckpt or run folder
# (the authors use the baseline's last.ckpt, spec §9). The pose net is built but not trained.
# This file is the module only: md4all-DD as the paper trains it also mixes translated inputs and
# uses time-dependent normalisation, i.e. a paper row: ablation=A14 (nuScenes), robotcar_DD.
defaults:
  - _self_
  - optional schedule@_here_: self_supervised_${dataset}
_target_: md4all.methods.distillation.DayDistillation
teacher: ${teacher}              # the top-level key: teacher=<baseline run folder or .ckpt>
teacher_checkpoint: last      # of a teacher run folder: last (the authors', spec §9) or best
loss:
  _target_: md4all.losses.distillation.DistillationLoss
  space: ${profile.distillation_space}   # disparity (authors' code, Q4) or depth (paper Eq. 1)
  scales: null                  # every decoder scale, each at its native resolution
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
eval_min_depth: ${dataset.eval.min_depth}
eval_max_depth: ${dataset.eval.max_depth}
# Test-time normalisation instead of the depth net's own (null: its own; A15: {mode: dataset}).
eval_normalization: null
# The authors' DD monitor: val night abs_rel with flip post-processing (spec §9).
monitor: val/night/abs_rel_pp
val_flip_post_process: true
# Teacher quirks of the authors' code: "train" BN mode (Q5); "student" normaliser (Q6).
teacher_bn_mode: ${profile.teacher_bn_mode}
teacher_normalization: ${profile.teacher_normalization}
# Ablation A11: self-supervised losses for the easy samples, distillation for the translated.
easy_loss: null
pose_temporal_ordering: false   # with easy_loss only
