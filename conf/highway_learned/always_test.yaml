# @package _global_
# The teacher with heuristic=always_test (a column of +experiment=highway_learned).
defaults:
  - override /oracle: teacher
  - override /heuristic: always_test
schedule:
  epochs: 1   # its training is never used (the teacher answers every test step): one epoch, to save the time
