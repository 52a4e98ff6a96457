# DMCA among Proposed(3C) humans in square_cross, with the room randomized during training (not in the paper):
# as dmca_sfm_c_room_jitter.yaml, the crowd of dmca_proposed_3c.yaml.
#   torchrl-crowd train recipes/robot/dmca_proposed_3c_room_jitter.yaml run.seed=S run.max_iterations=60
# Measured at 60 iterations (1 seed): the robot froze (timeouts 0.61 in training), also with robot.time_penalty=0.5.
base: dmca_sfm_c_room_jitter.yaml
run:
  name: dmca_proposed_3c_room_jitter
crowd: proposed_3c/square_cross   # z drawn per human and episode, actions sampled as in the crowd's training
