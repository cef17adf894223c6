defaults: [/schema/oracle@_here_, _self_]
# The teacher, wrong with probability error_rate (an action outside its answer set).
name: teacher
error_rate: 0.2
gamma: 0.9
