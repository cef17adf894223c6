defaults: [heuristic_schema, _self_]
name: always
at_test: false
