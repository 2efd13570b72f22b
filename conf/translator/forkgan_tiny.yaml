# A tiny ForkGAN for tests and CPU smoke runs (32-64 px images): ngf/ndf 8, 3 residual blocks,
# single-scale 2-layer PatchGANs, a 1-layer domain classifier, 4-image pools, 1 + 1 epochs.
defaults:
  - forkgan
  - _self_
module:
  ngf: 8
  n_blocks: 3
  ndf: 8
  disc_layers: 2
  disc_scales: 1
  classifier_layers: 1
  pool_size: 4
  n_epochs: 1
  n_epochs_decay: 1
