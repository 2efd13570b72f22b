# Evaluation config: python -m md4all.evaluate checkpoint=PATH dataset=synthetic
defaults:
  - _self_
  - paths: default
  - profile: default
  - model: resnet18        # replaced by the model stored in the checkpoint
  - mixing: none           # evaluation never mixes; the group only completes the dataset config
  - method: baseline       # replaced by the method stored in the checkpoint
  - trainer: default
  - dataset: synthetic
  - augmentation: none
  - logger: none
  - callbacks: none
  - hydra: default
  - optional local: default

task_name: evaluate
seed: 42
checkpoint: ???
# Which split to evaluate: val or test.
split: val
# Also report the best single constant depth (the constant minimising abs_rel on this split).
reference_constant: false
