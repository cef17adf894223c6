# The paper's "Random" baseline: a control that acts at random, never queries and does not learn.
defaults: [/schema/heuristic/random@_here_, _self_]
name: random
at_test: false
