# @package _global_
# What every query buys: each gate's knob swept (entropy's and util's beta, the RL gate's
# query cost, Always Train's budget per execution), in training and in training and test,
# beside No Oracle, Always Train and Always Train+Test; the teacher, 10 seeds.
#   python -m tsc.train -m +experiment=tradeoff scenario=strategy && python -m tsc.report outputs/tradeoff/<time>
# The scenario comes from the command line (default: the lock); tsc.report draws
# tradeoff.png (failure against queries per 200 steps, a curve per gate) and tradeoff.csv.
defaults:
  - override /hydra/launcher: tsc_batched
  - override /hydra/sweeper: tsc_batched

num_seeds: 10
progress: false
checkpoint: false

hydra:
  mode: MULTIRUN
  sweep:
    dir: outputs/tradeoff/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${tsc_dirname:${hydra.job.override_dirname}}
  sweeper:
    params:
      scenario: combination_lock
      oracle: teacher
    grids:  # added together, not crossed: each gate with its own knob
      baselines: {heuristic: "none,always,always_test"}
      entropy: {heuristic: "entropy,entropy_test", heuristic.beta: "0.02,0.05,0.1,0.25,0.5,0.75"}
      util: {heuristic: "util,util_test", heuristic.beta: "0.6,0.75,0.9,0.95,0.99,0.999"}
      rl: {heuristic: "rl,rl_test", heuristic.query_cost: "0,2,5,10,25,50"}
      budget: {heuristic: "always,always_test", heuristic.budget: "1,2,4,16,64"}
