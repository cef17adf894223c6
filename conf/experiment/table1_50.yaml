# @package _global_
# Table I at reference strength: the same 48 jobs with 50 seeds each (2,400 trainings),
# for the bimodal cells (a seed opens the lock or sinks), judged by the fraction of
# seeds stuck. About a minute on 2 cores with the fused engine.
#   python -m tsc.train -m +experiment=table1_50
defaults:
  - table1
  - _self_

num_seeds: 50

hydra:
  sweep:
    dir: outputs/table1_50/${now:%Y-%m-%d_%H-%M-%S}
