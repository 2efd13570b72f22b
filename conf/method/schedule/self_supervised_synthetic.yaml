# The self-supervised methods on the synthetic world (selected by dataset=synthetic from
# conf/method/baseline.yaml and dd.yaml): StepLR halving every 1000 steps, and Monodepth2's
# time-ordered pose inputs, which the forward-motion prior of conf/model/size/resnet18_synthetic.yaml
# needs (both context frames seen as forward motion; inverted for the past frame).
scheduler:
  step_size: 1000
scheduler_interval: step
pose_temporal_ordering: true
