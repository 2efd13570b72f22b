# CSV logging, always on: <run_dir>/logs/metrics.csv
csv:
  _target_: lightning.pytorch.loggers.CSVLogger
  save_dir: ${paths.run_dir}
  name: logs
  version: ""
