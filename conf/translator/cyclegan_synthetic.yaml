# The CPU-sized CycleGAN of the synthetic world (128x64 frames, the GAN table's CycleGAN row):
# CycleGAN's losses and optimiser unchanged; ngf/ndf 16, 6 residual blocks, 3-layer PatchGAN,
# 3 + 2 epochs like conf/translator/forkgan_synthetic.yaml.
defaults:
  - cyclegan
  - _self_
module:
  ngf: 16
  n_blocks: 6
  ndf: 16
  disc_layers: 3
  n_epochs: 3
  n_epochs_decay: 2
