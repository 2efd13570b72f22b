# @package _global_
# GAN table (paper appendix, RobotCar test split), row "[ours] w/ degraded ForkGAN": gan_forkgan
# with random erasing on 10 % of the translated inputs: one patch of 5-10 % of the image area,
# aspect ratio 0.3-3.3, filled with 0 (black), applied after the translation, before jitter.
# Needs the RobotCar baseline: teacher=<robotcar_baseline run folder or .ckpt>.
defaults:
  - override /dataset: robotcar
  - override /method: dd
  - override /mixing: night
model:
  normalizer:
    mode: daytime
augmentation:
  erasing:
    probability: 0.1
    scale: [0.05, 0.10]
    ratio: [0.3, 3.3]
    value: 0.0
