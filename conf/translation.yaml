# Translation training (ForkGAN / CycleGAN) on two unpaired folders of images:
#   python -m md4all.translation.train translate.domain_a=DAY_DIR translate.domain_b=NIGHT_DIR \
#     translate.target=night [translator=cyclegan]
# Domain A is the easy condition (day / day-clear), B the adverse one; the A -> B generator makes
# md4all's translations. The run folder gets config.yaml, checkpoints/ (last.ckpt every epoch,
# epochNNN.ckpt every 10), samples/epochNNNN.png and logs/metrics.csv. Resume with
# ckpt_path=<run>/checkpoints/last.ckpt (into a new run folder). trainer.max_steps counts
# optimiser steps: 5 per batch for ForkGAN, 2 for CycleGAN.
defaults:
  - _self_
  - paths: default
  - translator: forkgan
  - logger: csv
  - hydra: default
  - optional local: default

task_name: translation
seed: 42
ckpt_path: null

translate:
  domain_a: ???            # folder of domain-A images (searched recursively)
  domain_b: ???            # folder of domain-B images
  target: null             # the condition of domain B (night, rain), stored in the checkpoint
  load_size: [320, 576]    # [H, W] (md4all: nuScenes 320x576, RobotCar 320x544; port: 286x286)
  crop_size: null          # [h, w] random crop after the resize (port: 256x256)
  source_crop: null        # [top, left, height, width] before the resize (RobotCar: [0, 0, 768, 1280])
  flip: true
  serial_batches: false    # pair A i with B i instead of a random B
  length: null             # items per epoch (null: max(|A|, |B|))
  batch_size: 1
  num_workers: 4
  preview_size: 4          # image pairs in the per-epoch sample grid

# Optional pre-training stage on a second dataset's folders (or .txt image lists), then the
# fine-tuning on translate.domain_a/b from its weights (md4all pre-trains the snow ForkGAN on
# Boreas: python -m md4all.translation.boreas writes clear.txt / snow.txt). Runs in <run>/pretrain/
# and ends in pretrain/checkpoints/pretrained.ckpt; the other translate.* keys are shared.
pretrain:
  domain_a: null           # null: no pre-training stage
  domain_b: null
  source_crop: null        # [top, left, height, width] of the pre-training images (null: none)
  length: null             # items per epoch (null: max(|A|, |B|))
  n_epochs: null           # null: translator.module.n_epochs
  n_epochs_decay: null     # null: translator.module.n_epochs_decay
  max_steps: -1            # optimiser steps of the stage (-1: its epochs decide)

trainer:
  _target_: lightning.Trainer
  accelerator: auto
  devices: 1
  precision: 32-true       # the port trains under AMP: trainer.precision=16-mixed on a GPU
  max_epochs: null         # null: translator.module.n_epochs + n_epochs_decay
  max_steps: -1
  log_every_n_steps: 50
  deterministic: false
  benchmark: true
  num_sanity_val_steps: 0
  enable_progress_bar: true
  default_root_dir: ${paths.run_dir}

callbacks:
  checkpoint:
    _target_: lightning.pytorch.callbacks.ModelCheckpoint
    dirpath: ${paths.run_dir}/checkpoints
    filename: "epoch{epoch:03d}"
    every_n_epochs: 10     # ~1 GB each at full size (nets + Adam states); last.ckpt every epoch
    save_top_k: -1
    save_last: true
    auto_insert_metric_name: false
  lr_monitor:
    _target_: lightning.pytorch.callbacks.LearningRateMonitor
    logging_interval: epoch
