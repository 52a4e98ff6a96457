# DMCA among SFM-C humans with the steering prior and the wider exploration noise of
# dmca_proposed_3c_steer_explore.yaml (sigma 0.61 at the start): the SFM-C arm of that comparison, the
# same settings but the training crowd.
#   torchrl-crowd train recipes/robot/dmca_sfm_c_steer_explore.yaml run.seed=S run.max_iterations=60
# Measured (3 seeds, iteration 60; docs/robots.md § "The prior with more frames or wider exploration noise"):
#   Table II SR 0.699 +- 0.038, below the Proposed(3C) arm's 0.740 +- 0.020 (z = 6.64); 0.678 +- 0.020
#   with robot.init_log_std=-1.0 (sigma 0.37). Not the default.
base: dmca_sfm_c_steer.yaml
run:
  name: dmca_sfm_c_steer_explore
robot:
  init_log_std: -0.5
