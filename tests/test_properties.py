"""Property tests of the simulator (hypothesis): no agent crosses a wall at any accepted step
length, collisions are found along the whole step and are symmetric, scans stay in
``[0, max_range]``, resets leave no residual motion, and steps without contact keep the
kinematic end position bit for bit. Examples are derandomised (same cases on every run)."""
from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict

from torchrl_crowd.envs import CrowdEnv
from torchrl_crowd.scenarios import Replay, rectangle_walls
from torchrl_crowd.sim import (
    cast_rays,
    point_segment_distance,
    ray_offsets,
    swept_disc_contacts,
    swept_pairwise_surface_distance,
    unicycle_step,
)

pytestmark = pytest.mark.usefixtures("one_thread")

PROPERTY = settings(max_examples=30, deadline=None, derandomize=True, database=None)
HALF_ROOM = 4.0  # the test rooms are [-4, 4]^2
#: sub-steps of the brute-force oracle that samples each straight move
ORACLE_SAMPLES = 257


# ----------------------------------------------------------------------------- scene builders


def _random_walls(n_envs: int, n_inner: int, generator: torch.Generator) -> torch.Tensor:
    """``[E, 4 + n_inner, 2, 2]``: the room's 4 walls plus inner segments of random position,
    direction and length (0.5 to 4 m) inside it."""
    room = rectangle_walls(HALF_ROOM, HALF_ROOM).expand(n_envs, 4, 2, 2)
    centre = (torch.rand(n_envs, n_inner, 2, generator=generator) - 0.5) * 2 * (HALF_ROOM - 1.0)
    angle = torch.rand(n_envs, n_inner, generator=generator) * math.pi
    half = 0.25 + 1.75 * torch.rand(n_envs, n_inner, generator=generator)
    offset = half.unsqueeze(-1) * torch.stack((torch.cos(angle), torch.sin(angle)), -1)
    inner = torch.stack((centre - offset, centre + offset), dim=2)
    return torch.cat((room, inner), dim=1)


def _starts_with_clearance(walls: torch.Tensor, n_agents: int, radius: float, generator: torch.Generator):
    """``[E, n_agents, 2]`` starts on a 1.1 m grid, each at least ``radius + 0.05`` from every wall
    (so no agent starts in contact; grid points are ≥ 1.1 m > 2·0.5 m apart)."""
    n_envs = walls.shape[0]
    axis = torch.arange(-3.3, 3.31, 1.1)
    grid = torch.cartesian_prod(axis, axis)  # [P, 2]
    points = grid.expand(n_envs, -1, -1)
    clear = (point_segment_distance(points, walls) >= radius + 0.05).all(-1)  # [E, P]
    score = torch.where(clear, torch.rand(clear.shape, generator=generator), -1.0)
    chosen = score.topk(n_agents, dim=-1).indices
    assert bool(torch.gather(clear, 1, chosen).all()), "the test room left too few free start points"
    return torch.gather(points, 1, chosen.unsqueeze(-1).expand(-1, -1, 2))


def _env(n_envs, n_humans, robot, radius, v_pref, dt, walls, generator, **kw):
    n_agents = n_humans + int(robot)
    starts = _starts_with_clearance(walls, n_agents, radius, generator)
    goals = (torch.rand(n_envs, n_agents, 2, generator=generator) - 0.5) * 2 * (HALF_ROOM - 0.6)
    headings = (torch.rand(n_envs, n_agents, generator=generator) - 0.5) * 2 * math.pi
    scenario = Replay(starts, goals, headings, torch.full((n_envs, n_agents), v_pref),
                      torch.full((n_envs, n_agents), radius), walls=walls, robot=robot)
    kw.setdefault("scans", False)
    return CrowdEnv(scenario, num_envs=n_envs, n_humans=n_humans, robot=robot, seed=0, dt=dt,
                    time_limit=1000 * dt, goal_tolerance=0.05, **kw)


def _random_actions(env: CrowdEnv, generator: torch.Generator) -> TensorDict:
    td = TensorDict({}, batch_size=env.batch_size)
    for group in env.group_names:
        n = env.n_humans if group == "humans" else 1
        holonomic = group == "humans" and env.human_kinematics == "holonomic"
        low = -1.0 if holonomic else 0.0  # unicycle speed in [0, 1], turn in [-1, 1]
        speed = low + (1.0 - low) * torch.rand(env.num_envs, n, 1, generator=generator)
        turn = 2 * torch.rand(env.num_envs, n, 1, generator=generator) - 1
        td[group, "action"] = torch.cat((speed, turn), dim=-1)
    return td


def _collided(out: TensorDict, env: CrowdEnv) -> torch.Tensor:
    """``[B, A]`` collided flags of this step, in agent order."""
    return torch.cat([out[g, "info", "collided"].squeeze(-1) for g in env.group_names], dim=1)


def _path_samples(before: torch.Tensor, after: torch.Tensor) -> torch.Tensor:
    """``[B, A, S, 2]`` points along each straight move (the oracle)."""
    time = torch.linspace(0, 1, ORACLE_SAMPLES).view(1, 1, -1, 1)
    return before.unsqueeze(2) + time * (after - before).unsqueeze(2)


def _centre_crosses(before: torch.Tensor, after: torch.Tensor, walls: torch.Tensor) -> torch.Tensor:
    """``[B, A]``: the centre's straight move passes from one side of a wall to the other
    within the wall's extent (orientation test, with a 1e-6 m² margin against rounding)."""
    a, b = walls[:, None, :, 0], walls[:, None, :, 1]  # [B, 1, W, 2]
    p, q = before.unsqueeze(2), after.unsqueeze(2)  # [B, A, 1, 2]

    def cross(u, v):
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    side_p, side_q = cross(b - a, p - a), cross(b - a, q - a)
    side_a, side_b = cross(q - p, a - p), cross(q - p, b - p)
    return ((side_p * side_q < -1e-6) & (side_a * side_b < -1e-6)).any(-1)


def _world(env_out: TensorDict):
    return env_out["world", "position"].clone(), env_out["world", "done"].clone()


# ----------------------------------------------------------------------------- walls


@PROPERTY
@given(dt=st.floats(0.05, 3.0), v_pref=st.floats(0.3, 3.0), radius=st.floats(0.1, 0.5),
       kinematics=st.sampled_from(["unicycle", "holonomic"]), seed=st.integers(0, 2**31 - 1))
def test_no_agent_crosses_or_enters_a_wall_at_any_accepted_dt(dt, v_pref, radius, kinematics, seed):
    generator = torch.Generator().manual_seed(seed)
    walls = _random_walls(24, 2, generator)
    env = _env(24, 3, True, radius, v_pref, dt, walls, generator, human_kinematics=kinematics)
    td = env.reset()
    position, done = _world(td)
    for _ in range(6):
        out = env.step(_random_actions(env, generator))["next"]
        after, done_after = _world(out)
        moving = ~done
        assert not (_centre_crosses(position, after, walls) & moving).any()
        gap = point_segment_distance(after, walls).amin(-1)  # [B, A] end distance to the nearest wall
        assert (gap >= radius - 1e-4).all(), f"an agent ends {radius - gap.min().item():.2e} m inside a wall"
        assert (after.abs() <= HALF_ROOM).all()
        # every move that came closer than the radius to a wall (oracle, outside a 1e-3 m band) is flagged
        samples = _path_samples(position, after).flatten(1, 2)  # [B, A*S, 2]
        closest = point_segment_distance(samples, walls).amin(-1).view(after.shape[0], after.shape[1], -1).amin(-1)
        must_flag = moving & (closest < radius - 1e-3)
        assert (_collided(out, env) | ~must_flag).all()
        position, done = after, done_after


def test_walking_at_a_wall_never_tunnels_issue_numbers():
    """The reported case: 384 agents walk straight at a wall at 1.3 m/s. With collisions tested at
    the end of the step only, 29 (dt = 0.5) and 271 (dt = 1.0) of them passed through unflagged in
    this setup, and 207 / 335 ended the run with their centre across the wall; now none crosses,
    every one is flagged and stops touching the wall on its own side."""
    n = 384
    generator = torch.Generator().manual_seed(0)
    for dt in (0.5, 1.0):
        x0 = -0.31 - 2.0 * torch.rand(n, generator=generator)  # 0.31 to 2.31 m left of the wall x = 0
        starts = torch.stack([x0, torch.zeros(n)], -1).view(n, 1, 2)
        goals = torch.tensor([20.0, 0.0]).expand(n, 1, 2).clone()
        walls = torch.tensor([[[0.0, -5.0], [0.0, 5.0]]]).expand(n, 1, 2, 2).clone()
        scenario = Replay(starts, goals, torch.zeros(n, 1), torch.full((n, 1), 1.3), torch.full((n, 1), 0.3),
                          walls=walls)
        env = CrowdEnv(scenario, num_envs=n, n_humans=1, robot=False, seed=0, dt=dt, scans=False, time_limit=20.0)
        env.reset()
        crossed = torch.zeros(n, dtype=torch.bool)
        flagged = torch.zeros(n, dtype=torch.bool)
        for _ in range(int(4 / dt)):
            td = TensorDict({("humans", "action"): torch.tensor([1.0, 0.0]).expand(n, 1, 2).clone()}, batch_size=[n])
            out = env.step(td)["next"]
            flagged |= out["humans", "info", "collided"].view(n)
            crossed |= out["world", "position"][:, 0, 0] > 0
        assert int(crossed.sum()) == 0 and int(flagged.sum()) == n, f"dt={dt}"
        x_end = out["world", "position"][:, 0, 0]
        assert torch.allclose(x_end, torch.full_like(x_end, -0.3), atol=1e-5)  # stopped at the contact point


# ----------------------------------------------------------------------------- agents


@PROPERTY
@given(dt=st.floats(0.05, 3.0), v_pref=st.floats(0.3, 3.0), radius=st.floats(0.1, 0.5),
       seed=st.integers(0, 2**31 - 1))
def test_pairs_that_meet_during_a_step_are_flagged_and_symmetric(dt, v_pref, radius, seed):
    generator = torch.Generator().manual_seed(seed)
    # two agents on an open floor: collisions are symmetric in the env's per-agent flags (no walls,
    # no third party)
    env = _env(32, 2, False, radius, v_pref, dt, torch.zeros(32, 0, 2, 2), generator)
    td = env.reset()
    position, done = _world(td)
    for _ in range(6):
        out = env.step(_random_actions(env, generator))["next"]
        after, done_after = _world(out)
        collided = _collided(out, env)
        both_moving = ~done.any(-1)
        assert torch.equal(collided[both_moving, 0], collided[both_moving, 1])
        path = _path_samples(position, after)  # [B, 2, S, 2]
        closest = torch.linalg.vector_norm(path[:, 0] - path[:, 1], dim=-1).amin(-1)  # [B]
        must_flag = both_moving & (closest < 2 * radius - 1e-3)
        assert collided[must_flag].all()
        assert not collided[both_moving & (closest > 2 * radius + 1e-3)].any()
        position, done = after, done_after


def test_head_on_pairs_never_pass_through_each_other():
    """384 pairs walk at each other at 1.3 m/s from 0.7 to 4.7 m apart: every pair is flagged, both
    agents in the same step, and none swaps sides unflagged."""
    n = 384
    generator = torch.Generator().manual_seed(1)
    for dt in (0.5, 1.0):
        gap = 0.7 + 4.0 * torch.rand(n, generator=generator)
        starts = torch.stack([torch.stack([-gap / 2, torch.zeros(n)], -1), torch.stack([gap / 2, torch.zeros(n)], -1)], 1)
        goals = starts.flip(1) * 10
        scenario = Replay(starts, goals, torch.tensor([0.0, math.pi]).expand(n, 2), torch.full((n, 2), 1.3),
                          torch.full((n, 2), 0.3))
        env = CrowdEnv(scenario, num_envs=n, n_humans=2, robot=False, seed=0, dt=dt, scans=False, time_limit=20.0)
        env.reset()
        flagged = torch.zeros(n, 2, dtype=torch.bool)
        for _ in range(int(4 / dt)):
            td = TensorDict({("humans", "action"): torch.tensor([1.0, 0.0]).expand(n, 2, 2).clone()}, batch_size=[n])
            out = env.step(td)["next"]
            collided = out["humans", "info", "collided"].squeeze(-1)
            assert torch.equal(collided[:, 0], collided[:, 1])
            flagged |= collided
            x = out["world", "position"][..., 0]
            assert not ((x[:, 0] > x[:, 1]) & ~flagged[:, 0]).any(), f"dt={dt}: a pair swapped sides unflagged"
        assert flagged.all(), f"dt={dt}"


@PROPERTY
@given(n_agents=st.integers(2, 7), spread=st.floats(0.5, 6.0), step=st.floats(0.0, 4.0),
       stopped=st.booleans(), seed=st.integers(0, 2**31 - 1))
def test_swept_contacts_match_the_closest_approach_and_a_sampled_oracle(n_agents, spread, step, stopped, seed):
    generator = torch.Generator().manual_seed(seed)
    batch = 64
    starts = (torch.rand(batch, n_agents, 2, generator=generator) - 0.5) * spread
    ends = starts + (torch.rand(batch, n_agents, 2, generator=generator) - 0.5) * step
    radii = 0.1 + 0.4 * torch.rand(batch, n_agents, generator=generator)
    present = torch.rand(batch, n_agents, generator=generator) > 0.15
    stop = torch.ones(batch, n_agents)
    if stopped:  # some discs stop early (a wall): they cover ``ends - starts`` in the part ``stop`` of the step
        stop = torch.where(torch.rand(batch, n_agents, generator=generator) < 0.3,
                           0.2 + 0.8 * torch.rand(batch, n_agents, generator=generator), stop)
    contact, _ = swept_disc_contacts(starts, ends, radii, present, stop)
    distance = swept_pairwise_surface_distance(starts, ends, radii, present, stop)
    assert torch.equal(contact, contact.transpose(1, 2))
    assert torch.equal(distance, distance.transpose(1, 2))
    assert torch.equal(contact, distance < 0)
    # the oracle: positions sampled over the step, each disc frozen after its stop
    time = torch.linspace(0, 1, ORACLE_SAMPLES).view(1, 1, -1)
    progress = torch.where(time >= stop.unsqueeze(-1), 1.0, time / stop.unsqueeze(-1)).unsqueeze(-1)
    path = starts.unsqueeze(2) + progress * (ends - starts).unsqueeze(2)  # [B, A, S, 2]
    gap = torch.linalg.vector_norm(path[:, :, None] - path[:, None], dim=-1).amin(-1)
    gap = gap - radii[:, :, None] - radii[:, None, :]
    valid = present[:, :, None] & present[:, None, :] & ~torch.eye(n_agents, dtype=torch.bool)
    # a sampled gap is a real one (overlap seen => contact); between samples the true gap is at most
    # (relative speed ≤ 2·0.71·step / 0.2) × (half a sample spacing) ≈ 0.014·step smaller
    assert contact[valid & (gap < -1e-5)].all()
    assert not contact[valid & (gap > 0.015 * step + 1e-4)].any()
    assert not contact[~valid].any()


# ----------------------------------------------------------------------------- scans


@PROPERTY
@given(n_rays=st.integers(1, 96), max_range=st.floats(0.2, 20.0), fov_deg=st.floats(1.0, 360.0),
       dt=st.floats(0.05, 2.0), seed=st.integers(0, 2**31 - 1))
def test_scans_stay_in_zero_to_max_range(n_rays, max_range, fov_deg, dt, seed):
    generator = torch.Generator().manual_seed(seed)
    walls = _random_walls(8, 3, generator)
    env = _env(8, 4, True, 0.3, 1.5, dt, walls, generator, scans=True, n_rays=n_rays, max_range=max_range,
               human_fov_deg=fov_deg, robot_fov_deg=fov_deg)
    scans = [env.reset()]
    for _ in range(5):
        scans.append(env.step(_random_actions(env, generator))["next"])
    for td in scans:
        for group in env.group_names:
            scan = td[group, "observation", "scan"]
            assert torch.isfinite(scan).all() and (scan >= 0).all() and (scan <= max_range).all()
    # the raw ray cast, with origins inside discs and on walls
    origins = (torch.rand(4, 5, 2, generator=generator) - 0.5) * 6
    discs = torch.cat((origins, origins[:, :2] + 0.05), dim=1)  # two discs contain an origin
    radii = 0.05 + torch.rand(4, 7, generator=generator)
    segments = torch.cat((walls[:4], torch.stack((origins[:, :1], origins[:, :1] + 1.0), dim=2)), dim=1)
    angles = ray_offsets(n_rays, math.radians(fov_deg)).expand(5, -1)
    ranges = cast_rays(origins, torch.rand(4, 5, generator=generator) * 6, angles, discs, radii, segments, max_range)
    assert torch.isfinite(ranges).all() and (ranges >= 0).all() and (ranges <= max_range).all()


# ----------------------------------------------------------------------------- resets and no-contact steps


@PROPERTY
@given(dt=st.floats(0.1, 1.5), scenario=st.sampled_from(["circle_cross", "square_cross", "open_room"]),
       seed=st.integers(0, 2**31 - 1))
def test_reset_agents_start_at_rest(dt, scenario, seed):
    generator = torch.Generator().manual_seed(seed)
    env = CrowdEnv(scenario, num_envs=16, n_humans=3, robot=True, seed=seed, dt=dt, scans=False, time_limit=100 * dt)
    td = env.reset()
    for _ in range(8):  # walk, turn and collide for a while
        td = env.step(_random_actions(env, generator))["next"]
    assert (td["world", "velocity"].abs().sum(-1) > 0).any()  # there is motion to forget
    mask = torch.rand(16, generator=generator) < 0.5
    mask[0], mask[1] = True, False
    before = td["world"].clone()
    request = td.clone()
    request["_reset"] = mask.view(16, 1)
    reset = env.reset(request)
    world = reset["world"]
    # reset envs: at rest at their new starts, time 0, nothing done, no event of the last step
    assert (world["velocity"][mask] == 0).all()
    assert (world["time"][mask] == 0).all() and not world["done"][mask].any()
    for group in env.group_names:
        info = reset[group, "info"]
        assert (info["velocity"][mask] == 0).all()
        assert not info["collided"][mask].any() and not info["reached_goal"][mask].any()
        for term in ("goal", "collision", "progress", "discomfort"):
            assert (info[f"reward_{term}"][mask] == 0).all()
        state = reset[group, "observation", "state"]
        assert (state[mask][..., 2:4] == 0).all()  # the internal state's velocity
    # the other envs keep their state
    for key in ("position", "velocity", "heading", "done"):
        assert torch.equal(world[key][~mask], before[key][~mask])
    # and the first step from rest moves every reset agent by at most v_pref·dt
    out = env.step(_random_actions(env, generator))["next"]
    moved = torch.linalg.vector_norm(out["world", "position"] - world["position"], dim=-1)
    assert (moved[mask] <= world["v_pref"][mask] * dt + 1e-5).all()


@PROPERTY
@given(dt=st.floats(0.05, 1.0), seed=st.integers(0, 2**31 - 1))
def test_steps_without_contact_end_exactly_where_the_kinematics_put_them(dt, seed):
    generator = torch.Generator().manual_seed(seed)
    env = CrowdEnv("circle_cross", num_envs=32, n_humans=5, robot=True, seed=seed, dt=dt, scans=False,
                   time_limit=100 * dt)
    td = env.reset()
    seen_free = False
    for _ in range(10):
        world = td["world"]
        action = _random_actions(env, generator)
        out = env.step(action.clone())["next"]
        speed_turn = torch.cat([action[g, "action"] for g in env.group_names], dim=1)
        expected, _, _ = unicycle_step(world["position"], world["heading"], speed_turn[..., 0] * world["v_pref"],
                                       speed_turn[..., 1] * world["omega_max"], dt)
        free = ~world["done"] & ~_collided(out, env)
        assert torch.equal(out["world", "position"][free], expected[free])
        seen_free |= bool(free.any())
        td = out
    assert seen_free
