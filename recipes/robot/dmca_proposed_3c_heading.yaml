# DMCA among Proposed(3C) humans in square_cross, trained to start turned away from its goal
# (not in the paper): each training episode the robot starts turned by U(-pi/8, pi/8) from facing its
# goal (env.heading_noise), and pays the time cost of docs/robots.md § The freezing robot.
# Evaluation keeps the scenarios as they are (robots start facing the goal).
#   torchrl-crowd train recipes/robot/dmca_proposed_3c_heading.yaml run.seed=S run.max_iterations=60
# Measured at 60 iterations (docs/robots.md § Room and heading randomization in training):
#   +-pi/8 (this recipe, 3 seeds): Table II SR 0.653 +- 0.064 against 0.566 +- 0.050 with the time cost alone
#   and 0.640 +- 0.059 for dmca_sfm_c_heading.yaml (3 seeds; z = 2.08, p = 0.019);
#   env.heading_noise=3.141592653589793 (2 seeds) and 0.785 (2 seeds, stopped early) did not learn;
#   run.max_iterations=120 (3 seeds) overfits square_cross: circle_cross SR 0.48 -> 0.12 (docs/robots.md,
#   "More frames overfit the training room"). Keep the 60-iteration budget.
base: dmca_proposed_3c.yaml
run:
  name: dmca_proposed_3c_heading
env:
  heading_noise: 0.39269908169872414   # rad (pi/8)
robot:
  time_penalty: 0.5                    # per second of the episode (a timeout costs 12.5)
