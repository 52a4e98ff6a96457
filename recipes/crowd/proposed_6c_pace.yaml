# proposed_3c_pace.yaml with six codes: twice the time cost (both stages), the codes change how people walk.
# On the real ETH/UCY people the closest learned crowd (docs/training.md, "F in circle_cross ..., and with a
# larger time cost"; shipped as proposed_6c_pace/open_room, seed 0).
# Stage 1 with the same time cost first:
#   torchrl-crowd train recipes/crowd/optimal.yaml env.scenario=open_room env.n_humans=3 \
#       env.human_time_penalty=2.0 run.name=optimal_tp2 run.target_success=0.96
#   torchrl-crowd train recipes/crowd/proposed_6c_pace.yaml
base: proposed_3c_pace.yaml
run:
  name: proposed_6c_pace
latent:
  n_codes: 6
