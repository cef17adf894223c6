# @package _global_
# The unassisted driver: a control that allows every wish (the expert, who allows whatever
# the driver wants, asked at every training and test step).
defaults:
  - override /oracle: expert
  - override /heuristic: always_test
schedule:
  epochs: 1   # its training is never used (the expert answers every test step): one epoch, to save the time
