# CycleGAN (Zhu et al. 2017), the paper's GAN-table alternative to ForkGAN: ResNet generator
# (9 blocks, instance norm, transposed-conv upsampling, 11.4 M parameters), 70x70 PatchGANs,
# LSGAN + cycle 10 + identity 0.5 (x cycle), 50-image pools, Adam 2e-4, betas (0.5, 0.999),
# 100 + 100 epochs. The ForkGAN-only terms (reconstruction, perceptual, classifier) are unused.
kind: gan
module:
  _target_: md4all.translation.module.Translation
  architecture: cyclegan
  ngf: 64
  n_blocks: 9
  norm: instance
  noise_std: 0.0
  ndf: 64
  disc_layers: 3
  disc_scales: 1
  disc_norm: null
  classifier_layers: 3
  lambda_gan: 1.0
  lambda_cycle: 10.0
  lambda_rec: 0.0
  lambda_perceptual: 0.0
  lambda_classifier: 0.0
  lambda_identity: 0.5
  pool_size: 50
  lr: 2.0e-4
  beta1: 0.5
  beta2: 0.999
  eps: 1.0e-8
  n_epochs: 100
  n_epochs_decay: 100
  preview_every_n_epochs: 1
