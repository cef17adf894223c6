defaults: [heuristic_schema, _self_]
name: util
beta: 0.95
at_test: false
