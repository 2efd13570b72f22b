# Evaluation config: python -m md4all.evaluate checkpoint=PATH dataset=synthetic
# The model and method come from the checkpoint; evaluation never mixes or augments.
defaults:
  - _self_
  - paths: default
  - profile: default
  - mixing: none
  - augmentation: none
  - data: default
  - trainer: default
  - dataset: synthetic
  - optional preset: ${dataset}   # the dataset's loaders (conf/preset/)
  - logger: none
  - callbacks: none
  - hydra: default
  - optional local: default

task_name: evaluate
seed: 42
checkpoint: ???
# Which split to evaluate: val or test.
split: val
# Also report the best single constant depth (the constant minimising abs_rel on this split).
reference_constant: false
# The evaluation protocol (spec §10). Every mode is computed: raw, pp (flip post-processed),
# med (per-image median scaling) and pp_med, for each cap, per condition group; metrics.json keys
# are {mode}/{cap}m/{group}/{metric} (plus the short raw/_med keys at dataset.eval.max_depth).
eval:
  # Which checkpoint of a run folder: last (the end of training, default) or best (the best by
  # method.monitor on the val split; on nuScenes the split the tables report: optimistic).
  # Written to checkpoint.json beside metrics.json; the table reports show it per row.
  checkpoint: last
  # GT caps in metres evaluated in one pass, e.g. eval.caps=[40,50,60,80]; null: the dataset's
  # dataset.eval.max_depth only (which is always evaluated).
  caps: null
  # Also the flip post-processed modes (pp, pp_med): a second forward pass per batch.
  flip: true
  # Test-time normalisation instead of the depth net's own, e.g. eval.normalization={mode:dataset}
  # ("without time-dependent normalisation": ablation A15, the nuScenes test table); null: its own.
  normalization: null
  # Modes printed per cap (all modes are written to metrics.json).
  print_modes: [raw, pp, med, pp_med]
  # Temporal consistency (md4all.eval.sequences): stream the split's frame sequences through
  # the pose-guided fusion of md4all.temporal and write temporal.md/json, per-frame vs fused
  # depth with TCE and flicker per condition (datasets whose items know their previous frame).
  temporal: false
  # Its weights (md4all.temporal.FusionOptions: the same defaults, a test keeps them equal).
  fusion:
    prior_weight: 0.8       # a neighbour's depth's weight where depth and colour agree
    depth_tolerance: 0.3    # relative depth disagreement at which that weight falls to 1/e
    photo_tolerance: 0.3    # mean abs RGB error (0..1) at which it falls to 1/e
    pose_downscale: 4       # the pose net sees both frames shrunk by this factor
    lag: 1                  # 1: the next frame's depth too (a frame's depth comes a frame late)
    pose_every: 2           # the pose net on every n-th frame pair, constant velocity between
  # The fusion's pose net: null = the checkpoint's own, else its DD teacher's.
  pose_checkpoint: null
  # The corruption benchmark (md4all.eval.robustness): names=[all] (the 18 of KITTI-C) or a list
  # evaluates the clean split and every corruption at every severity, each key frame corrupted
  # at its original resolution (seeded per frame); writes corruptions.json/md/tex/png.
  corruptions:
    names: null             # null: off; [all] or e.g. [fog, dark]
    severities: [1, 2, 3, 4, 5]
    frames: null            # evenly spaced key frames per pass (null: the whole split)
    condition: null         # only frames of this condition, e.g. day-clear (clean images)
    median_scaling: false   # score median-scaled depth (self-supervised rows without scale)
    seed: 0
    baseline: null          # a baseline's corruptions.json (or its run folder): CE and mCE
