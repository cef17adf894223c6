defaults: [/schema/scenario/automata@_here_, _self_]
# Combination lock "aba": only a, b, a opens the lock; any wrong letter
# sends the black box to the sink s4, after which the control fails forever.
kind: automata
name: combination_lock
actions: [a, b, c]
control:
  initial: g0
  transitions: {g0: {a: g1, b: g1}, g1: {a: g2, b: g2}, g2: {a: g3, b: g3}, g3: {c: g3}}
black_box:
  initial: s0
  transitions: {s0: {a: s1, b: s4}, s1: {b: s2, a: s4}, s2: {a: s3, b: s4}, s3: {c: s3}, s4: {a: s4, b: s4}}
