# DMCA among SFM-C humans in the square_cross room of dmca_proposed_3c_steer_neighbours.yaml (the slots
# next to the robot's start dealt to humans), with its steering prior and sigma 0.61: the SFM-C arm of
# that comparison, the same settings but the training crowd.
#   torchrl-crowd train recipes/robot/dmca_sfm_c_steer_neighbours.yaml run.seed=S run.max_iterations=60
# Measured (3 seeds, iteration 60; docs/robots.md § "Humans next to the robot's start"): Table II SR
#   0.735 +- 0.061 (0.753 / 0.652 / 0.799), below the Proposed(3C) arm's 0.835 +- 0.060 (z = 17.7); 0.699 +- 0.038
#   in the default room; 0.742 +- 0.034 with run.max_iterations=120. Not the default.
base: dmca_sfm_c_steer_explore.yaml
run:
  name: dmca_sfm_c_steer_neighbours
env:
  kwargs:
    scenario_kwargs:
      robot_neighbours: dealt
