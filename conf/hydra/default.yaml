# One folder per run; Hydra writes no .hydra/ copy (md4all writes config.yaml itself and never
# overwrites an existing run).
run:
  dir: ${paths.output_dir}/${task_name}/${now:%Y-%m-%d_%H-%M-%S}
sweep:
  dir: ${paths.output_dir}/${task_name}-multirun/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}_${hydra.job.override_dirname}
output_subdir: null
job:
  chdir: false
  config:
    override_dirname:
      exclude_keys: [paths.output_dir, paths.data_dir, ckpt_path, checkpoint]
job_logging:
  handlers:
    file:
      mode: a
