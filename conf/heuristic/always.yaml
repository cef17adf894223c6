# Always Train: ask the oracle at every training step.
defaults: [/schema/heuristic/always@_here_, _self_]
name: always
at_test: false
