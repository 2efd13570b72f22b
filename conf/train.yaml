# Primary training config: python -m md4all.train method=baseline dataset=synthetic
defaults:
  - _self_
  - paths: default
  - profile: default
  - model: resnet18
  - weights: none          # ImageNet encoder files (conf/weights/); real datasets: imagenet
  - mixing: none
  - method: baseline
  - trainer: default
  - dataset: synthetic
  - augmentation: none
  - ablation: null        # one row of the paper's ablation tables, e.g. ablation=A8
  - logger: csv
  - callbacks: default
  - hydra: default
  - optional local: default

task_name: train
seed: 42
# Resume training from a Lightning checkpoint (e.g. outputs/.../checkpoints/last.ckpt).
ckpt_path: null
# Evaluate the best checkpoint on the test split after training.
test_after_fit: false
