# @package _global_
# Table II of the paper: Lunar Lander with the teacher, the 7 columns, 5 seeds each.
#   python -m tsc.train -m +experiment=table2
# The 35 trainings run side by side, one batch per core (hydra/launcher=tsc_batched).
defaults:
  - override /hydra/launcher: tsc_batched
  - override /hydra/sweeper: tsc_batched

num_seeds: 5
progress: true
checkpoint: false   # 12 MB per job (31,250 input rows per seed); checkpoint=true keeps them

hydra:
  mode: MULTIRUN
  sweep:
    dir: outputs/table2/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${tsc_dirname:${hydra.job.override_dirname}}
  sweeper:
    params:
      scenario: lunar
      oracle: teacher
      heuristic: none,random,always,always_test,entropy,util,rl
