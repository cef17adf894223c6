# The paper's "Always Train+Test": query the oracle at every step, in training and at test.
defaults: [/schema/heuristic/always@_here_, _self_]
name: always
at_test: true   # the paper's "Always Train+Test"
