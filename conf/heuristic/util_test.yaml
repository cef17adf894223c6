# Util Train+Test: ask unless the learned action's probability exceeds beta (the paper's Table I column).
defaults: [/schema/heuristic/util@_here_, _self_]
name: util
beta: 0.95
at_test: true   # queries in training and test: the paper's Table I "Util" column
