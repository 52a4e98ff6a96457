# DMCA among Proposed(3C) humans in square_cross with the steering prior and sigma 0.61 of
# dmca_proposed_3c_steer_explore.yaml, in a room whose slots next to the robot's start are dealt to humans
# too (SquareCross(robot_neighbours="dealt")): a human may start 1.3 m in front of the robot and cross its
# way in the first seconds, or walk head-on towards its start. The default room keeps those slots free, so
# a robot trained there never meets the early crossings of circle_cross's neighbouring slots, where the
# sigma 0.61 robots collide (docs/robots.md § "Humans next to the robot's start"). Not in the paper,
# whose room this otherwise is; the paper's reward and protocol.
#   torchrl-crowd train recipes/robot/dmca_proposed_3c_steer_neighbours.yaml run.seed=S run.max_iterations=60
# Measured (3 seeds, iteration 60; docs/robots.md § "Humans next to the robot's start"): Table II SR
#   0.835 +- 0.060 (0.819 / 0.772 / 0.915) against 0.740 +- 0.020 in the default room (z = 16.8) and
#   0.735 +- 0.061 for dmca_sfm_c_steer_neighbours.yaml (z = 17.7); circle_cross among Proposed(3C) 0.789,
#   among P-RL 0.517. With run.max_iterations=120 (--resume): 0.885 +- 0.016 against 0.742 +- 0.034 for the
#   SFM-C arm (z = 26.6); seed 0 is the shipped dmca/proposed_3c_neighbours. With run.max_iterations=180:
#   0.919 +- 0.027 (SR STD 0.065). The best recipe measured; not the default.
base: dmca_proposed_3c_steer_explore.yaml
run:
  name: dmca_proposed_3c_steer_neighbours
env:
  kwargs:
    scenario_kwargs:
      robot_neighbours: dealt
