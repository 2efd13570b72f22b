# Local parallel sweeps through hydra-joblib-launcher: n_jobs sweep jobs at a time, each in its
# own process (python -m md4all.train -m +sweep=nuscenes_ablations hydra/launcher=local_parallel
# hydra.launcher.n_jobs=4). Every job trains with all the threads torch gives it: with several
# jobs on one machine set OMP_NUM_THREADS (cores / n_jobs). All jobs see the same GPUs.
defaults:
  - joblib
  - _self_

n_jobs: ${oc.decode:${oc.env:MD4ALL_SWEEP_JOBS,2}}
