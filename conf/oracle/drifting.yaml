defaults: [/schema/oracle/drifting@_here_, _self_]
# Answers as `first` for its first `after` training queries, then as `then`.
name: drifting
first: teacher
then: adversary
after: 300
gamma: 0.9
