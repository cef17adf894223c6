defaults: [/schema/heuristic@_here_, _self_]
name: none
at_test: false
