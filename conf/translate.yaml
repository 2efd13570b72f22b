# Batch translation of every easy training frame of a dataset into the md4all layout
# <dataroot>/translated/<name>/<relative path of the frame>, at the dataset's network size:
#   python -m md4all.translate dataset=nuscenes translate.checkpoint=<run folder, .ckpt, .pt or
#     the authors' checkpoints/forkgan_nuscenes_day_night/> [translate.name=night]
#   python -m md4all.translate dataset=robotcar translator=image_night   # GAN-free
# Existing outputs are skipped (rerun to resume); writes are atomic; translated/<name>/manifest.json
# records the translator (generator path + SHA-256) and every file produced.
defaults:
  - _self_
  - paths: default
  - profile: default
  - mixing: none           # the easy frames are translated, never mixed or augmented
  - augmentation: none
  - data: default          # its split readers
  - dataset: synthetic
  - translator: forkgan
  - hydra: default
  - optional local: default

task_name: translate
seed: 0

translate:
  checkpoint: null         # GAN translators: the generator's run folder / file (see above)
  direction: a2b           # a2b: domain A -> B (day -> adverse, the authors' G_A); b2a: G_B
  name: null               # folder under translated/ (null: the translator's target, e.g. night)
  split: train             # the dataset config's split whose frames are translated
  source_condition: day-clear   # only these items are translated (what mixing swaps)
  frames: key              # key: key frames (md4all); all: context frames too (A2/A6/A7)
  batch_size: 8            # frames per generator call
  num_workers: 4           # DataLoader processes reading and resizing the frames
  device: auto             # auto (cuda if available) | cpu | cuda | cuda:1
  noise: false             # ForkGAN's translation noise at inference (the authors': on, Q17)
  amp: false               # CUDA float16 autocast (the authors' translate_simple.py)
  deterministic: true      # deterministic kernels; per-frame seeds make outputs reproducible
  interpolation: area      # area: the readers' resize | lanczos: translate_simple.py's PIL resize
  jpeg_quality: 95
  overwrite: false         # re-translate existing outputs
  limit: null              # at most this many items (smoke runs)
  progress: true
