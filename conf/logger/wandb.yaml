# CSV + Weights & Biases (offline unless you are logged in: `wandb login`).
defaults:
  - csv
wandb:
  _target_: md4all.loggers.wandb_logger
  project: md4all
  save_dir: ${paths.run_dir}
  name: ${task_name}
  offline: null   # null: online only when wandb has an API key
