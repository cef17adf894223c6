# The paper's "RL Train+Test": a Q-learned gate decides when to query, in training and (greedy, frozen) at test.
defaults: [/schema/heuristic/rl@_here_, _self_]
name: rl
at_test: true       # the paper's "RL Train+Test" (greedy, frozen Q at test)
epsilon: 0.05
alpha: 0.5
gamma: 0.9
reward_success: 50.0
reward_failure: -0.3
reward_streak: 50.0  # extra reward once the last `streak_length` steps all succeeded
streak_length: 5
