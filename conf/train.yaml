# Primary training config: python -m md4all.train method=baseline dataset=synthetic
# Each group sets only its own keys: dataset (reader, splits, statistics, evaluation caps),
# data (the DepthDataModule), model (the networks), method (the LightningModule and its loss),
# trainer (lightning.Trainer's keys only). A paper row is ablation=<row> (conf/ablation/).
defaults:
  - _self_
  - paths: default
  - profile: default
  - weights: imagenet      # ImageNet encoder files (conf/weights/); weights=none: from scratch
  - model: resnet18
  - method: baseline
  - mixing: none
  - augmentation: none
  - data: default
  - trainer: default
  - dataset: synthetic
  # The CPU-sized choices of a dataset (conf/preset/<dataset>.yaml; only synthetic has one):
  # schedule and loaders; the networks' sizes per dataset are in conf/model/size/.
  - optional preset: ${dataset}
  - ablation: null         # one row of the paper's ablation tables, e.g. ablation=A8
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
# The baseline a distillation method (method=dd) distils: its run folder or a .ckpt file.
teacher: null
# The foundation teacher of method=dd_foundation: Depth Anything V2 (small / base / large, a hub
# name or a save_pretrained folder) or an md4all run folder used through its relative output.
foundation: null
# md4all's own training switches (everything under trainer: is lightning.Trainer's).
run:
  skip_nonfinite: false    # NaN/Inf loss: false stops the run naming step and samples; true skips the batch (counted)
  # auto: the faster of NCHW and channels_last, timed on a few training steps of this machine
  # and cached (md4all.speed); true/false: fixed. A resumed run keeps its checkpoint's.
  channels_last: auto      # networks and image batches channels_last (faster convolutions on some CPUs)
  compile: false           # torch.compile the trained networks in place (state-dict keys unchanged) and the photometric loss kernels; auto: timed too (~1 min of compiling once)
