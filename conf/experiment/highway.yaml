# @package _global_
# Lane changes on highway-env (the paper's Example 1) in Table II's layout: the 7 columns
# with the teacher and with the expert, 5 seeds each. Needs: pip install -e '.[highway]'
#   python -m tsc.train -m +experiment=highway
# highway-env steps in Python (~60 decisions a second per core here), so the schedule is
# short: 30 epochs of one 30-step episode, then 10 test episodes per seed. The 70 trainings
# run side by side, one batch per core (hydra/launcher=tsc_batched).
defaults:
  - override /hydra/launcher: tsc_batched
  - override /hydra/sweeper: tsc_batched

num_seeds: 5
progress: true
schedule:
  epochs: 30

hydra:
  mode: MULTIRUN
  sweep:
    dir: outputs/highway/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${tsc_dirname:${hydra.job.override_dirname}}
  sweeper:
    params:
      scenario: highway
      oracle: teacher,expert
      heuristic: none,random,always,always_test,entropy,util,rl
