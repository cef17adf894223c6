defaults: [/schema/scenario/automata@_here_, _self_]
# Strategy: at g2 the myopically successful action leads into a trap;
# the right one fails once and then loops without failures.
kind: automata
name: strategy
actions: [a, b, c]
control:
  initial: g1
  transitions: {g1: {a: g2}, g2: {b: g3, c: g4}, g3: {b: g3}, g4: {c: g4}}
black_box:
  initial: e1
  transitions: {e1: {b: e2, c: e3}, e2: {a: e4}, e3: {a: e5}, e4: {c: e6}, e5: {b: e7}, e6: {b: e6}, e7: {c: e7}}
