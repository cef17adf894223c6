# @package _global_
# Figure 3 of the paper: queries per training epoch on the Combination lock,
# entropy / util / rl with the teacher and the expert, 5 seeds each.
#   python -m tsc.train -m +experiment=figure3
defaults:
  - override /hydra/launcher: tsc_batched
  - override /hydra/sweeper: tsc_batched

num_seeds: 5
progress: false

hydra:
  mode: MULTIRUN
  sweep:
    dir: outputs/figure3/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${tsc_dirname:${hydra.job.override_dirname}}
  sweeper:
    params:
      scenario: combination_lock
      oracle: teacher,expert
      heuristic: entropy,util,rl
