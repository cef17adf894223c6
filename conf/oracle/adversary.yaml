defaults: [/schema/oracle/adversary@_here_, _self_]
# Answers the executable action of lowest teacher value: it misleads on purpose.
# oracle.decline=true lets the control learn to stop following it (its trust is learned).
name: adversary
error_rate: 0.0
gamma: 0.9
