# proposed_3c_motion.yaml with twice the time cost (2 per second of walking, both stages): the codes
# still change how people walk, and the humans keep closer to the real people's pace
# (docs/training.md, "F in circle_cross ..., and with a larger time cost").
# Stage 1 with the same time cost first:
#   torchrl-crowd train recipes/crowd/optimal.yaml env.scenario=open_room env.n_humans=3 \
#       env.human_time_penalty=2.0 run.name=optimal_tp2 run.target_success=0.96
#   torchrl-crowd train recipes/crowd/proposed_3c_pace.yaml
base: proposed_3c_motion.yaml
run:
  name: proposed_3c_pace
env:
  human_time_penalty: 2.0
lagrangian:
  stage1_checkpoint: runs/crowd/optimal_tp2-{env.scenario}-{env.n_humans}h/checkpoints/last.pt
