# TorchRL's Weights & Biases logger: a run per job, with its config and live curves, in `logger.project` and `logger.group`; `WANDB_MODE=offline` keeps it in the run folder's `wandb/`; `pip install wandb`.
defaults: [/schema/logger@_here_, _self_]
backend: wandb
