# The paper's learner (Iosti et al.'s LSTM over the one-hot (last action, control state)).
defaults: [/schema/learner/iosti@_here_, _self_]
name: iosti
hidden_size: 5
lr: 0.1
lookahead: 0
clip_norm: 5.0
forget_bias: 1.0
grad_mode: history   # history (the reference engine's) | truncated (one step) | recompute (needs engine=autograd)
loss_input: probs    # probs: log-softmax of the softmax output (the reference engine's) | logits
engine: fused        # fused (native) | forward (forward sensitivities in torch) | autograd (the literal reference)
failure_sign: true   # the input entry is -1 after a failed step; false: always +1
action_weights: null   # an action's weight in the loss as the right answer, by name (e.g. {restrict: 10}); null: all 1 (the paper's)
