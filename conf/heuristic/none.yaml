defaults: [heuristic_schema, _self_]
name: none
at_test: false
