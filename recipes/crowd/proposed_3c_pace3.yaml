# proposed_3c_pace.yaml with three times the time cost (3 per second of walking, both stages): the humans walk
# the real people's routes within 10 % of their pace, at a price in success and in how reliably the codes separate
# (docs/training.md, "F in circle_cross ..., and with a larger time cost"; 3 seeds: 1.107 +- 0.011 m/s against the
# people's 1.209, ADE20 0.201 +- 0.029, success 0.89 +- 0.04, position-only code accuracy 0.69 / 0.30 / 0.74).
# Stage 1 with the same time cost first:
#   torchrl-crowd train recipes/crowd/optimal.yaml env.scenario=open_room env.n_humans=3 \
#       env.human_time_penalty=3.0 run.name=optimal_tp3 run.target_success=0.96
#   torchrl-crowd train recipes/crowd/proposed_3c_pace3.yaml
base: proposed_3c_pace.yaml
run:
  name: proposed_3c_pace3
env:
  human_time_penalty: 3.0
lagrangian:
  stage1_checkpoint: runs/crowd/optimal_tp3-{env.scenario}-{env.n_humans}h/checkpoints/last.pt
