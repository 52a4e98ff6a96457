"""CrowdEnv with generic TorchRL / PettingZoo code: flat observations, group keys, renders,
``PettingZooWrapper`` with masks, and the done / trajectory-id facts docs/interop.md states."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.collectors.utils import split_trajectories
from torchrl.envs import PettingZooWrapper
from torchrl.envs.utils import check_env_specs

from torchrl_crowd.envs import CrowdEnv, CrowdParallelEnv


class GoalSeeker(torch.nn.Module):
    """Full speed, turning towards the goal: reads ``(G, "observation")`` nested or flat, any group key."""

    def __init__(self, env: CrowdEnv):
        super().__init__()
        self.keys, self.flat = list(env.group_keys.values()), env.observation_mode == "flat"

    def forward(self, td):
        for key in self.keys:
            observation = td[key, "observation"]
            state = observation[..., :6] if self.flat else observation["state"]
            turn = (state[..., 1] / (torch.pi * 0.1)).clamp(-1, 1)  # h_g over one step of turning
            td[key, "action"] = torch.stack((torch.ones_like(turn), turn), dim=-1)
        return td


def _pair(**kwargs):
    common = dict(scenario="circle_cross", num_envs=3, n_humans=3, n_rays=12, seed=4)
    common.update(kwargs)
    return CrowdEnv(**common), CrowdEnv(observation_mode="flat", **common)


# -- flat observations ---------------------------------------------------------------------------
@pytest.mark.parametrize("scans", [True, ("robot",), False])
def test_flat_observation_is_state_then_scan(scans):
    nested, flat = _pair(scans=scans)
    a, b = nested.rollout(15, GoalSeeker(nested)), flat.rollout(15, GoalSeeker(flat))
    check_env_specs(flat)  # after the rollouts: its own rollout advances the env's generator
    for group in ("humans", "robot"):
        parts = [a[group, "observation", "state"]]
        if ("scan",) in nested.observation_spec[group, "observation"].keys(True):
            parts.append(a[group, "observation", "scan"])
        expected = torch.cat(parts, dim=-1)
        assert b[group, "observation"].shape == expected.shape == (3, 15, flat.observation_spec[group].shape[1],
                                                                   6 + 12 * (len(parts) - 1))
        torch.testing.assert_close(b[group, "observation"], expected)
        torch.testing.assert_close(b["next", group, "observation"], torch.cat(
            [a["next", group, "observation", k] for k in ("state", "scan")[: len(parts)]], dim=-1))
        assert flat.observation_spec[group, "observation"].shape[-1] == expected.shape[-1]


def test_flat_rollouts_stop_when_all_done():
    env = CrowdEnv("circle_cross", num_envs=4, n_humans=3, robot=False, n_rays=8, seed=1, time_limit=8.0,
                   observation_mode="flat")
    rollout = env.rollout(200, GoalSeeker(env), break_when_all_done=True)
    assert rollout.shape[1] < 80  # every scene ended (goal, collision or the 80-step limit) before 200 steps
    assert bool(rollout["next", "done"][:, -1].all())
    assert env.max_steps == 80


# -- group keys, group_map, max_steps --------------------------------------------------------------
def test_group_keys_rename_the_tensordict_entries():
    env = CrowdEnv("circle_cross", num_envs=2, n_humans=3, robot=True, n_rays=8, seed=0,
                   group_keys={"humans": "agents"}, observation_mode="flat")
    assert env.group_map == {"agents": ["human_0", "human_1", "human_2"], "robot": ["robot_0"]}
    assert set(env.action_keys) == {("agents", "action"), ("robot", "action")}
    rollout = env.rollout(5, GoalSeeker(env))
    assert rollout["next", "agents", "reward"].shape == (2, 5, 3, 1)
    assert "humans" not in rollout.keys()
    # the same scene as the default keys: renaming changes no number
    plain = CrowdEnv("circle_cross", num_envs=2, n_humans=3, robot=True, n_rays=8, seed=0, observation_mode="flat")
    torch.testing.assert_close(plain.rollout(5, GoalSeeker(plain))["next", "humans", "observation"],
                               rollout["next", "agents", "observation"])
    check_env_specs(env)


def test_a_single_group_env_has_the_single_keys_generic_code_reads():
    env = CrowdEnv("circle_cross", num_envs=2, n_humans=4, robot=False, n_rays=8, seed=0, time_limit=3.0,
                   observation_mode="flat", group_keys={"humans": "agents"})
    assert env.action_key == ("agents", "action") and env.reward_key == ("agents", "reward")
    assert env.n_agents == 4 and env.max_steps == 30
    spec = env.full_action_spec_unbatched[env.action_key]
    assert spec.shape == (4, 2) and spec.space.low[0].tolist() == [0.0, -1.0]


def test_max_steps_with_per_env_time_limits():
    env = CrowdEnv("open_room", num_envs=2, n_humans=2, n_rays=8, time_limit=[2.0, 3.5])
    assert env.max_steps == 35


def test_bad_observation_mode_and_group_keys():
    with pytest.raises(ValueError, match="observation_mode must be one of"):
        CrowdEnv("open_room", n_humans=2, n_rays=8, observation_mode="concat")
    with pytest.raises(ValueError, match="unknown group"):
        CrowdEnv("open_room", n_humans=2, n_rays=8, robot=False, group_keys={"robot": "bot"})
    with pytest.raises(ValueError, match="its own key"):
        CrowdEnv("open_room", n_humans=2, n_rays=8, group_keys={"humans": "robot"})
    with pytest.raises(ValueError, match=r"group_keys\['humans'\]"):
        CrowdEnv("open_room", n_humans=2, n_rays=8, group_keys={"humans": "world"})
    with pytest.raises(ValueError, match="must be a dict"):
        CrowdEnv("open_room", n_humans=2, n_rays=8, group_keys=["agents"])


# -- render ------------------------------------------------------------------------------------------
def test_render_rgb_array_frames():
    env = CrowdEnv("circle_cross", num_envs=2, n_humans=3, n_rays=8, seed=0)
    start = env.reset()
    frame = env.render(mode="rgb_array", env_index=1)
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3 and min(frame.shape[:2]) > 100
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 10  # a drawing, not a blank canvas
    env.rollout(10, GoalSeeker(env), auto_reset=False, tensordict=start, break_when_any_done=False)
    later = env.render(env_index=1)
    assert later.shape == frame.shape and not np.array_equal(later, frame)  # the agents moved
    with pytest.raises(ValueError, match="only mode='rgb_array'"):
        env.render(mode="human")
    with pytest.raises(IndexError, match="env_index=2"):
        env.render(env_index=2)


# -- PettingZoo round trip through TorchRL ---------------------------------------------------------
def test_pettingzoo_wrapper_round_trip_with_masks():
    parallel = CrowdParallelEnv(scenario="circle_cross", n_humans=3, n_rays=8, seed=0, time_limit=8.0)
    env = PettingZooWrapper(parallel, use_mask=True, done_on_any=False)
    assert env.group_map == parallel.group_map == {"humans": ["humans_0", "humans_1", "humans_2"], "robot": ["robot"]}
    check_env_specs(env)
    rollout = env.rollout(150, GoalSeeker(parallel.env), break_when_any_done=False)
    mask = rollout["next", "humans", "mask"]  # [T, 3]: the agent was live after the step
    done = rollout["next", "humans", "done"][..., 0]
    root_done = rollout["next", "done"][:, 0]
    assert bool(root_done.any())
    first_end = int(root_done.nonzero()[0])
    episode = slice(0, first_end + 1)
    # agents finished at different steps within the first episode, and the mask follows them
    finish_step = done[episode].float().argmax(0)
    assert bool(done[first_end].all()) and len(set(finish_step.tolist())) > 1
    for agent in range(3):
        step = int(finish_step[agent])
        assert bool(mask[:step, agent].all()) and not bool(mask[step:first_end + 1, agent].any())
    # the root is done only when every agent is (done_on_any=False)
    assert torch.equal(root_done[episode], torch.cat((done, rollout["next", "robot", "done"][..., 0]), -1)[episode].all(-1))
    # after the ending step the wrapper fills the agent's row itself: zeros, terminated and truncated both set
    was_masked = torch.cat((torch.zeros_like(mask[:1]), ~mask[:-1]), dim=0)
    after = ~mask & was_masked
    assert bool(after.any())
    assert bool(rollout["next", "humans", "terminated"][after].all() & rollout["next", "humans", "truncated"][after].all())
    assert bool((rollout["next", "humans", "reward"][after] == 0).all())
    assert bool((rollout["next", "humans", "observation", "state"][after] == 0).all())
    # infos travel through the wrapper: at its ending step an agent is terminated iff it reached its goal or collided
    event = rollout["next", "humans", "info", "reached_goal"] + rollout["next", "humans", "info", "collided"]
    terminated = rollout["next", "humans", "terminated"][..., 0]
    for agent in range(3):
        step = int(finish_step[agent])
        assert bool(terminated[step, agent]) == bool(event[step, agent] > 0)


def test_pettingzoo_wrapper_with_flat_observations():
    parallel = CrowdParallelEnv(scenario="circle_cross", n_humans=2, n_rays=8, seed=0, observation_mode="flat")
    env = PettingZooWrapper(parallel, use_mask=True, done_on_any=False)
    check_env_specs(env)
    assert env.observation_spec["humans", "observation"].shape == (2, 14)
    assert env.observation_spec["robot", "observation"].shape == (1, 14)


def test_pettingzoo_render():
    env = CrowdParallelEnv(scenario="circle_cross", n_humans=2, n_rays=8, seed=0, render_mode="rgb_array")
    env.reset(seed=1)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    silent = CrowdParallelEnv(scenario="circle_cross", n_humans=2, n_rays=8, seed=0)
    silent.reset()
    with pytest.warns(UserWarning, match="without a render mode"):
        assert silent.render() is None
    with pytest.raises(ValueError, match="render_mode must be None or one of"):
        CrowdParallelEnv(scenario="circle_cross", n_humans=2, n_rays=8, render_mode="human")


# -- per-agent done, trajectory ids (what docs/interop.md states) ---------------------------------
def test_collector_traj_ids_advance_on_per_agent_done_and_the_root_done_split():
    env = CrowdEnv("circle_cross", num_envs=2, n_humans=3, robot=False, n_rays=8, seed=0, time_limit=8.0)
    collector = Collector(env, GoalSeeker(env), frames_per_batch=200, total_frames=200,
                          auto_register_policy_transforms=False)
    batch = next(iter(collector))  # [2, 100]
    collector.shutdown()
    agent_done = batch["next", "humans", "done"][..., 0]  # [2, 100, 3]
    root_done = batch["next", "done"][..., 0]  # [2, 100]
    lone = agent_done.any(-1) & ~root_done  # some human done, the scene not
    assert bool(lone.any())
    # ... and the collector did not reset the scene there: its clock runs on
    time = batch["world", "time"][..., 0]
    torch.testing.assert_close((time[:, 1:] - time[:, :-1])[lone[:, :-1]], torch.full_like(time[:, 1:][lone[:, :-1]], 0.1))
    traj = batch["collector", "traj_ids"]
    # the collector's id changes after every step at which any done flag is set
    changes = traj[:, 1:] != traj[:, :-1]
    assert torch.equal(changes, agent_done.any(-1)[:, :-1] | root_done[:, :-1])
    # splitting on the root done instead gives one trajectory per episode
    by_episode = split_trajectories(batch.exclude(("collector", "traj_ids")), done_key="done")
    n_episodes = int(root_done.sum()) + int((~root_done[:, -1]).sum())
    assert by_episode.shape[0] == n_episodes


def test_copying_the_root_done_onto_agents_moves_their_endings():
    """The stock tutorial's block: an agent's own ending step no longer reads done, the root's does."""
    env = CrowdEnv("circle_cross", num_envs=2, n_humans=3, robot=False, n_rays=8, seed=0, time_limit=8.0)
    rollout = env.rollout(80, GoalSeeker(env), break_when_any_done=False)
    agent_done = rollout["next", "humans", "done"]  # [2, T, 3, 1]
    copied = rollout["next", "done"].unsqueeze(-1).expand_as(agent_done)
    early = agent_done & ~copied  # done for the agent, not yet for the scene
    first = _first(agent_done)
    assert bool((early & first).any()) and bool((early & ~first).any())
    reward = rollout["next", "humans", "reward"]
    # the ending step carries the goal or collision reward; the copy makes it a non-terminal step
    assert bool((reward[early & first] != 0).all())
    # after it the agent's reward is 0 and its state frozen (speed 0 from the step after its ending)
    assert bool((reward[early & ~first] == 0).all())
    state = rollout["next", "humans", "observation", "state"]  # [B, T, 3, 6]
    settled = (early & ~first)[:, 1:, :, 0] & (early & ~first)[:, :-1, :, 0]  # two post-ending steps in a row
    torch.testing.assert_close(state[:, 1:][settled], state[:, :-1][settled])


def _first(done: torch.Tensor) -> torch.Tensor:
    """``[B, T, n, 1]``: True only at the first done step of each agent."""
    before = torch.cat((torch.zeros_like(done[:, :1]), done[:, :-1]), dim=1)
    return done & ~before
