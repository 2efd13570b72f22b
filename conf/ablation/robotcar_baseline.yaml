# @package _global_
# RobotCar table: [ours] baseline, day only (no noise on RobotCar).
defaults:
  - override /method: baseline
