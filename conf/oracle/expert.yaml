defaults: [/schema/oracle/expert@_here_, _self_]
# The expert: knows only the black box, answers the actions it accepts now.
name: expert
error_rate: 0.0
gamma: 0.9
