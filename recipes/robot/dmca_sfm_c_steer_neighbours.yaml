# DMCA among SFM-C humans in the square_cross room of dmca_proposed_3c_steer_neighbours.yaml (the slots
# next to the robot's start dealt to humans), with its steering prior and sigma 0.61: the SFM-C arm of
# that comparison, the same settings but the training crowd.
#   torchrl-crowd train recipes/robot/dmca_sfm_c_steer_neighbours.yaml run.seed=S run.max_iterations=60
base: dmca_sfm_c_steer_explore.yaml
run:
  name: dmca_sfm_c_steer_neighbours
env:
  kwargs:
    scenario_kwargs:
      robot_neighbours: dealt
