defaults: [/schema/oracle/lazy@_here_, _self_]
# The teacher, silent with probability p_silent when asked: the control acts on its own, and the query counts.
name: lazy
p_silent: 0.5
gamma: 0.9
