defaults: [/schema/heuristic@_here_, _self_]
name: random
at_test: false
