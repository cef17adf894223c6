# @package _global_
# Several oracles (the paper's future work): on each use case, each oracle alone
# (teacher, expert, adversary), the adversary with trust allowed to decline it, and
# panels with learned trust against the same panels asked uniformly; Always Train
# and Always Train+Test, 5 seeds each.
#   python -m tsc.train -m +experiment=oracles && python -m tsc.report outputs/oracles/<time>
defaults:
  - override /hydra/launcher: tsc_batched
  - override /hydra/sweeper: tsc_batched

num_seeds: 5
progress: false

hydra:
  mode: MULTIRUN
  sweep:
    dir: outputs/oracles/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${tsc_dirname:${hydra.job.override_dirname}}
  sweeper:
    params:
      scenario: cases,strategy,combination_lock
      oracle: teacher,expert,adversary,adversary_declining,panel,panel_uniform,panel_adversary,panel_adversary_uniform,panel_drifting
      heuristic: always,always_test
