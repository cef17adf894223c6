defaults: [/schema/heuristic@_here_, _self_]
name: always
at_test: false
