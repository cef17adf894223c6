# The expert: knows only the black box, and answers the actions the black box accepts now.
defaults: [/schema/oracle/expert@_here_, _self_]
name: expert
error_rate: 0.0
gamma: 0.9
