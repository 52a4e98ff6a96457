"""ORCA crowd model: RVO2 behaviour on scripted scenes (two agents, lone agent, mirror, walls)."""

import math

import pytest
import torch

from torchrl_crowd.crowds import ORCA, get
from torchrl_crowd.crowds.base import integrate, world_tensordict
from torchrl_crowd.crowds.orca import linear_program_2, linear_program_3, ray_speed_interval


def simulate(model, td, steps, kinematics="unicycle"):
    """Returns positions [T+1, B, A, 2] of a scripted rollout with the env's kinematics."""
    positions = [td["world", "position"].clone()]
    for _ in range(steps):
        td = model(td)
        td = integrate(td, td["humans", "action"], kinematics)
        positions.append(td["world", "position"].clone())
    return torch.stack(positions)


def min_gap(positions, radius=0.3):
    d = (positions[:, :, 0] - positions[:, :, 1]).norm(dim=-1)
    return (d - 2 * radius).min()


@pytest.mark.parametrize("kinematics", ["unicycle", "holonomic"])
def test_head_on_agents_pass_without_overlap_and_both_deviate(kinematics):
    # 2 cm off the exact collinear case, which is a deadlock for RVO2 as well (nothing breaks the tie).
    td = world_tensordict(torch.tensor([[[-2.0, 0.01], [2.0, -0.01]]]), torch.tensor([[[2.0, 0.01], [-2.0, -0.01]]]))
    positions = simulate(ORCA(kinematics=kinematics), td, 80, kinematics)
    assert min_gap(positions) > 0
    lateral = positions[..., 1].abs().amax(dim=0)[0]  # [A]
    assert bool((lateral > 0.1).all()), lateral
    final = positions[-1, 0]
    assert (final - torch.tensor([[2.0, 0.01], [-2.0, -0.01]])).norm(dim=-1).max() < 0.3


def test_lone_agent_goes_straight_at_v_pref():
    td = world_tensordict(torch.tensor([[[0.0, 0.0]]]), torch.tensor([[[5.0, 0.0]]]), v_pref=1.2)
    action = ORCA()(td)["humans", "action"]
    torch.testing.assert_close(action, torch.tensor([[[1.0, 0.0]]]))
    holonomic = ORCA(kinematics="holonomic")(td)["humans", "action"]
    torch.testing.assert_close(holonomic, torch.tensor([[[1.0, 0.0]]]))


def test_lone_agent_turns_towards_its_goal_first():
    # Goal behind: a unicycle human turns at full rate and does not walk away from the goal.
    td = world_tensordict(torch.tensor([[[0.0, 0.0]]]), torch.tensor([[[-5.0, 0.0]]]), heading=torch.tensor([[0.3]]))
    action = ORCA()(td)["humans", "action"][0, 0]
    assert action[1].abs() == 1.0
    assert action[0] == 0.0


def _mirror(td):
    out = td.clone()
    w = out["world"]
    flip = torch.tensor([1.0, -1.0])
    for key in ("position", "velocity", "goal"):
        w[key] = w[key] * flip
    w["heading"] = -w["heading"]
    w["walls"] = w["walls"] * flip
    return out


@pytest.mark.parametrize("kinematics", ["unicycle", "holonomic"])
def test_mirror_symmetric_scenes_give_mirror_symmetric_actions(kinematics):
    gen = torch.Generator().manual_seed(3)
    position = torch.rand(16, 6, 2, generator=gen) * 4 - 2
    goal = torch.rand(16, 6, 2, generator=gen) * 4 - 2
    velocity = torch.randn(16, 6, 2, generator=gen) * 0.5
    heading = torch.rand(16, 6, generator=gen) * 6 - 3
    walls = torch.tensor([[[-3.0, 2.5], [3.0, 2.5]], [[-3.0, -2.5], [3.0, -2.5]]]).expand(16, 2, 2, 2)
    td = world_tensordict(position, goal, velocity=velocity, heading=heading, walls=walls, radius=0.2)
    model = ORCA(kinematics=kinematics)
    action = model(td.clone())["humans", "action"]
    mirrored = model(_mirror(td))["humans", "action"]
    expected = action * (torch.tensor([1.0, -1.0]) if kinematics == "unicycle" else torch.tensor([1.0, -1.0]))
    torch.testing.assert_close(mirrored, expected, atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize("kinematics", ["unicycle", "holonomic"])
def test_walls_are_never_crossed(kinematics):
    # Goals beyond a wall at y = 1; agents start at various angles towards it.
    starts = torch.tensor([[[x, -1.0]] for x in (-1.0, -0.3, 0.0, 0.4, 1.2)])
    goals = torch.tensor([[[x * -0.5, 3.0]] for x in (-1.0, -0.3, 0.0, 0.4, 1.2)])
    walls = torch.tensor([[[-5.0, 1.0], [5.0, 1.0]], [[5.0, 1.0], [5.0, 4.0]]]).expand(5, 2, 2, 2)
    td = world_tensordict(starts, goals, walls=walls)
    positions = simulate(ORCA(kinematics=kinematics), td, 120, kinematics)
    assert bool((positions[..., 1] <= 1.0 - 0.3 + 1e-3).all()), positions[..., 1].max()


def test_humans_avoid_the_robot_and_done_or_inactive_humans_get_zero_action():
    position = torch.tensor([[[0.0, 0.0], [1.0, 0.05], [5.0, 5.0], [-4.0, 4.0]]])
    goal = torch.tensor([[[4.0, 0.0], [-4.0, 0.0], [5.0, -5.0], [4.0, 4.0]]])
    done = torch.tensor([[False, False, True, False]])
    active = torch.tensor([[True, True, True, False]])
    is_robot = torch.tensor([[False, False, False, True]])
    td = world_tensordict(position, goal, done=done, active=active, is_robot=is_robot)
    action = ORCA()(td)["humans", "action"]
    assert action.shape == (1, 3, 2)
    assert bool((action[0, 2] == 0).all())
    # the robot slot is index 3: with the robot right ahead, human 0 cannot head straight on
    td_robot = world_tensordict(
        torch.tensor([[[0.0, 0.0], [0.7, 0.0]]]), torch.tensor([[[4.0, 0.0], [-4.0, 0.0]]]),
        velocity=torch.tensor([[[0.0, 0.0], [-1.0, 0.0]]]), is_robot=torch.tensor([[False, True]]))
    avoid = ORCA()(td_robot)["humans", "action"]
    assert avoid.shape == (1, 1, 2)
    assert avoid[0, 0, 0] < 1.0


def test_linear_programs_match_hand_solutions():
    # One half-plane x <= 0.5 (direction (0, 1) through (0.5, 0)): velocities left of it are allowed.
    point = torch.tensor([[[0.5, 0.0]]])
    direction = torch.tensor([[[0.0, 1.0]]])
    valid = torch.tensor([[True]])
    result, fail = linear_program_2(point, direction, valid, torch.tensor([1.0]), torch.tensor([[1.0, 0.0]]), False)
    torch.testing.assert_close(result, torch.tensor([[0.5, 0.0]]))
    assert fail.item() == 1
    # Infeasible pair: x <= -0.5 and x >= 0.5; the 3-D program balances the violation at x = 0.
    point = torch.tensor([[[-0.5, 0.0], [0.5, 0.0]]])
    direction = torch.tensor([[[0.0, 1.0], [0.0, -1.0]]])
    valid = torch.tensor([[True, True]])
    result, fail = linear_program_2(point, direction, valid, torch.tensor([1.0]), torch.tensor([[1.0, 0.0]]), False)
    assert fail.item() == 1
    fixed = linear_program_3(point, direction, valid, 0, fail, torch.tensor([1.0]), result)
    assert abs(fixed[0, 0].item()) < 1e-5
    # Invalid (absent) lines are ignored.
    result, fail = linear_program_2(point, direction, torch.tensor([[False, False]]), torch.tensor([1.0]),
                                    torch.tensor([[0.6, 0.0]]), False)
    torch.testing.assert_close(result, torch.tensor([[0.6, 0.0]]))


def test_ray_speed_interval():
    # Half-plane x <= 0.5; along e = (1, 0) speeds up to 0.5 are admissible, along (0, 1) all.
    point = torch.tensor([[[0.5, 0.0]]]).expand(2, 1, 2)
    direction = torch.tensor([[[0.0, 1.0]]]).expand(2, 1, 2)
    low, high = ray_speed_interval(point, direction, torch.ones(2, 1, dtype=torch.bool),
                                   torch.tensor([[1.0, 0.0], [0.0, 1.0]]).unsqueeze(1))
    torch.testing.assert_close(high, torch.tensor([[0.5], [math.inf]]))
    assert bool((low == -math.inf).all())


@pytest.mark.parametrize("bad", [dict(neighbor_dist=-1.0), dict(time_horizon=float("nan")),
                                 dict(max_neighbors=-2), dict(max_neighbors=2.5), dict(time_horizon_obst=0.0),
                                 dict(kinematics="bicycle")])
def test_bad_parameters_raise(bad):
    with pytest.raises(ValueError):
        ORCA(**bad)


def test_get_by_name():
    assert isinstance(get("orca"), ORCA)
    with pytest.raises(ValueError, match="unknown crowd model"):
        get("rvo3")


def test_orca_crowd_in_the_env_reaches_goals_without_collisions():
    from torchrl.envs.utils import step_mdp

    from torchrl_crowd.envs import CrowdEnv

    env = CrowdEnv("circle_cross", num_envs=16, n_humans=5, robot=False, scans=False, seed=1)
    td = env.reset()
    model = ORCA()
    collided = torch.zeros(16, 5, dtype=torch.bool)
    reached = torch.zeros(16, 5, dtype=torch.bool)
    for _ in range(250):
        td = env.step(model(td))
        collided |= td["next", "humans", "info", "collided"].squeeze(-1)
        reached |= td["next", "humans", "info", "reached_goal"].squeeze(-1)
        td = step_mdp(td)
        if bool(td["done"].all()):
            break
    assert not bool(collided.any())
    assert reached.float().mean() >= 0.95


def _random_scenes(batch, n_agents, seed, is_robot=None):
    """Random crowded scenes in a walled room: overlaps, infeasible programs and covered walls occur."""
    gen = torch.Generator().manual_seed(seed)
    position = torch.rand(batch, n_agents, 2, generator=gen) * torch.tensor([3.4, 5.0]) - torch.tensor([1.7, 2.5])
    goal = torch.rand(batch, n_agents, 2, generator=gen) * 4 - 2
    velocity = torch.randn(batch, n_agents, 2, generator=gen) * 0.6
    heading = torch.rand(batch, n_agents, generator=gen) * 6.2 - 3.1
    radius = 0.2 + 0.15 * torch.rand(batch, n_agents, generator=gen)
    v_pref = 0.8 + 0.5 * torch.rand(batch, n_agents, generator=gen)
    active = torch.rand(batch, n_agents, generator=gen) > 0.1
    corners = torch.tensor([[-1.85, -2.8], [1.85, -2.8], [1.85, 2.8], [-1.85, 2.8]])
    walls = torch.stack((corners, corners.roll(-1, 0)), 1).expand(batch, 4, 2, 2)
    return world_tensordict(position, goal, velocity=velocity, heading=heading, radius=radius, v_pref=v_pref,
                            walls=walls, active=active, is_robot=is_robot)


@pytest.mark.parametrize("kinematics", ["unicycle", "holonomic"])
@pytest.mark.parametrize("seed", [0, 1])
def test_batched_solver_matches_the_reference_formulation_on_random_scenes(kinematics, seed):
    """Every agent through every step with masks == RVO2's control flow on the violating agents only."""
    from _orca_reference import ORCA as ReferenceORCA

    td = _random_scenes(256, 7, seed)
    world = td["world"]
    ours = ORCA(kinematics=kinematics, compile_solver=False)
    reference = ReferenceORCA(kinematics=kinematics)
    velocity, expected_velocity = ours.desired_velocity(world, 7), reference.desired_velocity(world, 7)
    # the scenes exercise the 3-D fallback (infeasible 2-D programs) on a sizeable share of agents
    point, direction, valid = reference._constraints
    from _orca_reference import linear_program_2 as reference_lp2

    _, fail = reference_lp2(point, direction, valid, world["v_pref"].reshape(-1),
                            torch.zeros(point.shape[0], 2), False)
    assert (fail < point.shape[1]).float().mean() > 0.02
    torch.testing.assert_close(velocity, expected_velocity, atol=1e-5, rtol=1e-5)
    action = ours(td.clone())["humans", "action"]
    expected_action = reference(td.clone())["humans", "action"]
    same = ((action - expected_action).abs() <= 1e-5).all(-1)
    assert same.float().mean() >= 0.995
    if kinematics == "unicycle" and not bool(same.all()):
        # Elsewhere float rounding decided a tie or a degenerate speed interval (a human exactly on
        # the corner of two half-planes): our choice tracks the ORCA velocity at least as well.
        def tracking_error(act):
            speed = act[..., 0] * world["v_pref"]
            heading = world["heading"] + act[..., 1] * world["omega_max"] * world["dt"]
            produced = speed.unsqueeze(-1) * torch.stack((heading.cos(), heading.sin()), -1)
            return (produced - velocity).norm(dim=-1)[~same]

        assert bool((tracking_error(action) <= tracking_error(expected_action) + 1e-4).all())
    else:
        assert bool(same.all())


def test_small_batches_stay_eager_and_bad_compile_choice_raises():
    from torchrl_crowd.crowds.orca import AUTO_COMPILE_MIN_HUMANS

    model = ORCA()
    assert model.compile_solver == "auto"
    assert not model._main.uses_compiled(64 * 5)
    assert model._main.uses_compiled(AUTO_COMPILE_MIN_HUMANS)
    assert not ORCA(compile_solver=False)._main.uses_compiled(10**9)
    with pytest.raises(ValueError, match="compile_solver must be True, False or 'auto'"):
        ORCA(compile_solver="always")


@pytest.mark.slow
def test_compiled_solver_matches_the_eager_one():
    td = _random_scenes(64, 6, 3)
    eager = ORCA(compile_solver=False)(td.clone())["humans", "action"]
    with pytest.warns(UserWarning, match="compiling the ORCA solver"):
        compiled = ORCA(compile_solver=True)(td.clone())["humans", "action"]
    # the compiler may fuse and reorder float operations: a few ulps, and rare flips of a tie
    close = ((compiled - eager).abs() <= 1e-4).all(-1)
    assert close.float().mean() >= 0.99, (compiled - eager).abs().max()


def test_a_failed_compilation_falls_back_to_the_eager_solver_with_a_warning(monkeypatch):
    def broken_compile(fn, **kwargs):
        def compiled(*args, **kw):
            raise RuntimeError("backend exploded")
        return compiled

    monkeypatch.setattr(torch, "compile", broken_compile)
    td = _random_scenes(8, 5, 4)
    expected = ORCA(compile_solver=False)(td.clone())["humans", "action"]
    model = ORCA(compile_solver=True)
    with pytest.warns(RuntimeWarning, match="torch.compile of the ORCA solver failed .*backend exploded"):
        action = model(td.clone())["humans", "action"]
    torch.testing.assert_close(action, expected)
    assert model._main.failed and not model._main.uses_compiled(10**9)
