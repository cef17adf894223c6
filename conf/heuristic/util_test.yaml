# Util ("Util Train+Test"): query when the learner's probability of its own action is at most beta, in training and at test.
defaults: [/schema/heuristic/util@_here_, _self_]
name: util
beta: 0.95
at_test: true   # queries in training and test: the paper's Table I "Util" column
