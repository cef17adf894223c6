# The template domain (examples/my_domain.py): a push limiter on gymnasium's MountainCar-v0.
defaults: [/schema/scenario/my_domain@_here_, _self_]
kind: my_domain
driver_p: 0.1
episode_steps: 200
test_episodes: 3
