import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs, step_mdp

from torchrl_crowd.envs import CrowdEnv
from torchrl_crowd.scenarios import Replay


def replay_env(starts, goals, headings=None, v_pref=None, radii=None, walls=None, robot=False, active=None, **kw):
    starts = torch.as_tensor(starts, dtype=torch.float32)
    e, a = starts.shape[:2]
    scenario = Replay(
        starts, goals,
        torch.zeros(e, a) if headings is None else headings,
        torch.ones(e, a) if v_pref is None else v_pref,
        torch.full((e, a), 0.3) if radii is None else radii,
        walls=walls, robot=robot, active=active,
    )
    kw.setdefault("n_rays", 720)
    return CrowdEnv(scenario, num_envs=e, n_humans=a - int(robot), robot=robot, seed=0, **kw)


def act(env, humans=None, robot=None):
    td = TensorDict({}, batch_size=env.batch_size)
    if "humans" in env.group_names:
        td["humans", "action"] = humans if humans is not None else torch.zeros(env.num_envs, env.n_humans, 2)
    if env.has_robot:
        td["robot", "action"] = robot if robot is not None else torch.zeros(env.num_envs, 1, 2)
    return td


@pytest.mark.parametrize("scenario", ["circle_cross", "square_cross", "open_room"])
@pytest.mark.parametrize("robot", [True, False])
@pytest.mark.parametrize("batch", [1, 8])
def test_check_env_specs(scenario, robot, batch):
    env = CrowdEnv(scenario, num_envs=batch, robot=robot, seed=0, n_rays=32)
    check_env_specs(env, seed=None)


def test_check_env_specs_replay_and_room():
    from torchrl_crowd.scenarios import Room

    env = replay_env(torch.zeros(2, 2, 2) + torch.tensor([[0.0, 0.0], [1.0, 0.0]]), torch.ones(2, 2, 2) * 3, n_rays=16)
    check_env_specs(env, seed=None)
    room = Room(walls=[[[-3, -1], [3, -1]], [[-3, 1], [3, 1]]],
                start_regions=[[-2.8, -0.6, -1.6, 0.6], [1.6, -0.6, 2.8, 0.6]],
                goal_regions=[[1.6, -0.6, 2.8, 0.6], [-2.8, -0.6, -1.6, 0.6]])
    check_env_specs(CrowdEnv(room, num_envs=3, n_humans=2, robot=True, n_rays=16, seed=0), seed=None)


def test_key_layout_and_shapes():
    env = CrowdEnv("circle_cross", num_envs=3, n_humans=5, robot=True, seed=0)
    td = env.rollout(4)
    assert td["humans", "observation", "scan"].shape == (3, 4, 5, 720)
    assert td["robot", "observation", "scan"].shape == (3, 4, 1, 720)
    assert td["humans", "observation", "state"].shape == (3, 4, 5, 6)
    assert td["next", "humans", "reward"].shape == (3, 4, 5, 1)
    assert td["next", "robot", "done"].shape == (3, 4, 1, 1)
    assert td["world", "position"].shape == (3, 4, 6, 2)
    assert td["world", "walls"].shape == (3, 4, 4, 2, 2)
    assert td["world", "is_robot"][0, 0].tolist() == [False] * 5 + [True]
    scans = td["humans", "observation", "scan"]
    assert torch.isfinite(scans).all() and scans.max() <= 6.0 and scans.min() >= 0


def test_robot_forward_ray_sees_disc_and_wall():
    # robot at the origin heading +x; a human disc 2 m ahead; a wall 3 m behind the robot
    walls = torch.tensor([[[[-3.0, -5.0], [-3.0, 5.0]]]])
    env = replay_env([[[2.0, 0.0], [0.0, 0.0]]], [[[2.0, 3.0], [0.0, 4.0]]], headings=torch.tensor([[math.pi / 2, 0.0]]),
                     walls=walls, robot=True)
    td = env.reset()
    scan = td["robot", "observation", "scan"][0, 0]
    assert scan[360].item() == pytest.approx(1.7, abs=1e-4)
    assert scan[0].item() == pytest.approx(3.0, abs=1e-4)


def test_internal_state_goal_distance_heading_and_velocity():
    env = replay_env([[[0.0, 0.0]]], [[[0.0, 4.0]]], headings=torch.zeros(1, 1), v_pref=torch.tensor([[1.2]]))
    td = env.reset()
    state = td["humans", "observation", "state"][0, 0]
    assert state[0].item() == pytest.approx(4.0)
    assert state[1].item() == pytest.approx(math.pi / 2, abs=1e-6)
    assert state[4].item() == pytest.approx(1.2) and state[5].item() == pytest.approx(0.3)
    out = env.step(act(env, humans=torch.tensor([[[1.0, 0.0]]])))
    state = out["next", "humans", "observation", "state"][0, 0]
    assert state[2].item() == pytest.approx(1.2, abs=1e-5) and abs(state[3].item()) < 1e-5  # forward speed v_pref
    assert out["next", "world", "position"][0, 0].tolist() == pytest.approx([0.12, 0.0], abs=1e-5)


def test_action_scaling_by_v_pref_and_omega_max():
    env = replay_env([[[0.0, 0.0]]], [[[5.0, 0.0]]], v_pref=torch.tensor([[0.8]]), omega_max=2.0)
    env.reset()
    out = env.step(act(env, humans=torch.tensor([[[0.5, 0.25]]])))
    assert out["next", "world", "heading"][0, 0].item() == pytest.approx(0.25 * 2.0 * 0.1, abs=1e-6)
    speed = torch.linalg.vector_norm(out["next", "world", "velocity"][0, 0]).item()
    assert speed == pytest.approx(0.4, abs=1e-6)


def test_progress_reward_and_goal_reward():
    env = replay_env([[[0.0, 0.0]]], [[[0.35, 0.0]]])
    env.reset()
    out = env.step(act(env, humans=torch.tensor([[[0.1, 0.0]]])))["next"]
    # moved 0.01 m closer: r = α1·0.01 = 0.02; not yet within the 0.3 m tolerance
    assert out["humans", "reward"].item() == pytest.approx(0.02, abs=1e-5)
    assert out["humans", "info", "reward_progress"].item() == pytest.approx(0.02, abs=1e-5)
    assert not out["humans", "done"].any()
    out = env.step(act(env, humans=torch.tensor([[[1.0, 0.0]]])).update({}))["next"]
    assert out["humans", "info", "reached_goal"].item()
    assert out["humans", "reward"].item() == pytest.approx(10.0)
    assert out["humans", "terminated"].item() and out["humans", "done"].item() and out["done"].item()


def test_time_penalty_is_an_option_charged_per_walking_step():
    # default: the paper's reward has no time cost (the same numbers as above)
    assert CrowdEnv("open_room", n_rays=8).rewards["humans"].time_penalty == 0.0
    # c_t = 1.5 per second: every walking step costs 0.15 (dt = 0.1 s), standing still too;
    # the goal step is paid r_g only; the time cost is part of the progress term
    env = replay_env([[[0.0, 0.0]]], [[[0.35, 0.0]]], human_reward=[10, -20, 0, 2, 0, 1.5])
    env.reset()
    out = env.step(act(env, humans=torch.tensor([[[0.1, 0.0]]])))["next"]
    assert out["humans", "reward"].item() == pytest.approx(0.02 - 0.15, abs=1e-5)
    assert out["humans", "info", "reward_progress"].item() == pytest.approx(0.02 - 0.15, abs=1e-5)
    out = env.step(act(env))["next"]
    assert out["humans", "reward"].item() == pytest.approx(-0.15, abs=1e-5)
    out = env.step(act(env, humans=torch.tensor([[[1.0, 0.0]]])))["next"]
    assert out["humans", "info", "reached_goal"].item() and out["humans", "reward"].item() == pytest.approx(10.0)
    with pytest.raises(ValueError, match="time_penalty"):
        CrowdEnv("open_room", n_rays=8, human_reward=[10, -20, 0, 2, 0, -1.0])


def test_turn_penalty_charges_heading_change_not_straight_walking():
    assert CrowdEnv("open_room", n_rays=8).rewards["humans"].turn_penalty == 0.0
    # c_omega = 2 per radian: a step at omega = 0.5 (pi/2 rad/s for 0.1 s) costs 2 * pi/20 on top of
    # the progress; the same forward step without turning costs nothing extra
    straight, turning = (replay_env([[[0.0, 0.0]]], [[[3.0, 0.0]]], human_reward=[10, -20, 0, 2, 0, 0, 2.0])
                         for _ in range(2))
    straight.reset(), turning.reset()
    out_straight = straight.step(act(straight, humans=torch.tensor([[[1.0, 0.0]]])))["next"]
    out_turning = turning.step(act(turning, humans=torch.tensor([[[1.0, 0.5]]])))["next"]
    assert out_straight["humans", "reward"].item() == pytest.approx(2 * 0.1, abs=1e-5)
    progress = 3.0 - torch.linalg.vector_norm(out_turning["humans", "info", "goal"] - out_turning["humans", "info", "position"]).item()
    turned = out_turning["humans", "info", "heading"].item()
    assert turned == pytest.approx(math.pi / 20, abs=1e-5)
    assert out_turning["humans", "info", "reward_progress"].item() == pytest.approx(2 * progress - 2.0 * turned, abs=1e-5)
    # turning back costs the same: the cost is on |dtheta|
    back = turning.step(act(turning, humans=torch.tensor([[[0.0, -0.5]]])))["next"]
    assert back["humans", "reward"].item() == pytest.approx(-2.0 * math.pi / 20, abs=1e-5)
    with pytest.raises(ValueError, match="turn_penalty"):
        CrowdEnv("open_room", n_rays=8, human_reward=[10, -20, 0, 2, 0, 0, -1.0])


def test_detour_penalty_charges_the_path_beyond_the_progress():
    assert CrowdEnv("open_room", n_rays=8).rewards["humans"].detour_penalty == 0.0
    # c_p = 10 per metre: a step straight at the goal is all progress and costs nothing extra; a step
    # at 90 degrees to the goal line makes almost no progress and pays for nearly all its length
    reward = [10, -20, 0, 2, 0, 0, 0, 10.0]
    straight = replay_env([[[0.0, 0.0]]], [[[3.0, 0.0]]], human_reward=reward)
    sideways = replay_env([[[0.0, 0.0]]], [[[3.0, 0.0]]], headings=torch.tensor([[math.pi / 2]]), human_reward=reward)
    straight.reset(), sideways.reset()
    out = straight.step(act(straight, humans=torch.tensor([[[1.0, 0.0]]])))["next"]
    assert out["humans", "reward"].item() == pytest.approx(2 * 0.1, abs=1e-5)
    out = sideways.step(act(sideways, humans=torch.tensor([[[1.0, 0.0]]])))["next"]
    position = out["humans", "info", "position"][0, 0]
    step = torch.linalg.vector_norm(position).item()
    progress = 3.0 - torch.linalg.vector_norm(torch.tensor([3.0, 0.0]) - position).item()
    assert step == pytest.approx(0.1, abs=1e-5) and progress < 0.01
    assert out["humans", "info", "reward_progress"].item() == pytest.approx(2 * progress - 10.0 * (step - progress), abs=1e-5)
    with pytest.raises(ValueError, match="detour_penalty"):
        CrowdEnv("open_room", n_rays=8, human_reward=[10, -20, 0, 2, 0, 0, 0, -1.0])


def test_collision_between_agents_is_symmetric_and_penalised():
    env = replay_env([[[0.0, 0.0], [0.65, 0.0]]], [[[3.0, 0.0], [-3.0, 0.0]]],
                     headings=torch.tensor([[0.0, math.pi]]))
    env.reset()
    out = env.step(act(env, humans=torch.tensor([[[1.0, 0.0], [0.0, 0.0]]])))["next"]
    assert out["humans", "info", "collided"].squeeze(-1).tolist() == [[True, True]]
    assert out["humans", "reward"].squeeze(-1).tolist() == [[-20.0, -20.0]]
    assert out["humans", "info", "reward_collision"].sum().item() == pytest.approx(-40.0)


def test_wall_collision():
    walls = torch.tensor([[[[0.45, -1.0], [0.45, 1.0]]]])
    env = replay_env([[[0.0, 0.0]]], [[[3.0, 0.0]]], walls=walls)
    env.reset()
    out = env.step(act(env, humans=torch.tensor([[[1.0, 0.0]]])))["next"]
    assert not out["humans", "info", "collided"].any()  # 0.35 m from the wall, radius 0.3
    out = env.step(act(env, humans=torch.tensor([[[1.0, 0.0]]])))["next"]
    assert out["humans", "info", "collided"].all() and out["humans", "reward"].item() == -20.0


def test_robot_discomfort_penalty():
    # robot 0.6 m (surface) from a human: r_d = d_min − d_comf = 0.6 − 1.0; α2 = 0.2
    env = replay_env([[[0.0, 0.0], [1.2, 0.0]]], [[[0.0, 5.0], [1.2, 5.0]]],
                     headings=torch.full((1, 2), math.pi / 2), robot=True)
    env.reset()
    out = env.step(act(env))["next"]
    assert out["robot", "info", "min_separation"].item() == pytest.approx(0.6, abs=1e-5)
    assert out["robot", "info", "reward_discomfort"].item() == pytest.approx(0.2 * (0.6 - 1.0), abs=1e-5)
    assert out["robot", "reward"].item() == pytest.approx(-0.08, abs=1e-5)
    assert out["humans", "info", "reward_discomfort"].item() == 0.0  # α2 = 0 for humans


def test_finished_agent_leaves_the_scene_and_stops():
    env = replay_env([[[0.0, 0.0], [2.0, 0.0]]], [[[0.1, 0.0], [2.0, 3.0]]], headings=torch.tensor([[0.0, math.pi / 2]]))
    env.reset()
    out = env.step(act(env))["next"]
    assert out["humans", "done"].squeeze(-1).tolist() == [[True, False]]
    assert out["world", "active"].tolist() == [[False, True]]
    td = step_mdp(env.step(act(env, humans=torch.ones(1, 2, 2) * torch.tensor([1.0, 0.0]))))
    assert td["world", "position"][0, 0].tolist() == pytest.approx([0.0, 0.0])  # done agents do not move
    assert td["humans", "observation", "scan"][0, 1].min() > 0  # the finished agent is not seen
    out = env.step(act(env))["next"]
    assert out["humans", "reward"][0, 0].item() == 0.0  # no reward after done


def test_on_done_stop_keeps_obstacle_and_new_goal_turns_back():
    env = replay_env([[[0.0, 0.0], [2.0, 0.0]]], [[[0.1, 0.0], [2.0, 3.0]]], headings=torch.tensor([[0.0, math.pi / 2]]),
                     on_done="stop")
    env.reset()
    out = env.step(act(env))["next"]
    assert out["world", "active"].tolist() == [[True, True]]
    env = replay_env([[[0.0, 0.0]]], [[[0.1, 0.0]]], on_done="new_goal")
    env.reset()
    out = env.step(act(env))["next"]
    assert out["humans", "info", "reached_goal"].item() and not out["humans", "done"].item()
    assert out["humans", "reward"].item() == 10.0
    assert out["world", "goal"][0, 0].tolist() == pytest.approx([0.0, 0.0])


def test_time_limit_truncates():
    env = replay_env([[[0.0, 0.0]]], [[[5.0, 0.0]]], time_limit=0.3)
    td = env.reset()
    for i in range(3):
        td = env.step(act(env))
        nxt = td["next"]
        td = step_mdp(td)
    assert nxt["truncated"].item() and nxt["done"].item() and not nxt["terminated"].item()
    assert nxt["humans", "truncated"].item() and not nxt["humans", "terminated"].item()


def test_padding_agents_are_never_seen_and_done_after_first_step():
    active = torch.tensor([[True, False]])
    env = replay_env([[[0.0, 0.0], [1.0, 0.0]]], [[[0.0, 3.0], [1.0, 3.0]]], active=active,
                     headings=torch.full((1, 2), math.pi / 2))
    td = env.reset()
    assert td["world", "active"].tolist() == [[False, False]] or td["world", "active"].tolist() == [[True, False]]
    assert not td["humans", "done"].any()
    out = env.step(act(env))["next"]
    assert out["humans", "terminated"].squeeze(-1).tolist() == [[False, True]]
    assert out["humans", "reward"][0, 1].item() == 0.0
    assert not out["humans", "info", "collided"].any()


def test_partial_reset_only_resets_masked_envs():
    env = CrowdEnv("circle_cross", num_envs=4, n_humans=3, seed=3, n_rays=16)
    td = env.reset()
    for _ in range(5):
        td = step_mdp(env.rand_step(td))
    before = td["world", "position"].clone()
    reset_td = td.clone()
    reset_td["_reset"] = torch.tensor([[True], [False], [True], [False]])
    after = env.reset(reset_td)
    assert torch.equal(after["world", "position"][1], before[1]) and torch.equal(after["world", "position"][3], before[3])
    assert not torch.equal(after["world", "position"][0], before[0])
    assert after["world", "time"].squeeze(-1).tolist() == pytest.approx([0.0, 0.5, 0.0, 0.5])


def test_seeding_reproduces_and_differs():
    def run(seed):
        env = CrowdEnv("square_cross", num_envs=2, n_humans=4, seed=seed, n_rays=16)
        torch.manual_seed(0)
        return env.rollout(20, break_when_any_done=False)

    a, b, c = run(5), run(5), run(6)
    assert torch.equal(a["world", "position"], b["world", "position"])
    assert torch.equal(a["humans", "observation", "scan"], b["humans", "observation", "scan"])
    assert not torch.equal(a["world", "position"], c["world", "position"])


def test_collector_with_random_policy_runs():
    from torchrl.collectors import Collector

    env = CrowdEnv("open_room", num_envs=2, n_humans=2, robot=True, seed=0, n_rays=16)
    collector = Collector(env, policy=None, frames_per_batch=40, total_frames=80)
    batches = [b for b in collector]
    collector.shutdown()
    assert len(batches) == 2 and batches[0].batch_size == (2, 20)
    assert ("next", "humans", "reward") in batches[0].keys(True)


def test_holonomic_humans():
    env = replay_env([[[0.0, 0.0]]], [[[0.0, 5.0]]], human_kinematics="holonomic", v_pref=torch.tensor([[1.0]]))
    env.reset()
    out = env.step(act(env, humans=torch.tensor([[[1.0, 1.0]]])))["next"]
    vel = out["world", "velocity"][0, 0]
    assert torch.linalg.vector_norm(vel).item() == pytest.approx(1.0, abs=1e-5)  # capped at v_pref
    assert env.action_spec["humans", "action"].space.low[0, 0].tolist() == [-1.0, -1.0]


def test_scans_can_be_disabled():
    env = CrowdEnv("circle_cross", num_envs=2, n_humans=3, seed=0, scans=False)
    td = env.rollout(3)
    assert ("humans", "observation", "scan") not in td.keys(True)
    check_env_specs(env, seed=None)


def test_compiled_raycast_matches_eager():
    eager = CrowdEnv("circle_cross", num_envs=4, n_humans=5, seed=1, n_rays=64)
    compiled = CrowdEnv("circle_cross", num_envs=4, n_humans=5, seed=1, n_rays=64, compile_raycast=True)
    a, b = eager.reset(), compiled.reset()
    assert torch.allclose(a["humans", "observation", "scan"], b["humans", "observation", "scan"], atol=1e-5)


# ---------------------------------------------------------------- bad input
def test_unknown_scenario():
    with pytest.raises(ValueError, match="unknown scenario"):
        CrowdEnv("mall", num_envs=1)


@pytest.mark.parametrize("n_humans,match", [(-1, ">= 0"), (40, "at most")])
def test_bad_human_counts(n_humans, match):
    with pytest.raises(ValueError, match=match):
        CrowdEnv("circle_cross", num_envs=1, n_humans=n_humans)


def test_wrong_action_shape_and_nan_actions():
    env = CrowdEnv("circle_cross", num_envs=2, n_humans=3, robot=False, seed=0, n_rays=8)
    env.reset()
    with pytest.raises(ValueError, match=r"must have shape \[2, 3, 2\]"):
        env.step(TensorDict({("humans", "action"): torch.zeros(2, 3, 3)}, batch_size=[2]))
    bad = torch.zeros(2, 3, 2)
    bad[0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(TensorDict({("humans", "action"): bad}, batch_size=[2]))


def test_out_of_bounds_actions_clip_or_raise():
    env = replay_env([[[0.0, 0.0]]], [[[5.0, 0.0]]])
    env.reset()
    out = env.step(act(env, humans=torch.tensor([[[3.0, 0.0]]])))["next"]
    assert torch.linalg.vector_norm(out["world", "velocity"]).item() == pytest.approx(1.0, abs=1e-5)
    strict = replay_env([[[0.0, 0.0]]], [[[5.0, 0.0]]], out_of_bounds="raise")
    strict.reset()
    with pytest.raises(ValueError, match="outside its bounds"):
        strict.step(act(strict, humans=torch.tensor([[[3.0, 0.0]]])))


def test_inconsistent_replay_and_bad_options():
    with pytest.raises(ValueError, match="num_envs=2"):
        scenario = Replay(torch.zeros(2, 1, 2), torch.ones(2, 1, 2), torch.zeros(2, 1), torch.ones(2, 1), torch.ones(2, 1) * 0.3)
        CrowdEnv(scenario, num_envs=3, robot=False)
    with pytest.raises(ValueError, match="on_done"):
        CrowdEnv("circle_cross", on_done="vanish")
    with pytest.raises(ValueError, match="dt must be"):
        CrowdEnv("circle_cross", dt=float("nan"))
    with pytest.raises(ValueError, match="human_v_pref"):
        CrowdEnv("circle_cross", human_v_pref=(1.0, -1.0))
    with pytest.raises(ValueError, match="learning_groups"):
        CrowdEnv("circle_cross", robot=False, learning_groups=("robot",))
    with pytest.raises(ValueError, match="reward parameters"):
        CrowdEnv("circle_cross", human_reward=[1, 2, 3])


def test_per_env_time_limit_truncates_each_env_at_its_own_end():
    env = replay_env([[[0.0, 0.0]], [[0.0, 0.0]]], [[[5.0, 0.0]], [[5.0, 0.0]]], time_limit=[0.2, 0.4])
    assert env.time_limit == pytest.approx(0.4)
    td = env.reset()
    truncated = []
    for _ in range(4):
        td = env.step(act(env, humans=torch.tensor([[[1.0, 0.0]], [[1.0, 0.0]]])))
        truncated.append(td["next", "truncated"].squeeze(-1).tolist())
        td = step_mdp(td)
    assert truncated == [[False, False], [True, False], [True, False], [True, True]]
    # a truncated env's agents stop where they were
    assert td["world", "position"][0, 0, 0].item() == pytest.approx(0.2, abs=1e-5)
    assert td["world", "position"][1, 0, 0].item() == pytest.approx(0.4, abs=1e-5)
    with pytest.raises(ValueError, match="per-env time limit"):
        replay_env([[[0.0, 0.0]], [[0.0, 0.0]]], [[[5.0, 0.0]], [[5.0, 0.0]]], time_limit=[0.2])
    with pytest.raises(ValueError, match="per-env time limit"):
        replay_env([[[0.0, 0.0]], [[0.0, 0.0]]], [[[5.0, 0.0]], [[5.0, 0.0]]], time_limit=[0.2, 0.0])


@pytest.mark.parametrize("walls", [None, [[[-3.0, 1.5], [3.0, 1.5]], [[2.5, -3.0], [2.5, 3.0]]]])
def test_scan_done_false_casts_the_walking_agents_only(walls):
    # three humans walking at each other (collisions happen), one padding slot in the second env
    starts = [[[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0]], [[-0.4, 0.0], [0.4, 0.0], [0.0, -1.0]]]
    goals = [[[2.0, 0.0], [-2.0, 0.0], [0.0, -2.0]], [[2.0, 0.0], [-2.0, 0.0], [0.0, 2.0]]]
    headings = torch.tensor([[0.0, math.pi, -math.pi / 2], [0.0, math.pi, math.pi / 2]])
    active = torch.tensor([[True, True, True], [True, True, False]])
    if walls is not None:
        walls = torch.tensor(walls).expand(2, -1, -1, -1)
    envs = [replay_env(starts, goals, headings=headings, active=active, walls=walls, scan_done=flag, n_rays=90)
            for flag in (True, False)]
    tds = [env.reset() for env in envs]
    actions = torch.tensor([1.0, 0.1]).expand(2, 3, 2)
    some_finished = False
    for _ in range(12):
        every, walking_only = (td["humans", "observation", "scan"] for td in tds)
        walking = tds[0]["world", "active"] & ~tds[0]["humans", "done"].squeeze(-1)  # padding is never active
        assert torch.equal(walking_only[walking], every[walking])
        assert bool((walking_only[~walking] == 6.0).all())
        some_finished |= bool((~walking[:, :2]).any())
        tds = [step_mdp(env.step(act(env, humans=actions))) for env in envs]
    assert some_finished  # some humans finished (collided) while others walked on


@pytest.mark.parametrize("crowd", ["orca", "sfm_c", "sfm_a", "pt_orca", "constant_velocity"])
def test_rollout_breaks_when_all_or_any_done_with_every_crowd(crowd):
    """TorchRL's standard rollout calls: partial steps ("_step") leave the finished envs untouched."""
    from torchrl_crowd.crowds import get

    env = CrowdEnv("circle_cross", num_envs=4, n_humans=5, robot=False, scans=False, seed=0)
    rollout = env.rollout(400, get(crowd), break_when_all_done=True, break_when_any_done=False)
    assert bool(rollout["next", "done"][:, -1].all())
    steps_to_done = rollout["next", "done"].squeeze(-1).float().argmax(1)
    first = int(steps_to_done.min())
    assert first < rollout.shape[1] - 1  # some env finished before the others ...
    # ... and stayed frozen: its positions do not change after its end
    early = int(steps_to_done.argmin())
    frozen = rollout["next", "world", "position"][early, first:]
    assert torch.equal(frozen, frozen[:1].expand_as(frozen))
    any_done = env.rollout(400, get(crowd), break_when_any_done=True)
    assert any_done.shape[1] <= rollout.shape[1] and bool(any_done["next", "done"][:, -1].any())


def test_group_map_names_every_agent_of_every_group():
    env = CrowdEnv("circle_cross", num_envs=2, n_humans=3, robot=True, n_rays=8)
    assert env.group_map == {"humans": ["human_0", "human_1", "human_2"], "robot": ["robot_0"]}
    td = env.reset()
    for group, agents in env.group_map.items():
        assert td.get(group).batch_size[-1] == len(agents)
    assert CrowdEnv("open_room", n_humans=2, robot=False, n_rays=8).group_map == {"humans": ["human_0", "human_1"]}


@pytest.mark.parametrize("kwargs, message", [
    ({"robot": "no"}, "robot must be True or False"),
    ({"seed": 1.7}, "seed must be an integer"),
    ({"n_rays": True}, "n_rays must be an integer"),
    ({"n_humans": 2.0}, "n_humans must be an integer"),
    ({"time_limit": 0.05}, "time_limit=0.05 s is shorter than one step"),
])
def test_strict_types_refuse_values_that_used_to_be_converted(kwargs, message):
    options = {"n_humans": 2, "n_rays": 8, **kwargs}
    with pytest.raises(ValueError, match=message):
        CrowdEnv("open_room", **options)


def test_numpy_and_tensor_integers_are_accepted():
    import numpy as np

    env = CrowdEnv("open_room", n_humans=np.int64(2), n_rays=8, seed=torch.tensor(3))
    assert env.n_humans == 2 and isinstance(env.n_humans, int)
