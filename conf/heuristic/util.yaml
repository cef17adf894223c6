# Util ("Util Train"): query in training when the learner's probability of its own action is at most beta.
defaults: [/schema/heuristic/util@_here_, _self_]
name: util
beta: 0.95
at_test: false
