# @package _global_
# The teacher with heuristic=always (a column of +experiment=highway_learned).
defaults:
  - override /oracle: teacher
  - override /heuristic: always
