# Proposed(3C) whose codes change how people walk (docs/training.md, "What the codes change in how
# people walk"): the paper's method plus three options measured there.
#   - q(z|s) reads the onlooker's view of the walk (MotionFeature), not f_beta;
#   - the critic reads z, so V_aux can predict log q(z|s);
#   - the PI constraint compares measured episode returns with stage 1's (no critic in it),
#     alpha 0.8, ki 0.2, lambda_max 10;
#   - a time cost on walking (the paper's reward has none), so people keep their pace.
# Stage 1 must be trained with the same time cost:
#   torchrl-crowd train recipes/crowd/optimal.yaml env.scenario=open_room env.n_humans=3 \
#       env.human_time_penalty=1.0 run.name=optimal_tp
#   torchrl-crowd train recipes/crowd/proposed_3c_motion.yaml
base: proposed_3c.yaml
run:
  name: proposed_3c_motion
  target_success: null   # run the whole budget; best.pt keeps the most identifiable iterate at high success
env:
  scenario: open_room
  n_humans: 3
  human_time_penalty: 1.0
model:
  discriminator_input: motion
  critic_latent: true
lagrangian:
  constraint_states: episode_return
  alpha: 0.8
  ki: 0.2
  lambda_max: 10.0
  stage1_checkpoint: runs/crowd/optimal_tp-{env.scenario}-{env.n_humans}h/checkpoints/last.pt
collector:
  total_frames: 819200
