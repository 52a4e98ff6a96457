# DMCA among Proposed(3C) humans in square_cross with the steering prior of dmca_proposed_3c_steer.yaml and
# wider exploration noise: sigma = exp(-0.5) = 0.61 of the normalized command at the start, where the
# robot recipes use 0.14. Without the prior that noise random-walks the heading into the walls and the
# robot learns to stand still (docs/robots.md § P5); the prior turns it back towards the goal, so the
# robot can explore ways round people. Not in DMCA; the paper's reward, goals and protocol otherwise.
#   torchrl-crowd train recipes/robot/dmca_proposed_3c_steer_explore.yaml run.seed=S run.max_iterations=60
# Measured (3 seeds, iteration 60; docs/robots.md § "The prior with more frames or wider exploration noise"):
#   Table II SR 0.740 +- 0.020 against 0.699 +- 0.038 for dmca_sfm_c_steer_explore.yaml (z = 6.64),
#   0.715 +- 0.013 with robot.init_log_std=-1.0 (sigma 0.37) and 0.644 +- 0.024 with sigma 0.14;
#   NT 6.75 s; circle_cross among Proposed(3C) still 0.369. Not the default.
base: dmca_proposed_3c_steer.yaml
run:
  name: dmca_proposed_3c_steer_explore
robot:
  init_log_std: -0.5
