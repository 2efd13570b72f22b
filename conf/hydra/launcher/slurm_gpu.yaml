# SLURM through hydra-submitit-launcher: every sweep job is one task of a SLURM job array with
# one GPU (python -m md4all.train -m +sweep=nuscenes_ablations hydra/launcher=slurm_gpu ...).
# Cluster settings come from environment variables of the submitting shell or from overrides,
# e.g. hydra.launcher.partition=gpu hydra.launcher.timeout_min=2880. Job logs and submission
# files: <hydra.sweep.dir>/.submitit/<job id>/. Multi-GPU jobs (trainer=ddp trainer.devices=N)
# also set hydra.launcher.gpus_per_node=N: Lightning wants one SLURM task per GPU.
defaults:
  - submitit_slurm
  - _self_

partition: ${oc.env:MD4ALL_SLURM_PARTITION,null}
account: ${oc.env:MD4ALL_SLURM_ACCOUNT,null}
qos: ${oc.env:MD4ALL_SLURM_QOS,null}
constraint: ${oc.env:MD4ALL_SLURM_CONSTRAINT,null}
# Minutes per job (48 h); at most your partition's time limit.
timeout_min: ${oc.decode:${oc.env:MD4ALL_SLURM_TIMEOUT_MIN,2880}}
nodes: 1
gpus_per_node: ${oc.decode:${oc.env:MD4ALL_SLURM_GPUS,1}}
tasks_per_node: ${.gpus_per_node}
# DataLoader workers (data.num_workers, 8 on nuScenes) + the training process.
cpus_per_task: ${oc.decode:${oc.env:MD4ALL_SLURM_CPUS_PER_TASK,10}}
mem_gb: ${oc.decode:${oc.env:MD4ALL_SLURM_MEM_GB,64}}
# How many rows of a sweep run at once.
array_parallelism: ${oc.decode:${oc.env:MD4ALL_SLURM_ARRAY_PARALLELISM,16}}
# No resubmission on timeout (submitit signals USR2 signal_delay_s before it): a resubmitted
# job would find its run folder taken; resume by hand with ckpt_path=.../last.ckpt instead.
max_num_timeout: 0
