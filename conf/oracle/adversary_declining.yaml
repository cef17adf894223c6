defaults: [/schema/oracle/adversary@_here_, _self_]
# The adversary, with its trust learned: the control stops following it once it
# trusts it below 1/2 (the queries still count).
name: adversary
decline: true
