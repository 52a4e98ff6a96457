# DMCA among Proposed(3C) humans in square_cross, trained so that it must read where its goal is
# (not in the paper): the robot starts each training episode at a uniformly random heading
# (env.heading_noise: pi) instead of facing its goal, and pays the time cost of docs/robots.md
# § The freezing robot. Evaluation keeps the scenarios as they are (robots start facing the goal).
#   torchrl-crowd train recipes/robot/dmca_proposed_3c_heading.yaml run.seed=S run.max_iterations=60
# Measured at 60 iterations (2 seeds): training success <= 0.03, no better transfer (docs/robots.md).
base: dmca_proposed_3c.yaml
run:
  name: dmca_proposed_3c_heading
env:
  heading_noise: 3.141592653589793   # rad: any initial heading
robot:
  time_penalty: 0.5                  # per second of the episode (a timeout costs 12.5)
