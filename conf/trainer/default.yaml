# Exactly lightning.Trainer's keys (python -m md4all.train trainer.max_steps=2); md4all's own
# switches are run.* (conf/train.yaml).
_target_: lightning.Trainer
accelerator: auto
devices: 1
precision: 32-true
max_epochs: 20
max_steps: -1
check_val_every_n_epoch: 1
val_check_interval: null
log_every_n_steps: 10
gradient_clip_val: null
accumulate_grad_batches: 1
deterministic: false
benchmark: true
num_sanity_val_steps: 0
enable_progress_bar: true
default_root_dir: ${paths.run_dir}
# Our samplers shard over ranks themselves (md4all.data.sampling): training order and
# augmentations per (seed, epoch, index), val/test without padded duplicates.
use_distributed_sampler: false
# Checkpoints are written atomically (temporary file + rename: a kill during a save never leaves
# a corrupt last.ckpt) and loaded with torch.load(weights_only=True) (md4all.checkpoint_io).
plugins:
  - _target_: md4all.checkpoint_io.AtomicCheckpointIO
