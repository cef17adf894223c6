# Random: a uniformly drawn enabled action at every step, no learning (the paper's baseline).
defaults: [/schema/heuristic/random@_here_, _self_]
name: random
at_test: false
