# ForkGAN (Zheng et al. 2020) as md4all used it (spec Part B: the PyTorch port's fork_gan model):
# one generator = shared encoder + reconstruction and translation decoders (16.5 M parameters,
# norm none = demodulated convs), six 3-scale PatchGANs (ms3) and a domain classifier; LSGAN +
# cycle 10 + reconstruction 10 + perceptual 20 + classifier 1; 50-image pools; Adam 2e-4,
# betas (0.5, 0.999), eps 1e-4; 100 epochs constant + 100 linear decay. The port's README
# suggests lr 1e-4 with norm none (translator.module.lr=1e-4).
# Training: python -m md4all.translation.train translator=forkgan translate.domain_a=DIR ...
# Translating: python -m md4all.translate translator=forkgan translate.checkpoint=RUN_OR_FILE
# (the checkpoint records its architecture; these options describe the authors' .pth files).
kind: gan
module:
  _target_: md4all.translation.module.Translation
  architecture: forkgan
  ngf: 64
  n_blocks: 9
  norm: none
  noise_std: 0.02
  ndf: 64
  disc_layers: 3
  disc_scales: 3
  disc_norm: null            # null: the generator's norm
  classifier_layers: 3       # needs training images of at least 92 px
  lambda_gan: 1.0
  lambda_cycle: 10.0
  lambda_rec: 10.0
  lambda_perceptual: 20.0
  lambda_classifier: 1.0
  lambda_identity: 0.0
  pool_size: 50
  lr: 2.0e-4
  beta1: 0.5
  beta2: 0.999
  eps: 1.0e-4
  n_epochs: 100
  n_epochs_decay: 100
  preview_every_n_epochs: 1
