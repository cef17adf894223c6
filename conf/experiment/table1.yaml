# @package _global_
# Table I of the paper: 3 use cases x 2 oracles x 8 columns, 5 seeds each. As its
# caption says, the Entropy and Util columns query in training and test (entropy_test,
# util_test).
#   python -m tsc.train -m +experiment=table1
# All jobs train side by side, one batch per core (hydra/launcher=tsc_batched);
# choose another launcher on the command line to run them one by one.
defaults:
  - override /hydra/launcher: tsc_batched
  - override /hydra/sweeper: tsc_batched

num_seeds: 5
progress: false

hydra:
  mode: MULTIRUN
  sweep:
    dir: outputs/table1/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${tsc_dirname:${hydra.job.override_dirname}}
  sweeper:
    params:
      scenario: cases,strategy,combination_lock
      oracle: teacher,expert
      heuristic: none,random,always,always_test,entropy_test,util_test,rl,rl_test
