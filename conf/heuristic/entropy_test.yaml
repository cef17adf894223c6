# Entropy Train+Test: ask when the answer's information gain exceeds beta (the paper's Table I column).
defaults: [/schema/heuristic/entropy@_here_, _self_]
name: entropy
beta: 0.25
at_test: true   # queries in training and test: the paper's Table I "Entropy" column
