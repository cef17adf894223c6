# @package _global_
# The teacher with heuristic=always (a column of +experiment=highway_learned).
defaults:
  - override /oracle: teacher
  - override /heuristic: always
schedule:
  epochs: 60   # 1,800 training decisions per seed
