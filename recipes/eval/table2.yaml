# Table II: robot navigation among unseen crowds (the paper's protocol: 7 test scenarios, 4 humans,
# 500 episodes each, fixed seeds), plus a robustness suite of crowds no robot was trained with.
#   torchrl-crowd eval recipes/eval/table2.yaml [--out DIR] [key.path=value ...]
# e.g. episodes=100  missing=error  robots.dmca_sfm_c=[runs/robot/dmca_sfm_c-s0,runs/robot/dmca_sfm_c-s1]
#      scenarios.0.n_humans=6  robustness=[]
# Writes table2.{csv,md,json}, table2_scenarios.png and robustness.{csv,md,png} into `out`.
# Relative paths are relative to the project root (the folder holding pyproject.toml).

table: table2                  # selects the Table II runner (torchrl_crowd.eval.table2)
out: runs/eval/table2
episodes: 500                  # per (robot, training seed, scenario)
num_envs: 50                   # batched envs per evaluation: 10 episodes each
seed: 0                        # the same env seed for every robot: all robots start from the same episodes
device: cpu
threads: 1
sample: false                  # robots act with their Gaussian's mean
missing: skip                  # a robot or crowd not trained / exported yet: one-line skip (error: stop)

# label -> robot-zoo name (torchrl_crowd/robot_zoo/<network>/<crowd>.pt), run directory or checkpoint,
# or a list of them (one per training seed: reported as mean ± std across seeds);
# untrained:RECIPE is a robot recipe's networks before training (the reference a trained robot must beat)
robots:
  dmca_proposed_3c: dmca/proposed_3c
  dmca_ccp: dmca/ccp
  dmca_p_rl: dmca/p_rl
  dmca_sfm_c: dmca/sfm_c
  drl_vo_proposed_3c: drl_vo/proposed_3c
  drl_vo_ccp: drl_vo/ccp
  drl_vo_p_rl: drl_vo/p_rl
  drl_vo_sfm_c: drl_vo/sfm_c

# z-tested ("larger") against every other robot, pooled over scenarios (the paper tests
# Proposed(3C) against each baseline, per network)
reference: [dmca_proposed_3c, drl_vo_proposed_3c]

# the 7 unseen test scenarios (crowd: rule-based name, crowd-zoo name or checkpoint path;
# scenario_options: passed to the scenario's constructor). In circle_cross the robot crosses from
# (0, -R) to (0, R) as in CrowdNav, the circle crossing the paper cites; the robustness suite below
# keeps the harder variant with the robot on a random slot of the circle.
scenarios:
  - {name: sc_proposed, scenario: square_cross, crowd: proposed_3c/square_cross, n_humans: 4}
  - {name: sc_p_rl, scenario: square_cross, crowd: p_rl/square_cross, n_humans: 4}
  - {name: sc_sfm_c, scenario: square_cross, crowd: sfm_c, n_humans: 4}
  - {name: sc_sfm_a, scenario: square_cross, crowd: sfm_a, n_humans: 4}
  - {name: cc_proposed, scenario: circle_cross, scenario_options: {robot_start: south}, crowd: proposed_3c/circle_cross, n_humans: 4}
  - {name: cc_p_rl, scenario: circle_cross, scenario_options: {robot_start: south}, crowd: p_rl/circle_cross, n_humans: 4}
  - {name: cc_sfm_a, scenario: circle_cross, scenario_options: {robot_start: south}, crowd: sfm_a, n_humans: 4}

# crowds no robot was trained with: other rule-based models, Proposed(6C), denser crowds, another room,
# and circle_cross with the robot starting anywhere on the circle (any direction of travel)
# (open_room holds at most 3 humans next to a robot)
robustness:
  - {name: sc_orca, scenario: square_cross, crowd: orca, n_humans: 4}
  - {name: sc_pt_orca, scenario: square_cross, crowd: pt_orca, n_humans: 4}
  - {name: sc_const_vel, scenario: square_cross, crowd: constant_velocity, n_humans: 4}
  - {name: sc_proposed_6c, scenario: square_cross, crowd: proposed_6c/square_cross, n_humans: 4}
  - {name: cc_proposed_6c, scenario: circle_cross, scenario_options: {robot_start: south}, crowd: proposed_6c/circle_cross, n_humans: 4}
  - {name: cc_any_proposed, scenario: circle_cross, crowd: proposed_3c/circle_cross, n_humans: 4}
  - {name: cc_any_sfm_a, scenario: circle_cross, crowd: sfm_a, n_humans: 4}
  - {name: sc_dense_proposed, scenario: square_cross, crowd: proposed_3c/square_cross, n_humans: 8}
  - {name: sc_dense_sfm_a, scenario: square_cross, crowd: sfm_a, n_humans: 8}
  - {name: or_proposed, scenario: open_room, crowd: proposed_3c/open_room, n_humans: 3}
  - {name: or_sfm_a, scenario: open_room, crowd: sfm_a, n_humans: 3}
