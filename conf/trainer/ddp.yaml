# Distributed data parallel: python -m md4all.train trainer=ddp trainer.devices=4
# (NCCL on GPUs, gloo on CPUs: Lightning picks the backend from the accelerator). Every rank
# gets its share of each epoch's permutation (md4all.data.sampling.EpochSampler), so the mixing
# ratio x holds per rank; metrics are torchmetrics states reduced over all ranks.
defaults:
  - default
  - _self_
strategy: ddp
devices: 2
sync_batchnorm: false
