# No logger: `metrics.json` holds every number (and nothing imports TorchRL's loggers).
defaults: [/schema/logger@_here_, _self_]
backend: none
