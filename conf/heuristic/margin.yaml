# Margin Train: ask when the two likeliest actions' probabilities differ by less than delta.
defaults: [/schema/heuristic/margin@_here_, _self_]
name: margin
delta: 0.2
at_test: false
