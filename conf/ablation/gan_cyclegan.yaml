# @package _global_
# GAN table (paper appendix, RobotCar test split), row "[ours] w/ CycleGAN": gan_forkgan with the
# CycleGAN day->night translations in translated/night-cyclegan/ instead (the label
# night-cyclegan-translated selects the night normalisation statistics). Make them with
#   python -m md4all.translation.train translator=cyclegan translate.domain_a=DAY translate.domain_b=NIGHT
#   python -m md4all.translate dataset=robotcar translate.checkpoint=<that run> translate.name=night-cyclegan
# Needs the RobotCar baseline: teacher=<robotcar_baseline run folder or .ckpt>.
defaults:
  - override /dataset: robotcar
  - override /method: dd
  - override /mixing: night
model:
  normalizer:
    mode: daytime
mixing:
  conditions: [night-cyclegan]
