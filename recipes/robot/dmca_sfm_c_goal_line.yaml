# DMCA among SFM-C humans with the goal drawn anywhere on square_cross's top goal line: the
# equal-settings baseline of dmca_proposed_3c_goal_line.yaml for Table II's Proposed-vs-SFM-C test.
#   torchrl-crowd train recipes/robot/dmca_sfm_c_goal_line.yaml run.seed=S run.max_iterations=60
# Measured: docs/robots.md § "Goals anywhere on the top line".
base: dmca_sfm_c.yaml
run:
  name: dmca_sfm_c_goal_line
env:
  kwargs:
    scenario_kwargs:
      robot_goals: line
