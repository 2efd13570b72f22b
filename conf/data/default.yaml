# The DepthDataModule every method trains and evaluates with (md4all.data.datamodule): the
# dataset's reader and splits (conf/dataset/), md4all's condition mixing (conf/mixing/), the input
# augmentations (conf/augmentation/) and the loaders. Defaults: the authors' (spec §9).
_target_: md4all.data.datamodule.DepthDataModule
prepare: ${dataset.prepare}      # called once before indexing (the synthetic world: generated)
train:
  _target_: md4all.data.datamodule.split_reader
  reader: ${dataset.reader}
  split_args: ${dataset.splits.train}
  conditions: ${dataset.train_conditions}
  frame_ids: [0, -1, 1]
  load_depth: false              # md4all.train sets it for methods trained on the LiDAR GT
val:
  _target_: md4all.data.datamodule.split_reader
  reader: ${dataset.reader}
  split_args: ${dataset.splits.val}
  conditions: ${dataset.eval_conditions}
  frame_ids: [0]
test:
  _target_: md4all.data.datamodule.split_reader
  reader: ${dataset.reader}
  split_args: ${dataset.splits.test}
  conditions: ${dataset.eval_conditions}
  frame_ids: [0]
height: ${dataset.height}
width: ${dataset.width}
batch_size: 16
eval_batch_size: 16
num_workers: 8
seed: ${seed}                    # training order + per-sample augmentation seeds (exact resume)
repeat: 2                        # authors' TRAINING.REPEAT: one epoch = 2 passes
mixing: ${mixing}
noise: ${augmentation.noise}
erasing: ${augmentation.erasing}
color_jitter:
  probability: 1.0
  brightness: [0.8, 1.2]
  contrast: [0.8, 1.2]
  saturation: [0.8, 1.2]
  hue: [-0.05, 0.05]
