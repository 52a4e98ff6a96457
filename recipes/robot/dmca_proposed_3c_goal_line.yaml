# DMCA among Proposed(3C) humans in square_cross, each episode's goal drawn anywhere on the top goal
# line (not in the paper, whose robot heads for the top-right corner or the top wall's middle): the
# goal's bearing from the start then spans 30° (straight ahead to the far corner), meant to make the route
# depend on the goal input rather than on the room. The paper's reward, no time cost, no heading noise.
# Evaluation of the card uses the same line; Table II keeps its own scenarios.
#   torchrl-crowd train recipes/robot/dmca_proposed_3c_goal_line.yaml run.seed=S run.max_iterations=60
# Measured (3 seeds, iteration 60; docs/robots.md § "Goals anywhere on the top line"): Table II SR
#   0.510 +- 0.104 against 0.686 +- 0.160 with the paper's goals (timeouts 0.388); with robot.time_penalty=0.5
#   0.621 +- 0.239. In circle_cross the robots go round the crowd along a wall (3.0-3.5 m off the line). Not adopted.
base: dmca_proposed_3c.yaml
run:
  name: dmca_proposed_3c_goal_line
env:
  kwargs:
    scenario_kwargs:
      robot_goals: line
