# Unpaired image lists for translation training, from a dataset's own split (e.g. md4all's
# day-clear vs night frames of the nuScenes train split):
#   python -m md4all.translation.domains dataset=synthetic domains.out=outputs/translation/domains
#   python -m md4all.translation.domains dataset=nuscenes domains.out=lists/nuscenes
# writes <out>/<group>.txt (one absolute image path a line, the items' key frames) for every group
# below that has frames, which translate.domain_a / domain_b of md4all.translation.train accept.
# An existing list is kept unless domains.overwrite=true.
defaults:
  - _self_
  - paths: default
  - profile: default
  - mixing: none
  - augmentation: none
  - data: default
  - dataset: synthetic
  - hydra: default
  - optional local: default

task_name: domains
seed: 0

domains:
  out: ???
  split: train             # the dataset config's split whose frames are listed
  groups:                  # list name -> the real conditions it gathers
    day-clear: [day-clear]
    night: [night-clear, night-rain]   # md4all's nuScenes night ForkGAN: train night frames
    rain: [day-rain]
  overwrite: false
