# @package _global_
# nuScenes (spec §2): CAM_FRONT key frames, neighbouring camera sweeps as context, key-frame
# LiDAR as GT. Point paths.data_dir (or dataset.root) at the folder holding trainval/ (and test/).
defaults:
  - override /model: resnet18
  - override /weights: imagenet   # ImageNet encoders, as the paper (weights=none: from scratch)

dataset:
  name: nuscenes
  translations: [night, rain]   # folders under translated/ (mixing=dataset uses them all)
  root: ${paths.data_dir}/nuscenes
  height: 320
  width: 576
  train_conditions: [day-clear]
  eval_conditions: [day-clear, day-rain, night-clear, night-rain]
  normalization:                # the authors' nuScenes day/night statistics (spec §5.6)
    day: [0.4130, 0.2093]
    night: [0.1652, 0.1728]
  eval:
    min_depth: 0.1
    max_depth: 80.0
  reader:
    _target_: md4all.data.nuscenes.NuScenesDepth
    _partial_: true
    root: ${dataset.root}
    cache_dir: ${paths.cache_dir}/nuscenes
    intrinsics: ${profile.intrinsics}
    lidar_collision: ${profile.lidar_collision}
    # Resized-image cache (md4all.data.image_cache): set a folder to decode+resize each camera
    # image once instead of every epoch, e.g. dataset.reader.image_cache_dir=${paths.cache_dir}/images
    image_cache_dir: null
    image_size: ["${dataset.datamodule.height}", "${dataset.datamodule.width}"]
  datamodule:
    _target_: md4all.data.datamodule.DepthDataModule
    prepare: null
    train:
      _target_: md4all.data.datamodule.split_reader
      reader: ${dataset.reader}
      version: trainval
      split: train
      conditions: ${dataset.train_conditions}
      frame_ids: [0, -1, 1]
      drop_static: true
      load_depth: ${oc.select:dataset.train_depth_gt,false}  # method=supervised sets it
    val:
      _target_: md4all.data.datamodule.split_reader
      reader: ${dataset.reader}
      version: trainval
      split: val
      conditions: ${dataset.eval_conditions}
      frame_ids: [0]
      drop_static: false
    test:
      _target_: md4all.data.datamodule.split_reader
      reader: ${dataset.reader}
      version: test
      split: test
      conditions: ${dataset.eval_conditions}
      frame_ids: [0]
      drop_static: false
    height: ${dataset.height}
    width: ${dataset.width}
    batch_size: 16
    eval_batch_size: 16
    num_workers: 8
    seed: ${seed}                # training order + per-sample augmentation seeds (exact resume)
    repeat: 2                     # authors' TRAINING.REPEAT: one epoch = 2 passes
    mixing: ${mixing}
    noise: ${augmentation.noise}
    erasing: ${augmentation.erasing}
    color_jitter:
      probability: 1.0
      brightness: [0.8, 1.2]
      contrast: [0.8, 1.2]
      saturation: [0.8, 1.2]
      hue: [-0.05, 0.05]

trainer:
  max_epochs: 20
