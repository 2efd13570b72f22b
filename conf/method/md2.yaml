# Monodepth2 (no velocity supervision): scale-ambiguous, evaluated with per-image median scaling.
defaults:
  - baseline
  - _self_
loss:
  velocity_weight: 0.0
monitor: val/day-clear/abs_rel_med
