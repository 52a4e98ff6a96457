"""Social force model: forces against hand-computed values, presets, no overlap in a crossing."""

import math

import pytest
import torch

from torchrl_crowd.crowds import SocialForce, get, sfm_a, sfm_c
from torchrl_crowd.crowds.base import integrate, world_tensordict
from torchrl_crowd.crowds.social_force import pedestrian_repulsion, wall_repulsion


def potential(rx, ry, vx, vy, radius_sum, v0, sigma, delta_t):
    """V0 exp(−(b − R)/σ) with the 1995 ellipse, in plain Python floats."""
    sx, sy = vx * delta_t, vy * delta_t
    d1 = math.hypot(rx, ry)
    d2 = math.hypot(rx - sx, ry - sy)
    b = 0.5 * math.sqrt((d1 + d2) ** 2 - (sx * sx + sy * sy))
    return v0 * math.exp(-(b - radius_sum) / sigma)


def test_repulsion_of_a_standing_agent_is_radial_and_matches_the_formula():
    # β standing 1 m to the right: b = |r| = 1, gap = 1 − 0.6; force (V0/σ) e^{−gap/σ} pointing left.
    force = pedestrian_repulsion(torch.tensor([-1.0, 0.0]), torch.zeros(2), torch.tensor(0.6), 2.1, 0.3, 2.0)
    expected = 2.1 / 0.3 * math.exp(-0.4 / 0.3)
    torch.testing.assert_close(force, torch.tensor([-expected, 0.0]))


@pytest.mark.parametrize("r, v", [((-1.2, 0.4), (0.8, -0.3)), ((0.5, 1.5), (0.0, -1.0)), ((2.0, -0.2), (-1.1, 0.2))])
def test_repulsion_is_minus_the_gradient_of_the_potential(r, v):
    eps = 1e-5
    v0, sigma, delta_t, radius_sum = 5.0, 1.5, 2.0, 0.6
    grad_x = (potential(r[0] + eps, r[1], *v, radius_sum, v0, sigma, delta_t)
              - potential(r[0] - eps, r[1], *v, radius_sum, v0, sigma, delta_t)) / (2 * eps)
    grad_y = (potential(r[0], r[1] + eps, *v, radius_sum, v0, sigma, delta_t)
              - potential(r[0], r[1] - eps, *v, radius_sum, v0, sigma, delta_t)) / (2 * eps)
    force = pedestrian_repulsion(torch.tensor(r, dtype=torch.float64), torch.tensor(v, dtype=torch.float64),
                                 torch.tensor(radius_sum, dtype=torch.float64), v0, sigma, delta_t)
    torch.testing.assert_close(force, torch.tensor([-grad_x, -grad_y], dtype=torch.float64), rtol=1e-5, atol=1e-7)


def test_wall_force_points_away_with_the_exponential_law():
    walls = torch.tensor([[[[-1.0, 0.0], [1.0, 0.0]]]])
    force = wall_repulsion(torch.tensor([[[0.2, 0.5]]]), walls, 10.0, 0.2)
    torch.testing.assert_close(force, torch.tensor([[[0.0, 10.0 / 0.2 * math.exp(-0.5 / 0.2)]]]))
    # beyond the segment's end the nearest point is the end point
    force = wall_repulsion(torch.tensor([[[1.3, 0.4]]]), walls, 10.0, 0.2)
    direction = torch.tensor([0.3, 0.4]) / 0.5
    torch.testing.assert_close(force[0, 0], 50.0 * math.exp(-0.5 / 0.2) * direction)


def test_total_acceleration_hand_computed_with_field_of_view():
    # α at the origin walking to +x at rest; β behind it (out of view, weight c) and γ ahead (in view).
    position = torch.tensor([[[0.0, 0.0], [-1.0, 0.0], [0.0, 1.5]]])
    goal = torch.tensor([[[5.0, 0.0], [-5.0, 0.0], [0.0, 5.0]]])
    td = world_tensordict(position, goal, v_pref=1.0)
    model = SocialForce(v0=2.0, sigma=0.5, tau=0.5, u0=0.0)
    accel = model.acceleration(td["world"], 3)[0, 0]
    driving = torch.tensor([1.0 / 0.5, 0.0])
    behind = torch.tensor([2.0 / 0.5 * math.exp(-(1.0 - 0.6) / 0.5), 0.0]) * 0.5  # c = 0.5
    side = torch.tensor([0.0, -2.0 / 0.5 * math.exp(-(1.5 - 0.6) / 0.5)])  # 90° off the walking direction: in view
    torch.testing.assert_close(accel, driving + behind + side)


def test_inactive_agents_exert_no_force_and_done_humans_get_zero_action():
    position = torch.tensor([[[0.0, 0.0], [0.5, 0.0]]])
    goal = torch.tensor([[[5.0, 0.0], [5.0, 0.0]]])
    td = world_tensordict(position, goal, active=torch.tensor([[True, False]]))
    accel = SocialForce().acceleration(td["world"], 2)[0, 0]
    torch.testing.assert_close(accel, torch.tensor([1.0 / 0.5, 0.0]))
    td = world_tensordict(position, goal, done=torch.tensor([[True, False]]))
    action = sfm_c()(td)["humans", "action"]
    assert bool((action[0, 0] == 0).all())


def test_presets_follow_the_paper():
    assert (sfm_a().v0, sfm_a().sigma) == (10.0, 0.3)
    assert (sfm_c().v0, sfm_c().sigma) == (5.0, 1.5)
    assert isinstance(get("sfm_a"), SocialForce) and get("sfm_c").sigma == 1.5


@pytest.mark.parametrize("kinematics", ["unicycle", "holonomic"])
def test_sfm_c_two_agent_crossing_has_no_overlap(kinematics):
    # A perpendicular crossing (one agent a little late, since the exactly mirrored one is an
    # equilibrium of the forces) and a head-on one slightly off axis.
    position = torch.tensor([[[-3.0, 0.0], [0.0, -3.5]], [[-3.0, 0.1], [3.0, -0.1]]])
    goal = torch.tensor([[[3.0, 0.0], [0.0, 3.0]], [[3.0, 0.1], [-3.0, -0.1]]])
    td = world_tensordict(position, goal, v_pref=1.2)
    model = sfm_c(kinematics=kinematics)
    gaps = []
    for _ in range(150):
        td = integrate(td, model(td)["humans", "action"], kinematics)
        p = td["world", "position"]
        gaps.append((p[:, 0] - p[:, 1]).norm(dim=-1) - 0.6)
    assert torch.stack(gaps).min() > 0
    assert (td["world", "position"] - goal).norm(dim=-1).max() < 0.5


def test_speed_never_exceeds_v_pref():
    position = torch.tensor([[[0.0, 0.0], [0.35, 0.0]]])
    td = world_tensordict(position, torch.tensor([[[5.0, 0.0], [-5.0, 0.0]]]), v_pref=1.0)
    velocity = sfm_a().desired_velocity(td["world"], 2)
    assert bool((velocity.norm(dim=-1) <= 1.0 + 1e-6).all())


@pytest.mark.parametrize("bad", [dict(v0=-1.0), dict(sigma=0.0), dict(sigma=float("nan")), dict(tau=-0.5),
                                 dict(fov_deg=400.0), dict(out_of_view_weight=1.5), dict(wall_range=float("inf"))])
def test_bad_parameters_raise(bad):
    with pytest.raises(ValueError):
        SocialForce(**bad)


def _seeded_env(num_envs, kinematics="unicycle", **kwargs):
    from torchrl_crowd.envs import CrowdEnv

    return CrowdEnv("square_cross", num_envs=num_envs, n_humans=5, robot=False, scans=False, seed=0,
                    human_kinematics=kinematics, **kwargs)


@pytest.mark.parametrize("kinematics", ["unicycle", "holonomic"])
def test_the_fused_step_gives_the_actions_of_desired_velocity_then_the_base_conversion(kinematics):
    # the action computed inside the (fused) force call is the base class's conversion of its velocity
    from torchrl.envs.utils import step_mdp

    from torchrl_crowd.crowds.base import CrowdModel

    env, model = _seeded_env(16, kinematics), sfm_c(kinematics=kinematics, compile_force=False)
    td = env.reset()
    for _ in range(5):
        world = td["world"]
        velocity = model.desired_velocity(world, 5)
        expected = CrowdModel.velocity_to_action(model, world, 5, velocity)
        moving = (world["active"] & ~world["done"])[:, :5, None]
        expected = torch.where(moving, expected, torch.zeros_like(expected))
        td = model(td)
        assert torch.equal(td["humans", "action"], expected)
        td = step_mdp(env.step(td))
    # a velocity other than the one just computed is converted by the base class
    other = torch.zeros(16, 5, 2)
    model.desired_velocity(td["world"], 5)
    torch.testing.assert_close(model.velocity_to_action(td["world"], 5, other),
                               CrowdModel.velocity_to_action(model, td["world"], 5, other))


def test_small_batches_stay_eager_and_bad_compile_choice_raises():
    from torchrl_crowd.crowds.social_force import AUTO_COMPILE_MIN_HUMANS

    model = sfm_c()
    assert model.compile_force == "auto"
    assert not model._step.uses_compiled(64 * 5)
    assert model._step.uses_compiled(AUTO_COMPILE_MIN_HUMANS)
    assert not sfm_c(compile_force=False)._step.uses_compiled(10**9)
    with pytest.raises(ValueError, match="compile_force must be True, False or 'auto'"):
        SocialForce(compile_force="always")


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:torchrl_crowd. compiling")
def test_compiled_force_and_env_step_match_the_eager_ones_on_seeded_steps():
    # the optimised path of the crowd benchmark: compiled force and compiled collision distances
    from torchrl.envs.utils import step_mdp

    eager, compiled = sfm_c(compile_force=False), sfm_c(compile_force=True)
    env_eager, env_compiled = _seeded_env(64, compile_collisions=False), _seeded_env(64, compile_collisions=True)
    td_eager, td_compiled = env_eager.reset(), env_compiled.reset()
    for _ in range(5):
        # one call on the same states, then each model drives its own env
        same_state = compiled(td_eager.clone())["humans", "action"]
        td_eager, td_compiled = eager(td_eager), compiled(td_compiled)
        action = td_eager["humans", "action"]
        # the compiler fuses and reorders float operations: a few ulps (the model itself, with its
        # field-of-view switch and Δt = 2 s ellipse, amplifies float32 rounding in rare states)
        assert ((same_state - action).abs() <= 1e-4).all(-1).float().mean() >= 0.99
        td_eager, td_compiled = step_mdp(env_eager.step(td_eager)), step_mdp(env_compiled.step(td_compiled))
        gap = (td_compiled["world", "position"] - td_eager["world", "position"]).abs()
        assert (gap <= 1e-4).all(-1).float().mean() >= 0.99, gap.max()


def test_a_failed_compilation_falls_back_to_the_eager_force_with_a_warning(monkeypatch):
    def broken_compile(fn, **kwargs):
        def compiled(*args, **kw):
            raise RuntimeError("backend exploded")
        return compiled

    monkeypatch.setattr(torch, "compile", broken_compile)
    td = _seeded_env(8).reset()
    expected = sfm_c(compile_force=False)(td.clone())["humans", "action"]
    model = sfm_c(compile_force=True)
    with pytest.warns(RuntimeWarning, match="torch.compile of the social force failed .*backend exploded"):
        action = model(td.clone())["humans", "action"]
    torch.testing.assert_close(action, expected)
    assert model._step.failed and not model._step.uses_compiled(10**9)
