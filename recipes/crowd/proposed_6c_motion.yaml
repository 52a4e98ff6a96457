# Proposed(6C) whose codes change how people walk: recipes/crowd/proposed_3c_motion.yaml (the paper's
# method plus the motion discriminator, the z-conditioned critic, the measured-return constraint and a
# time cost; docs/training.md, "What the codes change in how people walk") with six codes.
# Stage 1 must be trained with the same time cost:
#   torchrl-crowd train recipes/crowd/optimal.yaml env.scenario=open_room env.n_humans=3 \
#       env.human_time_penalty=1.0 run.name=optimal_tp
#   torchrl-crowd train recipes/crowd/proposed_6c_motion.yaml
base: proposed_3c_motion.yaml
run:
  name: proposed_6c_motion
latent:
  n_codes: 6
