defaults: [/schema/oracle/panel@_here_, _self_]
# Several oracles: when the gate queries, the chooser picks whom to ask.
#   chooser trust: the member of highest learned trust (+ an exploration bonus in training);
#   uniform: any member. Trust in a member: the steps that succeeded and failed among the
#   `horizon` steps from its followed answer on, on a Beta(1, 1) prior; `memory` < 1
#   forgets old evidence; frozen at test. decline: do not follow a member trusted below 1/2.
name: panel
members: [teacher, expert]   # teacher, expert, adversary or drifting (see oracle.first/then/after)
chooser: trust
horizon: 5
decline: false
memory: 1.0
explore: 1.0
gamma: 0.9
