defaults: [/schema/heuristic@_here_, _self_]
name: util
beta: 0.95
at_test: false
