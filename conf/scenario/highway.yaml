# Lane changes (the paper's Example 1) on highway-env's highway-fast-v0: the black box
# is the driver, the control allows or restricts each lane change it wants (a restricted
# change keeps the lane; speed actions pass). One training epoch is one episode of up to
# `episode_steps` decisions, one a second. Needs: pip install -e '.[highway]'
defaults: [/schema/scenario/highway@_here_, _self_]
kind: highway
name: highway
driver: impatient        # impatient (changes whenever a leader slows it, no mirror) | cautious (MOBIL) | careless (random)
driver_p: null           # careless: its lane-change probability per step (null: 0.2)
lanes: 3
vehicles: 8              # highway-env's vehicles_count: the traffic spawned ahead of the ego
density: 1.5             # highway-env's vehicles_density
episode_steps: 30
test_episodes: 10
min_gap: 5.0             # the teacher: a lane change is unsafe if a gap in the target lane is below min_gap [m]
min_ttc: 3.0             # ... or the time to collision with the vehicle ahead or behind there is below min_ttc [s]
render: false            # true: save one test episode as test_episode.gif in the run folder
simulation_frequency: 5  # highway-env's simulation steps per decision (highway-fast's 5); fewer: cheaper, coarser, other numbers
fast_traffic: true       # tsc's faster copies of highway-env's hot methods: the same traffic bit for bit; false: untouched
edges:                   # the control's view of the signalled lane: 4 x 2 x 3 x 1 bins, 25 states
  front_gap: [0.0, 10.0, 25.0]   # bumper-to-bumper gap to the vehicle ahead [m] (negative: beside)
  front_closing: [0.0]           # the speed at which that gap closes [m/s]
  rear_gap: [0.0, 10.0]          # ... to the vehicle behind
  rear_closing: []               # not seen
