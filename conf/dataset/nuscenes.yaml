# nuScenes (spec §2): CAM_FRONT key frames, neighbouring camera sweeps as context, key-frame
# LiDAR as GT. Point paths.data_dir (or dataset.root) at the folder holding trainval/ (and test/).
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
  image_size: ["${dataset.height}", "${dataset.width}"]
# The reader's arguments per split (data/default.yaml adds conditions and frame ids).
splits:
  train: {version: trainval, split: train, drop_static: true}
  val: {version: trainval, split: val, drop_static: false}
  test: {version: test, split: test, drop_static: false}
prepare: null
