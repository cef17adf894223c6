defaults: [/schema/oracle/teacher@_here_, _self_]
# The teacher: knows the whole system, answers the control actions of highest long-run value.
name: teacher
error_rate: 0.0
gamma: 0.9
