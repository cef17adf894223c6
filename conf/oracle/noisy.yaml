defaults: [/schema/oracle/noisy@_here_, _self_]
# The teacher, wrong with probability error_rate (an action outside its answer set).
name: noisy
error_rate: 0.2
gamma: 0.9
