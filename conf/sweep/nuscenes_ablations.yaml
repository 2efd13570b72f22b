# @package _global_
# The nuScenes ablation table (paper appendix, rows A0-A15; experiments/ablations-nuscenes.yaml)
# as one Hydra sweep, one training job per row:
#   python -m md4all.train -m +sweep=nuscenes_ablations teacher=<A4 run folder or .ckpt> \
#       hydra/launcher=slurm_gpu hydra.launcher.partition=<partition>
# Each job selects one row, ablation=<row>; the md4all-DD rows (A11-A15) distil the top-level
# teacher (the A4 baseline), which the other rows ignore. A subset of rows: ablation=A0,A1,A2 on
# the command line (it replaces the list below); rows without DD need no teacher. Every job
# writes its own run folder <hydra.sweep.dir>/<job number>_<row>.
defaults:
  - override /dataset: nuscenes

sweep:
  name: nuscenes_ablations

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      ablation: A0,A1,A2,A3,A4,A5,A6,A7,A8,A9,A10,A11,A12,A13,A14,A15
  sweep:
    # Microseconds: two sweeps started in the same second never share a folder.
    dir: ${paths.output_dir}/sweeps/${sweep.name}/${now:%Y-%m-%d_%H-%M-%S_%f}
    # The job number keeps folders unique when more keys are swept (e.g. seed=0,1); each
    # run's config.yaml holds its full config.
    subdir: ${hydra.job.num}_${hydra:runtime.choices.ablation}
