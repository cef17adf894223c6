defaults: [/schema/oracle/panel@_here_, _self_]
# The teacher and an adversary, chosen by learned trust.
name: panel
members: [teacher, adversary]
chooser: trust
