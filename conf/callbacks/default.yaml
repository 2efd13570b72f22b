checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.run_dir}/checkpoints
  filename: "best-{step:06d}"
  monitor: ${method.monitor}
  mode: min
  save_top_k: 1
  save_last: true
  auto_insert_metric_name: false
  enable_version_counter: false   # both checkpoint callbacks write the one last.ckpt
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
# Exact resume: last.ckpt every N training steps as well (a run killed at any point loses at most
# N steps), holding the main process's random generator states (md4all.callbacks.ExactResume,
# which also corrects Lightning's resume of checkpoints written at an epoch's end).
last_every_n_steps:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.run_dir}/checkpoints
  save_top_k: 0
  save_last: true
  every_n_train_steps: 100
  enable_version_counter: false
exact_resume:
  _target_: md4all.callbacks.ExactResume
# last.ckpt once more when training ends (max_steps, max_epochs or max_time), so that it is the
# end of training even between two periodic saves: what a DD teacher and an evaluation read.
last_at_train_end:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.run_dir}/checkpoints
  save_top_k: 0
  save_last: true
  every_n_epochs: 0               # no other trigger: only ModelCheckpoint.on_train_end saves
  enable_version_counter: false
# Sample pictures after every validation and test: per condition the first N clean key frames,
# input | predicted disparity | LiDAR GT, in samples/{val,test}_step*.png (0: none).
samples:
  _target_: md4all.methods.samples.SamplePictures
  images_per_condition: 2
