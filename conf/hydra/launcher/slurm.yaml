# A SLURM cluster through submitit: one job per sweep point.
#   python -m tsc.train -m +experiment=table1 hydra/launcher=slurm hydra.launcher.partition=<yours>
defaults:
  - submitit_slurm
  - _self_

partition: null          # your cluster's partition
timeout_min: 60          # wall time per job
cpus_per_task: 2
mem_gb: 8
nodes: 1
tasks_per_node: 1
array_parallelism: 64    # how many jobs of the array run at once
