"""PettingZoo ParallelEnv adapter: the official API test and the mapping to CrowdEnv."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from pettingzoo.test import parallel_api_test

from torchrl_crowd.envs import CrowdEnv, CrowdParallelEnv


@pytest.mark.parametrize("robot, observation_mode", [(True, "nested"), (False, "nested"), (True, "flat")])
def test_parallel_api_test_passes(robot, observation_mode, recwarn):
    env = CrowdParallelEnv(scenario="circle_cross", n_humans=3, robot=robot, n_rays=16, time_limit=3.0, seed=0,
                           observation_mode=observation_mode)
    parallel_api_test(env, num_cycles=60)
    assert not [w for w in recwarn if "agent" in str(w.message).lower()]  # the test's warnings


def test_agents_spaces_and_one_step():
    env = CrowdParallelEnv(scenario="circle_cross", n_humans=2, n_rays=16, seed=0)
    assert env.possible_agents == ["humans_0", "humans_1", "robot"]
    assert env.group_map == {"humans": ["humans_0", "humans_1"], "robot": ["robot"]}
    observations, infos = env.reset(seed=3)
    assert set(observations) == set(env.agents) == set(infos)
    for agent, observation in observations.items():
        space = env.observation_space(agent)
        assert space.contains(observation)
        assert observation["scan"].shape == (16,) and observation["state"].shape == (6,)
    assert env.action_space("robot").shape == (2,)
    assert set(infos["robot"]) == {"reached_goal", "collided", "min_separation"}  # the step's entries, at reset too
    # standing still: no agent moves, nobody finishes in one step, distance to goal unchanged
    actions = {agent: np.array([0.0, 0.0], dtype=np.float32) for agent in env.agents}
    after, rewards, terminations, truncations, infos = env.step(actions)
    for agent in env.possible_agents:
        assert after[agent]["state"][0] == pytest.approx(observations[agent]["state"][0], abs=1e-5)
        assert not terminations[agent] and not truncations[agent]
        assert set(infos[agent]) == {"reached_goal", "collided", "min_separation"}
    assert env.agents == env.possible_agents


def test_same_seed_same_observations():
    env = CrowdParallelEnv(scenario="open_room", n_humans=2, n_rays=8)
    first, _ = env.reset(seed=5)
    env.reset(seed=6)
    again, _ = env.reset(seed=5)
    np.testing.assert_array_equal(first["robot"]["state"], again["robot"]["state"])


def test_bad_input():
    with pytest.raises(ValueError, match="num_envs must be 1"):
        CrowdParallelEnv(scenario="circle_cross", num_envs=2, n_rays=8)
    with pytest.raises(ValueError, match="num_envs=1"):
        CrowdParallelEnv(CrowdEnv(scenario="circle_cross", num_envs=2, n_rays=8))
    env = CrowdParallelEnv(scenario="circle_cross", n_humans=2, n_rays=8, seed=0)
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    env.reset()
    with pytest.raises(KeyError, match="unknown agents"):
        env.step({"humans_7": np.zeros(2)})
    with pytest.raises(ValueError, match="shape"):
        env.step({"robot": np.zeros(3)})
    with pytest.raises(KeyError, match="unknown agent"):
        env.observation_space("ghost")


def _drive_to_goal(env, observations):
    """Full speed, turning towards the goal (h_g is state entry 1)."""
    return {agent: np.array([1.0, np.clip(obs["state"][1] / (np.pi * 0.1), -1, 1)], dtype=np.float32)
            for agent, obs in observations.items()}


def test_actions_for_finished_agents_are_ignored():
    env = CrowdParallelEnv(scenario="circle_cross", n_humans=3, n_rays=8, seed=0, time_limit=10.0)
    observations, _ = env.reset(seed=0)
    finished, last_state = [], {}
    while env.agents and not finished:
        observations, _, terminations, truncations, _ = env.step(_drive_to_goal(env, observations))
        finished = [a for a in terminations if terminations[a] or truncations[a]]
    assert finished and env.agents, "expected some agents to finish before the others"
    gone = finished[0]
    group, row = env._slot(gone)
    position = env.env._pos[0, env.env._slices["humans" if group == "humans" else "robot"].start + row].clone()
    # one action per possible agent, as TorchRL's PettingZooWrapper sends them: no error, no motion
    actions = {agent: np.array([1.0, 1.0], dtype=np.float32) for agent in env.possible_agents}
    observations, rewards, terminations, _, _ = env.step(actions)
    assert gone not in observations and gone not in rewards and gone not in terminations
    after = env.env._pos[0, env.env._slices["humans" if group == "humans" else "robot"].start + row]
    assert torch.equal(after, position)


def test_flat_observation_space():
    env = CrowdParallelEnv(scenario="circle_cross", n_humans=2, n_rays=10, seed=0, observation_mode="flat")
    observations, _ = env.reset(seed=1)
    space = env.observation_space("humans_0")
    assert space.shape == (16,) and (space.low[:6] <= -1e38).all() and (space.low[6:] == 0).all()
    assert (space.high[6:] == env.env.max_range).all()
    for agent, observation in observations.items():
        assert env.observation_space(agent).contains(observation)
