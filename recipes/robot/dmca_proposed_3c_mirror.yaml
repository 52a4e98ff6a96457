# DMCA among Proposed(3C) humans in square_cross, each training episode reflected across x and/or y
# (not in the paper; env.mirror, scenarios.Mirror): the robot starts in any of the four corners instead of
# always the bottom-left one, so it cannot learn one route by heart and must read its goal. With the start
# heading jitter and time cost of dmca_proposed_3c_heading.yaml. Evaluation keeps the scenarios as they are.
#   torchrl-crowd train recipes/robot/dmca_proposed_3c_mirror.yaml run.seed=S run.max_iterations=60
# Measured (docs/robots.md, "Mirrored training rooms"): from scratch (1 seed, 60 iterations) it did not learn
# (training success <= 0.16, then the robot froze); fine-tuned for 30 iterations from the +-pi/8 robots
# (robot.init_from, 2 seeds) circle_cross SR went 0.58 / 0.62 -> 0.47 / 0.28. Not adopted.
base: dmca_proposed_3c_heading.yaml
run:
  name: dmca_proposed_3c_mirror
env:
  mirror: xy
