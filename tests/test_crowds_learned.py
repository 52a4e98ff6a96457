"""LearnedCrowd: a training checkpoint as a crowd model (env.rollout, CrowdDriver, z handling, state)."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from torchrl_crowd.crowds import LearnedCrowd
from torchrl_crowd.envs import CrowdEnv
from torchrl_crowd.recipes import build_env, build_networks, load_recipe

from _tiny_recipe import RECIPES, TINY, train_tiny  # noqa: E402


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return train_tiny(tmp_path_factory.mktemp("learned"))


def _training_policy_and_env(run_dir, z, time_limit, num_envs, seed):
    """The run's networks as trained and the training env with every human on code ``z``."""
    recipe = load_recipe(RECIPES / "smoke.yaml", TINY + [f"env.time_limit={time_limit}"])
    networks = build_networks(recipe)
    networks.load_state_dict(torch.load(run_dir / "checkpoints" / "last.pt", weights_only=False)["model"])
    return networks, build_env(recipe, networks, num_envs=num_envs, seed=seed, fixed_code=z)


def _env(num_envs=3, robot=False, seed=0):
    return CrowdEnv("open_room", num_envs=num_envs, n_humans=2, robot=robot, n_rays=64, seed=seed, time_limit=2.0)


def test_rollout_policy_keeps_state_and_restarts_episodes(run_dir):
    crowd = LearnedCrowd.load(run_dir, seed=0)
    td = _env().rollout(40, policy=crowd, break_when_any_done=False)  # 2 s episodes: several restarts
    assert td["humans", "action"].shape == (3, 40, 2, 2)
    assert td["humans", "crowd_hidden"].shape == (3, 40, 2, 1, 16)
    steps = td["humans", "crowd_steps"][..., 0]
    time = td["world", "time"][..., 0]
    # The step counter follows the env clock: it restarts with every episode.
    assert torch.equal(steps, (time / 0.1).round().long() + 1)
    # z is fixed within an episode and redrawn at the next one.
    latent = td["humans", "crowd_latent"]
    same_episode = time[:, 1:] > 0
    assert torch.equal(latent[:, 1:][same_episode], latent[:, :-1][same_episode])
    assert set(latent.unique().tolist()) <= {0, 1, 2}
    # Done humans stand still.
    done = td["world", "done"]
    assert (td["humans", "action"][done] == 0).all()


def test_actions_equal_the_training_policy(run_dir):
    """Same states, same z, deterministic mode: LearnedCrowd acts exactly as the policy it was trained as."""
    z = torch.tensor([2, 0])
    networks, train_env = _training_policy_and_env(run_dir, z, time_limit=2.0, num_envs=3, seed=5)
    crowd_env = _env(seed=5)
    crowd = LearnedCrowd.load(run_dir, z=z, sample=False)
    carry_a, carry_b = train_env.reset(), crowd_env.reset()
    for _ in range(45):
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            carry_a = networks.policy(carry_a)
        carry_b = crowd(carry_b)
        assert torch.allclose(carry_a["humans", "action"], carry_b["humans", "action"], atol=1e-6)
        _, carry_a = train_env.step_and_maybe_reset(carry_a)
        _, carry_b = crowd_env.step_and_maybe_reset(carry_b)
    assert (carry_b["humans", "crowd_latent"] == z).all()


def test_sampled_actions_equal_the_training_policy_and_skip_finished_humans(run_dir):
    """Sampled actions are the training policy's samples under the same RNG state; skipping the finished
    humans (the default) leaves the walking humans' actions exactly as running every row."""
    z = torch.tensor([1, 2])
    networks, train_env = _training_policy_and_env(run_dir, z, time_limit=4.0, num_envs=6, seed=7)
    every_row, walking_only = LearnedCrowd.load(run_dir, z=z, skip_finished=False), LearnedCrowd.load(run_dir, z=z)
    envs = [CrowdEnv("open_room", num_envs=6, n_humans=2, robot=False, n_rays=64, seed=7, time_limit=4.0) for _ in range(2)]
    carry = [train_env.reset(), envs[0].reset(), envs[1].reset()]
    skipped = 0
    for step in range(39):  # one episode (no auto-reset): finished humans stay finished
        walking = carry[2]["world", "active"] & ~carry[2]["world", "done"]
        for index, policy in enumerate((networks.policy, every_row, walking_only)):
            torch.manual_seed(step)
            with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
                carry[index] = policy(carry[index])
        train_action, all_action, skip_action = (c["humans", "action"] for c in carry)
        assert torch.allclose(train_action[walking], all_action[walking], atol=1e-6)
        assert torch.equal(all_action, skip_action)
        skipped += int((~walking).sum())
        carry = [step_mdp(env.step(c)) for env, c in zip([train_env, *envs], carry)]
    assert skipped > 0  # some humans finished while others walked


def test_drives_the_humans_around_a_robot(run_dir):
    from torchrl_crowd.transforms.crowd_driver import CrowdDriver

    env = TransformedEnv(_env(num_envs=2, robot=True), CrowdDriver(LearnedCrowd.load(run_dir, z=1)))
    rollout = env.rollout(25, break_when_any_done=False)
    assert "humans" not in rollout.keys()
    moved = rollout["next", "world", "position"][:, -1, :2] - rollout["world", "position"][:, 0, :2]
    assert moved.norm(dim=-1).max() > 0.1
    assert (env.transform.crowd_state["humans", "crowd_latent"] == 1).all()


def test_bad_arguments(run_dir, tmp_path):
    with pytest.raises(ValueError, match=r"codes in \[0, 2\]"):
        LearnedCrowd.load(run_dir, z=3)
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        LearnedCrowd.load(tmp_path / "nothing")
    crowd = LearnedCrowd.load(run_dir)
    with pytest.raises(ValueError, match=r"n_rays=64, this env casts 32 rays"):
        CrowdEnv("open_room", num_envs=1, n_humans=2, robot=False, n_rays=32).rollout(2, policy=crowd)
