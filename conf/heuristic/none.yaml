# No Oracle: the control never asks.
defaults: [/schema/heuristic/none@_here_, _self_]
name: none
at_test: false
