# Lunar Lander shared control (SPEC §2.6): the black box is the operator (gymnasium's
# heuristic pilot), the control is the fuel system {withhold, inject}; restriction
# protocol. One training epoch is one episode of up to `episode_steps` steps.
defaults: [lunar_schema, _self_]
kind: lunar
name: lunar
operator: heuristic      # heuristic | laggy (repeats its last action, p=0.8) | noisy (random action, p=0.15)
operator_p: null         # null: the operator's default probability
episode_steps: 200
test_episodes: 5
render: false            # true: save one test episode as test_episode.gif in the run folder
edges:                   # 4 edges per coordinate: 5 bins each, 5^6 control states
  x: [-0.5, -0.15, 0.15, 0.5]
  y: [0.2, 0.5, 0.9, 1.3]
  vx: [-0.5, -0.15, 0.15, 0.5]
  vy: [-0.8, -0.4, -0.15, 0.1]
  angle: [-0.3, -0.1, 0.1, 0.3]
  angular_velocity: [-0.3, -0.1, 0.1, 0.3]
