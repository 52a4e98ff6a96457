# DMCA among SFM-C humans with the steering prior of dmca_proposed_3c_steer.yaml: its equal-settings
# baseline for Table II's Proposed-vs-SFM-C test.
#   torchrl-crowd train recipes/robot/dmca_sfm_c_steer.yaml run.seed=S run.max_iterations=60
# Measured (3 seeds, iteration 60): Table II SR 0.542 +- 0.024, below the untrained robot's 0.574.
base: dmca_sfm_c.yaml
run:
  name: dmca_sfm_c_steer
robot:
  goal_steer: 1.0
