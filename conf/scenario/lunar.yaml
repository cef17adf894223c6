# Lunar Lander shared control: the black box is the operator (gymnasium's
# heuristic pilot), the control is the fuel system {withhold, inject}; restriction
# protocol. One training epoch is one episode of up to `episode_steps` steps.
defaults: [/schema/scenario/lunar@_here_, _self_]
kind: lunar
name: lunar
operator: heuristic      # heuristic | laggy (repeats its last action, p=0.8) | noisy (random action, p=0.15)
operator_p: null         # null: the operator's default probability
episode_steps: 200
test_episodes: 5
render: false            # true: save one test episode as test_episode.gif in the run folder
edges:                   # 4 edges per coordinate: 5 bins each, 5^6 control states. These are
                         # 5 equal-width bins between the bounds of gymnasium's observation space
                         # (x, y in [-2.5, 2.5]; velocities in [-10, 10]; angle in [-2pi, 2pi])
  x: [-1.5, -0.5, 0.5, 1.5]
  y: [-1.5, -0.5, 0.5, 1.5]
  vx: [-6.0, -2.0, 2.0, 6.0]
  vy: [-6.0, -2.0, 2.0, 6.0]
  angle: [-3.769911, -1.256637, 1.256637, 3.769911]
  angular_velocity: [-6.0, -2.0, 2.0, 6.0]
