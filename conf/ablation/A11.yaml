# @package _global_
# A11 — ADa + day distillation on the translated inputs, the self-supervised losses kept for the
# easy inputs. Needs A4's checkpoint as teacher: teacher=<A4 run folder or .ckpt>.
defaults:
  - override /method: dd
  - override /augmentation: noise
  - override /mixing: night_rain
method:
  easy_loss:
    _target_: md4all.losses.self_supervised.SelfSupervisedLoss
    photometric_weight: 1.0
    smoothness_weight: 1.0e-3
    velocity_weight: 0.02
model:
  normalizer:
    mode: daytime
