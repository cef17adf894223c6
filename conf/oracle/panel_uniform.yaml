defaults: [/schema/oracle/panel@_here_, _self_]
# The teacher and the expert, asked alike (no learned trust).
name: panel
members: [teacher, expert]
chooser: uniform
