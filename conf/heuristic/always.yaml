# The paper's "Always Train": query the oracle at every training step, never at test.
defaults: [/schema/heuristic/always@_here_, _self_]
name: always
at_test: false
