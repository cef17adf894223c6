# TorchRL's TensorBoard logger, into the run folder's `tsc/` (`tensorboard --logdir outputs`): live curves and the config as hyper-parameters; `pip install tensorboard`.
defaults: [/schema/logger@_here_, _self_]
backend: tensorboard
