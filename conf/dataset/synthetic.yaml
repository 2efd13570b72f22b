# The embedded synthetic world (ARCHITECTURE.md §5), generated on first use under paths.data_dir,
# written in the nuScenes on-disk format and read by the nuScenes reader. Training on it uses the
# CPU preset conf/preset/synthetic.yaml and the small networks of conf/model/size/*_synthetic.yaml.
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
  image_size: ["${dataset.height}", "${dataset.width}"]
# The reader's arguments per split (data/default.yaml adds conditions and frame ids).
splits:
  train: {split: train, drop_static: true}
  val: {split: val, drop_static: false}
  test: {split: test, drop_static: false}
prepare:
  _target_: md4all.data.synthetic.ensure_world
  _partial_: true
  root: ${dataset.root}
  preset: ${dataset.world.preset}
  seed: ${dataset.world.seed}
  workers: ${dataset.world.workers}
