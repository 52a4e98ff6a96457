# Table I-like evaluation: crowd models re-enact real ETH/UCY interactions (2-3 people, 3.5 x 3.5 m).
#   torchrl-crowd eval recipes/eval/table1.yaml [--out DIR] [key.path=value ...]
# e.g. data.root=/data/eth_ucy  replay.samples=5  models.rule_based=[orca]
# Relative paths are relative to the project root (the folder holding pyproject.toml).

data:
  root: ../shared/data/eth_ucy        # the ETH/UCY folder (see its README for format and attribution)
  format: sgan                        # frame ped x y; biwi_eth* rows are 0.667 s apart (fixed in the loader)
  frame_rate: null                    # frame ids per second; null: the format's default
  columns: null                       # csv only: {id: ped, time: t, x: px, y: py} (header names or 0-based indices)
  delimiter: null                     # csv only: one character; null: detected
  length_unit: 1.0                    # metres per file unit (0.01 for centimetres)
  scenes:                             # the five leave-one-out test scenes
    eth: [raw/all_data/biwi_eth.txt]
    hotel: [raw/all_data/biwi_hotel.txt]
    univ: [raw/all_data/students001.txt, raw/all_data/students003.txt]
    zara1: [raw/all_data/crowds_zara01.txt]
    zara2: [raw/all_data/crowds_zara02.txt]

interactions:                         # torchrl_crowd.data.extract_interactions (docs/data.md); 0 or null: a rule off
  verbose: false                      # true: print what each rule rejected, per recording
  window_size: 3.5                    # m, the paper's workspace
  dt: 0.4                             # s, every recording is resampled to it
  min_agents: 2
  max_agents: 3
  interaction_distance: 2.0           # m, a seed pair's closest approach
  ignore_distance: 2.0                # m, people who never come closer stay out of the episode
  static_speed: 0.3                   # m/s
  group_distance: 1.5                 # m    } pairs this close and this alike in velocity
  group_velocity_difference: 0.4      # m/s  } walk together: excluded
  min_duration: 2.0                   # s
  min_travel: 1.5                     # m
  v_pref_quantile: 0.9
  radius: 0.3                         # m

replay:
  samples: 20                         # k of ADE_k / FDE_k
  sim_dt: 0.1                         # s, simulation step (a divisor of interactions.dt)
  goal_tolerance: 0.1                 # m, a simulated human has arrived this close to its goal
  seed: 0
  device: cpu

models:
  rule_based: [sfm_a, sfm_c, orca, pt_orca, constant_velocity]
  learned: []                         # checkpoint paths; a missing one is an error
  learned_glob: runs/crowd/*/checkpoints/last.pt   # optional; no match -> a printed note
  data_driven: [spdiff/ucy]           # SPDiff trained on UCY (docs/spdiff.md); zoo names or checkpoint paths
  # 5 DDIM steps (sampler: ddpm runs all 50); contact guidance 1.0 with a 0.15 m margin (0: the model as trained)
  data_driven_kwargs: {sampler: ddim, sample_steps: 5, contact_guidance: 1.0, contact_margin: 0.15}

metrics:
  bins: 20
  ranges: {nn_dist: [0.0, 3.5], winding: [-3.5, 3.5]}

figures:
  episode: null                       # episode of trajectories.png; null: the 2-person pass that winds most
  samples: 20

out: runs/eval/table1
