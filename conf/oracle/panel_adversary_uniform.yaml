defaults: [/schema/oracle/panel@_here_, _self_]
# The teacher and an adversary, asked alike (no learned trust).
name: panel
members: [teacher, adversary]
chooser: uniform
