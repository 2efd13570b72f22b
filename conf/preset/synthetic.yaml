# @package _global_
# The CPU-sized training choices of the synthetic world (selected by dataset=synthetic through
# conf/train.yaml): a minutes-long schedule and loaders for 2 cores. The small networks and their
# initialisation switches are per model family (conf/model/size/<family>_synthetic.yaml), the
# per-step learning-rate schedule of the self-supervised methods in
# conf/method/schedule/self_supervised_synthetic.yaml.
data:
  batch_size: 8
  num_workers: 1               # the 2 cores train; one worker keeps up
  repeat: 1
trainer:
  max_epochs: -1
  max_steps: 2400
  max_time: "00:00:13:00"
  check_val_every_n_epoch: null
  val_check_interval: 300
  log_every_n_steps: 20
