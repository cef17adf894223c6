# Composes one experiment: a scenario, an oracle and a heuristic (each a config
# group), a learner and a logger (groups too), plus the schedule and the run settings below.
defaults:
  - train_schema
  - scenario: combination_lock
  - oracle: teacher
  - heuristic: always
  - learner: iosti
  - logger: none
  - override hydra/sweeper: tsc_batched   # one line naming a sweep's failed jobs, whatever the launcher
  - override hydra/job_logging: tsc  # train.log: whole lines, never through a link
  - _self_

seed: 0
num_seeds: 5
objective: test/failure_pct   # what the task function returns to a sweeper (Optuna): a metric, or a list of them
progress: true
num_threads: 1       # the learner is tiny: one thread per process is fastest
env_workers: 1       # processes stepping highway's or Lunar Lander's copies (2: both cores of a 2-core machine); same numbers
output_dir: null     # null: Hydra's run folder
force: false         # re-run a job whose metrics.json is already complete
rollouts: none       # none | test | all: save rollouts (memory-mapped TensorDicts) in the run folder

hydra:
  help:  # --help: the groups and the composed config, under the console script's name
    app_name: tsc-train
    header: |
      tsc-train: trains a control on a scenario with an oracle and a gate, over num_seeds seeds, tests it and
      writes metrics.json into the run folder (also: python -m tsc.train). -m runs a sweep; --version: tsc's version.
  callbacks:
    preflight:  # checks the config and the run folder before Hydra writes into it; writes .hydra/
      _target_: tsc.preflight.Preflight
  output_subdir: null  # .hydra/ is written by tsc.preflight: whole files, never through a link
  run:
    dir: outputs/runs/${now:%Y-%m-%d_%H-%M-%S}_${tsc_dirname:${hydra.job.override_dirname}}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${tsc_dirname:${hydra.job.override_dirname}}
  job:
    chdir: false
    config:
      override_dirname:
        kv_sep: "="
        item_sep: ","
        exclude_keys: [output_dir, experiment, +experiment, force, objective]  # objective: its "/" would make folders
