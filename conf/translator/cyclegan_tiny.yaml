# A tiny CycleGAN for tests and CPU smoke runs (32-64 px images).
defaults:
  - cyclegan
  - _self_
module:
  ngf: 8
  n_blocks: 2
  ndf: 8
  disc_layers: 2
  pool_size: 4
  n_epochs: 1
  n_epochs_decay: 1
