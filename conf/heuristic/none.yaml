# The paper's "No Oracle": never query; the control learns from its own failures only.
defaults: [/schema/heuristic/none@_here_, _self_]
name: none
at_test: false
