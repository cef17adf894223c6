# @package _global_
# The teacher with heuristic=none (a column of +experiment=highway_learned).
defaults:
  - override /oracle: teacher
  - override /heuristic: none
schedule:
  epochs: 60   # 1,800 training decisions per seed
