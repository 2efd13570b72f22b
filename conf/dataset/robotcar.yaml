# Oxford RobotCar (spec §3): stereo/left of the day scene 2014-12-09-13-21-02 (train, val, test)
# and the night scene 2014-12-16-18-44-24 (val, test), LMS-front depth GT. Prepare the raw
# download first: python -m md4all.data robotcar prepare --root ${dataset.root}
# Conditions are day-clear / night-clear (evaluation groups day-clear and night). Evaluation
# caps GT at 50 m; dataset.eval.max_depth=40 (or 60, 80) for the other caps.
name: robotcar
translations: [night]         # folders under translated/ (mixing=dataset uses them all)
root: ${paths.data_dir}/robotcar
height: 320
width: 544
train_conditions: [day-clear]
eval_conditions: [day-clear, night-clear]
normalization:                # the authors' RobotCar day/night statistics (spec §5.6)
  day: [0.5758, 0.319]
  night: [0.2471, 0.2627]
eval:
  min_depth: 0.1
  max_depth: 50.0
reader:
  _target_: md4all.data.robotcar.dataset.RobotCarDepth
  _partial_: true
  root: ${dataset.root}
  intrinsics_height: ${profile.robotcar_intrinsics_height}
  sdk_interpolation: ${profile.robotcar_sdk_interpolation}
  filter_full_image: ${profile.robotcar_filter_full_image}
  # Resized-image cache (md4all.data.image_cache): set a folder to decode, crop and resize each
  # image once instead of every epoch, e.g. dataset.reader.image_cache_dir=${paths.cache_dir}/images
  image_cache_dir: null
  image_size: ["${dataset.height}", "${dataset.width}"]
# The reader's arguments per split (data/default.yaml adds conditions and frame ids).
splits:
  train: {split: train, use_filter: true}
  val: {split: val}
  test: {split: test}
prepare: null
