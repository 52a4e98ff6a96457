# DMCA among Proposed(3C) humans in square_cross with a steering prior in the actor (not in DMCA): the mean
# turn is tanh(raw + k*h_g), h_g the goal's bearing in the robot frame, so the untrained robot turns towards
# its goal like a pure-pursuit controller and training learns the departures from it (avoiding people and
# walls). Meant for the robots that steer by the training room's walls and ignore their goal elsewhere
# (docs/robots.md § "What the failing robots run into"). The paper's reward, goals and protocol otherwise.
#   torchrl-crowd train recipes/robot/dmca_proposed_3c_steer.yaml run.seed=S run.max_iterations=60
# Measured (3 seeds, iteration 60; docs/robots.md § "A steering prior towards the goal"): Table II SR
#   0.644 +- 0.024 against 0.542 +- 0.024 for dmca_sfm_c_steer.yaml (z = 15.07) and 0.686 +- 0.160 without
#   the prior; no wall hit, no timeout, 0.2-0.6 m off the start-goal line in circle_cross. Not the default.
base: dmca_proposed_3c.yaml
run:
  name: dmca_proposed_3c_steer
robot:
  goal_steer: 1.0   # rad^-1: at h_g = 1 rad the prior turns at tanh(1) = 0.76 of omega_max (pi rad/s)
