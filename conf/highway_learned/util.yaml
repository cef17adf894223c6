# @package _global_
# The teacher with heuristic=util (a column of +experiment=highway_learned), weighing a
# wrong answer by learner.action_weights: it asks before an "allow" once a restriction
# has (1 - beta) / 10 of the doubt (here 3 %), at most 9 times an episode (of 30 steps):
# early in training it would ask at most steps, and what it learns then comes from the
# first 9 (the trade-off search: docs/results/tradeoff, highway).
defaults:
  - override /oracle: teacher
  - override /heuristic: util
schedule:
  epochs: 60   # 1,800 training decisions per seed
heuristic:
  weighted: true
  beta: 0.7
  budget: 9
