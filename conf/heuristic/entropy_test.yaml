# Entropy ("Entropy Train+Test"): query when the learner's information gain is above beta, in training and at test.
defaults: [/schema/heuristic/entropy@_here_, _self_]
name: entropy
beta: 0.25
at_test: true   # queries in training and test: the paper's Table I "Entropy" column
