# proposed_6c_pace.yaml with a detour cost (10 per metre walked beyond the progress to the goal, both
# stages): a straight walk is then worth more than an equally fast arc, which the paper's reward pays
# alike (docs/training.md, "A detour cost: straighter walks"). Not the paper's reward: an option.
# At its 400 iterations stage 2 does not meet its constraint (lambda at its cap, codes at chance); with
# env.human_detour_penalty=3.0 (stage 1 optimal_tp2_detour3) and run.max_iterations=800
# collector.total_frames=1638400 the codes separate on positions (docs/training.md).
# Stage 1 with the same costs first:
#   torchrl-crowd train recipes/crowd/optimal.yaml env.scenario=open_room env.n_humans=3 \
#       env.human_time_penalty=2.0 env.human_detour_penalty=10.0 run.name=optimal_tp2_detour10 run.target_success=0.96
#   torchrl-crowd train recipes/crowd/proposed_6c_straight.yaml
base: proposed_6c_pace.yaml
run:
  name: proposed_6c_straight
env:
  human_detour_penalty: 10.0
lagrangian:
  stage1_checkpoint: runs/crowd/optimal_tp2_detour10-{env.scenario}-{env.n_humans}h/checkpoints/last.pt
