# Primary training config: python -m md4all.train method=baseline dataset=synthetic
defaults:
  - _self_
  - paths: default
  - model: resnet18
  - method: baseline
  - dataset: synthetic
  - trainer: default
  - logger: csv
  - callbacks: default
  - hydra: default
  - optional local: default

task_name: train
# md4all's condition mixing (AD/DD): the depth net sees a translated input with probability x,
# split equally among the conditions (x: null -> |C|/(|C|+1)). No conditions = the baseline.
mixing:
  conditions: []
  x: null
  on_missing: error      # or skip: keep the easy input and count a warning
  sequential: null       # profile=official: {rain: 0.5, night: 0.33} (spec Q8)
# Input augmentations of the depth and pose nets (losses always use the clean frames).
augmentation:
  noise: null            # e.g. {probability: 0.5, distribution: gaussian, low: 0.005, high: 0.05}
  erasing: null          # e.g. {probability: 0.1, scale: [0.05, 0.1], ratio: [0.3, 3.3]}
seed: 42
# Resume training from a Lightning checkpoint (e.g. outputs/.../checkpoints/last.ckpt).
ckpt_path: null
# Evaluate the best checkpoint on the test split after training.
test_after_fit: false
