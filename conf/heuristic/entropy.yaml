# Entropy ("Entropy Train"): query in training when the learner's information gain is above beta.
defaults: [/schema/heuristic/entropy@_here_, _self_]
name: entropy
beta: 0.25
at_test: false
