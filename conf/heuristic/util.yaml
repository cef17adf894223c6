# Util Train: ask unless the learned action's probability exceeds beta, in training.
defaults: [/schema/heuristic/util@_here_, _self_]
name: util
beta: 0.95
at_test: false
