# A feed-forward network (TorchRL's MLP) per run over the control's observation and its last action's outcome.
defaults: [/schema/learner/mlp@_here_, _self_]
name: mlp
hidden_sizes: [64, 64]
activation: tanh     # tanh | relu | elu
optimizer: adam      # adam | sgd
lr: 0.01
clip_norm: 5.0
failure_sign: true
action_weights: null   # an action's weight in the loss as the right answer, by name (e.g. {restrict: 10}); null: all 1 (the paper's)
