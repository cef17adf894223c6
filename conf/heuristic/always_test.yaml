defaults: [heuristic_schema, _self_]
name: always
at_test: true   # the paper's "Always Train+Test"
