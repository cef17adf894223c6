defaults: [/schema/oracle@_here_, _self_]
name: teacher
error_rate: 0.0
gamma: 0.9
