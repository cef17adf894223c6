defaults: [/schema/oracle/human@_here_, _self_]
# A person answers the queries in the terminal (tsc/people.py). Use a heuristic that
# asks less than "always" (util, entropy, rl) or a heuristic.budget.
name: human
sees: all        # all: the black box's state too, as the teacher knows it; control: only what the control sees
answers: null    # a file of answers, one per line, instead of the terminal (a pipe on stdin works too)
