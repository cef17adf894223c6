# TorchRL's CSV logger: a file per scalar in the run folder's `tsc/scalars/`, a row per epoch, and the config in `tsc/texts/`.
defaults: [/schema/logger@_here_, _self_]
backend: csv
