# The CPU-sized ForkGAN of the synthetic world (128x64 frames, `make translate-synthetic`):
# ForkGAN's losses, weights and optimiser unchanged; ngf/ndf 16, 6 residual blocks, 2-scale
# 3-layer PatchGANs, a 2-layer domain classifier (64-px images), 6 + 4 epochs (constant lr, then
# linear decay): 2100 batches of 4 of the 839 day-clear frames, ~50 batches/min with 2 threads on
# a 2-core AMD EPYC (~42 min alone). With 3 + 2 epochs md4all-DD dT(n) on its night translations
# reached night abs_rel 0.86x the baseline's; with 6 + 4, 0.70x (README, the GAN table).
# Instance norm (ForkGAN's original choice) instead of the port's demodulated convs: with
# norm none, after 2 of these epochs the translations still had no scene structure (blobs; the
# sample grid of outputs/translate-synthetic/run0-norm-none), while CycleGAN with instance norm
# had it after one.
defaults:
  - forkgan
  - _self_
module:
  ngf: 16
  n_blocks: 6
  ndf: 16
  disc_layers: 3
  disc_scales: 2
  classifier_layers: 2
  norm: instance
  n_epochs: 6
  n_epochs_decay: 4
