# @package _global_
# The embedded synthetic world (ARCHITECTURE.md §5), generated on first use under paths.data_dir,
# written in the nuScenes on-disk format and read by the nuScenes reader. CPU preset: 128x64
# images, the small networks with their initialisation switches, a minutes-long schedule.
defaults:
  - override /model: small

dataset:
  name: synthetic
  translations: [night, rain]   # folders under translated/ (mixing=dataset uses them all)
  world:
    preset: default
    seed: 0
    workers: 2
  root: ${paths.data_dir}/synthetic/${dataset.world.preset}-seed${dataset.world.seed}
  height: 64
  width: 128
  train_conditions: [day-clear]
  eval_conditions: [day-clear, day-rain, night-clear, night-rain]
  # Day/night statistics of the default world's training split, all conditions (time-dependent
  # normalisation): python -m md4all.data stats dataset=synthetic --conditions day-clear
  #   day-rain night-clear night-rain
  normalization:
    day: [0.4066, 0.2178]
    night: [0.1089, 0.1105]
  eval:
    min_depth: 0.1
    max_depth: 80.0
  reader:
    _target_: md4all.data.nuscenes.NuScenesDepth
    _partial_: true
    root: ${dataset.root}
    version: trainval
    cache_dir: ${paths.cache_dir}/synthetic
    intrinsics: ${profile.intrinsics}
    lidar_collision: ${profile.lidar_collision}
    # Resized-image cache (md4all.data.image_cache): set a folder to decode+resize each camera
    # image once instead of every epoch, e.g. dataset.reader.image_cache_dir=${paths.cache_dir}/images
    image_cache_dir: null
    image_size: ["${dataset.datamodule.height}", "${dataset.datamodule.width}"]
  datamodule:
    _target_: md4all.data.datamodule.DepthDataModule
    prepare:
      _target_: md4all.data.synthetic.ensure_world
      _partial_: true
      root: ${dataset.root}
      preset: ${dataset.world.preset}
      seed: ${dataset.world.seed}
      workers: ${dataset.world.workers}
    train:
      _target_: md4all.data.datamodule.split_reader
      reader: ${dataset.reader}
      split: train
      conditions: ${dataset.train_conditions}
      frame_ids: [0, -1, 1]
      drop_static: true
      load_depth: ${oc.select:dataset.train_depth_gt,false}  # method=supervised sets it
    val:
      _target_: md4all.data.datamodule.split_reader
      reader: ${dataset.reader}
      split: val
      conditions: ${dataset.eval_conditions}
      frame_ids: [0]
      drop_static: false
    test:
      _target_: md4all.data.datamodule.split_reader
      reader: ${dataset.reader}
      split: test
      conditions: ${dataset.eval_conditions}
      frame_ids: [0]
      drop_static: false
    height: ${dataset.height}
    width: ${dataset.width}
    batch_size: 8
    eval_batch_size: 16
    num_workers: 1               # the 2 cores train; one worker keeps up
    seed: ${seed}                # training order + per-sample augmentation seeds (exact resume)
    repeat: 1
    mixing: ${mixing}
    noise: ${augmentation.noise}
    erasing: ${augmentation.erasing}
    color_jitter:
      probability: 1.0
      brightness: [0.8, 1.2]
      contrast: [0.8, 1.2]
      saturation: [0.8, 1.2]
      hue: [-0.05, 0.05]

method:
  scheduler:
    step_size: 1000
  scheduler_interval: step
  # With the forward-motion prior of model/small.yaml the pose net must see forward motion for
  # both context frames: time-ordered inputs, inverted for the past frame (Monodepth2's way).
  pose_temporal_ordering: true

trainer:
  max_epochs: -1
  max_steps: 2400
  max_time: "00:00:13:00"
  check_val_every_n_epoch: null
  val_check_interval: 300
  log_every_n_steps: 20
