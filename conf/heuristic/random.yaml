defaults: [heuristic_schema, _self_]
name: random
at_test: false
