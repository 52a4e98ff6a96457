# DMCA among SFM-C humans in square_cross with the start-heading randomization and time cost of
# dmca_proposed_3c_heading.yaml: the equal-settings baseline for Table II's Proposed-vs-SFM-C test.
# Each training episode the robot starts turned by U(-pi/8, pi/8) from facing its goal; evaluation
# keeps the scenarios as they are.
#   torchrl-crowd train recipes/robot/dmca_sfm_c_heading.yaml run.seed=S run.max_iterations=60
# Measured (3 seeds, iteration 60; docs/robots.md): Table II SR 0.640 +- 0.059 against 0.653 +- 0.064 for
# dmca_proposed_3c_heading.yaml; ahead in circle_cross, behind among the RL crowds of square_cross.
base: dmca_sfm_c.yaml
run:
  name: dmca_sfm_c_heading
env:
  heading_noise: 0.39269908169872414   # rad (pi/8)
robot:
  time_penalty: 0.5                    # per second of the episode (a timeout costs 12.5)
