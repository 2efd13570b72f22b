# @package _global_
# GAN table (paper appendix, RobotCar test split), row "[ours] w/ ForkGAN": md4all-DD dT(n),
# x = 50 %, time-dependent normalisation (= robotcar_DD), fed the ForkGAN day->night translations
# in translated/night/ (python -m md4all.translate dataset=robotcar translate.checkpoint=<ForkGAN>).
# Needs the RobotCar baseline: teacher=<robotcar_baseline run folder or .ckpt>.
defaults:
  - override /dataset: robotcar
  - override /method: dd
  - override /mixing: night
model:
  normalizer:
    mode: daytime
