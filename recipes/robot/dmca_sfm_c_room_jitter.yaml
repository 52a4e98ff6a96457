# DMCA among SFM-C humans in square_cross, with the room randomized during training (not in the paper):
# each wall moved out by U(0, 2.5) m per episode, and 20 % of the episodes without walls in scan range.
# Evaluation keeps the rooms as they are (docs/robots.md § Room and heading randomization in training).
#   torchrl-crowd train recipes/robot/dmca_sfm_c_room_jitter.yaml run.seed=S run.max_iterations=60
# Measured at 60 iterations (1 seed): the robot froze (timeouts 0.67 in training) and did not transfer better.
base: dmca_sfm_c.yaml
run:
  name: dmca_sfm_c_room_jitter
env:
  wall_shift: 2.5       # m; square_cross 3.7 x 5.6 m grows up to 8.7 x 10.6 m (circle_cross is 8 x 8 m)
  open_fraction: 0.2    # open_room has no walls at all
