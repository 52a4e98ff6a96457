# DMCA among SFM-C humans with the goal drawn anywhere on square_cross's top goal line: the
# equal-settings baseline of dmca_proposed_3c_goal_line.yaml for Table II's Proposed-vs-SFM-C test.
#   torchrl-crowd train recipes/robot/dmca_sfm_c_goal_line.yaml run.seed=S run.max_iterations=60
# Measured (3 seeds, iteration 60): Table II SR 0.502 +- 0.008 against 0.670 +- 0.136 with the paper's goals.
base: dmca_sfm_c.yaml
run:
  name: dmca_sfm_c_goal_line
env:
  kwargs:
    scenario_kwargs:
      robot_goals: line
