defaults: [/schema/scenario/automata@_here_, _self_]
# Cases: the black box's hidden choice at (g1, e1) decides whether the
# control must loop a,b or a,c; the choice is random, so it cannot be learned.
kind: automata
name: cases
actions: [a, b, c]
control:   {initial: g1, transitions: {g1: {a: g2}, g2: {b: g1, c: g1}}}
black_box: {initial: e1, transitions: {e1: {b: e2, c: e3}, e2: {a: e4}, e3: {c: e5}, e4: {b: e2}, e5: {a: e3}}}
