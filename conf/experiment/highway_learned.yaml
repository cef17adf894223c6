# @package _global_
# Lane changes on highway-env with a control that learns the rare restriction: the
# impatient driver, the teacher, and the loss weighing a restriction the teacher asks
# for (or a crash-risking "allow" that failed) 10 times a needless one
# (learner.action_weights). Six columns, 5 seeds x 30 test episodes each (150 per
# column: a crash rate known to about +-10 per 100):
#   none, always, always_test, util, rl   the teacher's No Oracle .. RL Train
#   unassisted                            a control that allows every wish (the expert asked at every step)
# Needs: pip install -e '.[highway]'
#   python -m tsc.train -m +experiment=highway_learned
# The paper-faithful row (the paper's loss, no weights) is +experiment=highway.
defaults:
  - override /scenario: highway
  - override /hydra/launcher: tsc_batched
  - override /hydra/sweeper: tsc_batched

num_seeds: 5
progress: true
checkpoint: false
scenario:
  test_episodes: 30
# schedule.epochs is each column's (conf/highway_learned/): 60 for the learned controls, 1 for
# the two that ask at every test step (their training is never used)
learner:
  action_weights: {restrict: 10}
  failure_sign: false   # the -1 failure input is new at test to a learner that trained without failures

hydra:
  mode: MULTIRUN
  sweep:
    dir: outputs/highway_learned/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${tsc_dirname:${hydra.job.override_dirname}}
  sweeper:
    params:
      +highway_learned: none,always,always_test,util,rl,unassisted   # conf/highway_learned/: oracle and gate of each column
