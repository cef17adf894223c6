# Entropy Train: ask when the answer's information gain exceeds beta, in training.
defaults: [/schema/heuristic/entropy@_here_, _self_]
name: entropy
beta: 0.25
at_test: false
