# SPDiff (Chen et al., AAAI 2024), the paper's data-driven crowd: a diffusion model of each person's
# next acceleration, trained on real UCY walks (zara01, zara02, univ = students001 + students003,
# their first ~80 % of frames); the ETH scenes stay out of training. docs/spdiff.md
#   torchrl-crowd train recipes/crowd/spdiff.yaml [key=value ...] [--out DIR] [--resume]
run:
  name: spdiff_ucy
  learner: spdiff          # selects torchrl_crowd.crowds.spdiff_train (no env, no RL)
  out_dir: runs/spdiff/ucy   # not under runs/crowd/: the eval's learned_glob reads LearnedCrowd runs there
  seed: 0
  threads: 1
  max_minutes: 30.0        # wall-clock budget; the run stops (and stays resumable) when it is spent
  device: cpu
data:
  root: ../shared/data/eth_ucy
  train: [raw/train/crowds_zara01_train.txt, raw/train/crowds_zara02_train.txt,
          raw/train/students001_train.txt, raw/train/students003_train.txt]
  val: [raw/val/crowds_zara01_val.txt, raw/val/crowds_zara02_val.txt,
        raw/val/students001_val.txt, raw/val/students003_val.txt]
  goal_horizon: [3, 15]    # data steps (0.4 s) ahead of a near destination
  final_goal_fraction: 0.5 # else the destination is the end of the person's track
  v_pref_quantile: 0.9     # as the replay's episodes (interactions.v_pref_quantile)
model:
  history: 4               # past velocities read (1.6 s)
  neighbours: 6            # nearest agents read (the original's topk_ped)
  neighbour_radius: 4.0    # m (the original's dist_threshold_ped)
  hidden: 64
  time_embedding: 16
  diffusion_steps: 50      # the original's schedule: 50 steps, beta linear in [1e-4, 0.05]
  beta_start: 1.0e-4
  beta_end: 0.05
  model_dt: 0.4            # s, the data's step
  tau_init: 1.0            # s, initial relaxation time of the driving force (learned)
optim:
  lr: 1.0e-3
  weight_decay: 1.0e-5
  batch_size: 1024
  steps_per_iteration: 250
  iterations: 120          # the validation loss is lowest near 100 (then it overfits); best.pt is exported
  val_samples: 8192
checkpoint:
  keep: 3
