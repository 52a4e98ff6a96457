"""Every model shipped in the package zoo loads by name, runs in CrowdEnv and through CrowdDriver;
``proposed_3c/circle_cross`` keeps its success rate (a cheap regression guard of the P4 target)."""
from __future__ import annotations

import pytest
import torch
from torchrl.envs import TransformedEnv

from torchrl_crowd.crowds import LearnedCrowd, list_zoo
from torchrl_crowd.envs import CrowdEnv
from torchrl_crowd.eval import crowd_success
from torchrl_crowd.transforms import CrowdDriver

# spdiff/* are SPDiff diffusion crowds (their own loader and tests: tests/test_crowds_spdiff.py)
SHIPPED = [name for name in list_zoo() if not name.startswith("spdiff/")]
#: minimum success rate on 50 evaluation episodes (below each model's card figure on 500 episodes)
GUARDS = {"proposed_3c/circle_cross": 0.9, "proposed_3c_motion/open_room": 0.9, "proposed_3c_motion/circle_cross": 0.9,
          "proposed_6c_motion/open_room": 0.9, "proposed_3c_pace/open_room": 0.9,
          "proposed_6c_pace/open_room": 0.85}  # its card: 0.925
#: models whose codes must differ in where people walk: minimum head-on passing-side spread over the codes
#: (max - min share of right passes; the shipped models measure 1.00 on 20 crossings per code)
SIDE_GUARDS = {"proposed_3c_motion/open_room": 0.5, "proposed_3c_motion/circle_cross": 0.5,
               "proposed_6c_motion/open_room": 0.5, "proposed_3c_pace/open_room": 0.5,
               "proposed_6c_pace/open_room": 0.5}

if SHIPPED:
    MODELS = SHIPPED
else:
    MODELS = [pytest.param(None, marks=pytest.mark.skip(reason="the package zoo (torchrl_crowd/zoo) holds no model"))]


pytestmark = pytest.mark.usefixtures("one_thread")  # small kernels: a second thread is ~10x slower here


def _env(crowd, num_envs, robot):
    env = crowd.recipe["env"]
    n_humans = env["n_humans"]
    if robot:  # the robot takes one of the scenario's slots
        from torchrl_crowd import scenarios

        n_humans = min(n_humans, scenarios.get(env["scenario"]).capacity(robot=True))
    return CrowdEnv(env["scenario"], num_envs=num_envs, n_humans=n_humans, robot=robot, seed=0, n_rays=env["n_rays"],
                    max_range=env["max_range"], dt=env["dt"], time_limit=env["time_limit"],
                    human_kinematics=env["human_kinematics"], **env["kwargs"])


@pytest.mark.parametrize("name", MODELS)
def test_loads_and_runs_in_crowd_env(name):
    torch.manual_seed(0)
    crowd = LearnedCrowd.load(name, seed=0)
    assert all(p.dtype == torch.float32 for p in crowd.networks.parameters())
    rollout = _env(crowd, num_envs=2, robot=False).rollout(30, policy=crowd, break_when_any_done=False)
    action = rollout["humans", "action"]
    assert action.shape[:2] == (2, 30) and torch.isfinite(action).all()
    moved = rollout["next", "world", "position"][:, -1] - rollout["world", "position"][:, 0]
    assert moved.norm(dim=-1).max() > 0.3  # the humans walk


@pytest.mark.parametrize("name", MODELS)
def test_drives_humans_around_a_robot(name):
    torch.manual_seed(0)
    crowd = LearnedCrowd.load(name, seed=0)
    env = TransformedEnv(_env(crowd, num_envs=2, robot=True), CrowdDriver(crowd))
    rollout = env.rollout(30, break_when_any_done=False)
    assert "humans" not in rollout.keys()
    n_humans = env.base_env.n_humans
    moved = rollout["next", "world", "position"][:, -1, :n_humans] - rollout["world", "position"][:, 0, :n_humans]
    assert moved.norm(dim=-1).max() > 0.3


@pytest.mark.parametrize("name", [m for m in SHIPPED if m in GUARDS] or [
    pytest.param(None, marks=pytest.mark.skip(reason=f"none of {sorted(GUARDS)} is in the zoo"))])
def test_success_guard(name):
    crowd = LearnedCrowd.load(name, seed=0)
    result = crowd_success(crowd, episodes=50, seed=0, env_overrides={"compile_raycast": False})
    assert result["success"] >= GUARDS[name], result


@pytest.mark.parametrize("name", [m for m in SHIPPED if m in SIDE_GUARDS] or [
    pytest.param(None, marks=pytest.mark.skip(reason=f"none of {sorted(SIDE_GUARDS)} is in the zoo"))])
def test_codes_change_the_passing_side(name):
    from torchrl_crowd.eval import head_on_diversity

    result = head_on_diversity(LearnedCrowd.load(name, seed=0), samples=10, seed=0)
    assert result["side_spread"] >= SIDE_GUARDS[name], {k: v["right_fraction"] for k, v in result["per_condition"].items()}
