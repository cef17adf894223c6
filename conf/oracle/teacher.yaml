# The teacher: knows the whole joint system, and answers the control actions of highest long-run value in it.
defaults: [/schema/oracle/teacher@_here_, _self_]
name: teacher
error_rate: 0.0
gamma: 0.9
