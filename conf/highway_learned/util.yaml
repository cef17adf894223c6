# @package _global_
# The teacher with heuristic=util (a column of +experiment=highway_learned).
defaults:
  - override /oracle: teacher
  - override /heuristic: util
heuristic:
  beta: 0.9   # asks when the learned action's probability is at most 0.9: about a quarter of the training steps here
