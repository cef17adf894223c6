defaults: [/schema/oracle/panel@_here_, _self_]
# The teacher and an oracle that answers as the teacher for its first 4,000 training
# queries and as an adversary after; trust forgets old evidence (memory 0.98), so it
# follows the change.
name: panel
members: [teacher, drifting]
chooser: trust
memory: 0.98
first: teacher
then: adversary
after: 4000
