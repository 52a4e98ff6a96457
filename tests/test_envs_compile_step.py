"""``CrowdEnv(compile_step=...)``: the physics step as one tensor function; its dense path is the gathered one.

The compiled step against the eager one: ``tests/test_envs_compile_collisions.py``.
"""

import dataclasses

import pytest
import torch
from torchrl.envs.utils import step_mdp

from torchrl_crowd.envs import CrowdEnv
from torchrl_crowd.envs.crowd_env import AUTO_COMPILE_STEP_MIN_AGENTS
from torchrl_crowd.envs.physics import advance


def _state(env):
    return {"pos": env._pos, "heading": env._heading, "goal": env._goal, "start": env._start, "radius": env._radius,
            "present": env._present, "active": env._active, "terminated": env._terminated,
            "truncated": env._truncated, "steps": env._steps, "max_steps": env._max_steps_tensor, "walls": env._walls}


def _random_actions(env, generator):
    return {group: torch.rand(env.num_envs, env._slices[group].stop - env._slices[group].start, 2,
                              generator=generator) * 2 - 1 for group in env.group_names}


def test_small_batches_stay_eager_and_bad_compile_choice_raises():
    assert not CrowdEnv("square_cross", num_envs=8, n_humans=5, robot=False, scans=False,
                        compile_step="auto").compiles_step
    large = -(-AUTO_COMPILE_STEP_MIN_AGENTS // 5)
    assert CrowdEnv("square_cross", num_envs=large, n_humans=5, robot=False, scans=False,
                    compile_step="auto").compiles_step
    assert not CrowdEnv("square_cross", num_envs=large, n_humans=5, robot=False, scans=False).compiles_step  # opt-in
    assert not CrowdEnv("square_cross", num_envs=2048, n_humans=5, robot=False, scans=False,
                        compile_step=False).compiles_step
    with pytest.raises(ValueError, match="compile_step must be True, False or 'auto'"):
        CrowdEnv("square_cross", num_envs=4, compile_step="fast")


@pytest.mark.parametrize("options", [
    {"scenario": "square_cross", "robot": False},
    {"scenario": "circle_cross", "robot": True, "on_done": "new_goal"},
    {"scenario": "open_room", "robot": False, "n_humans": 3, "human_kinematics": "holonomic", "on_done": "stop"},
    {"scenario": "square_cross", "robot": True, "human_reward": [10, -20, 0.2, 2, 0.1, 1.0, 0.5, 3.0]},
])
def test_dense_swept_tests_give_the_gathered_step_bit_for_bit(options):
    # the compiled step runs the exact swept tests on every agent and pair; eager, that is bitwise the
    # step that gathers the close ones (dt 0.25 s: many wall and agent contacts, per-agent weights)
    options = {"n_humans": 5, **options}
    env = CrowdEnv(num_envs=48, scans=False, seed=1, dt=0.25, **options)
    env.reset()
    generator = torch.Generator().manual_seed(0)
    dense = dataclasses.replace(env._step_config, dense=True)
    contacts = 0
    for step in range(40):
        actions = _random_actions(env, generator)
        td = env.reset() if step == 0 else td
        for group, action in actions.items():
            td[group, "action"] = action
        speed, turn, holo = env._actions_to_motion(td)
        weights = torch.rand(48, env.n_agents, 2, generator=generator) if step % 2 else None
        gathered = advance(env._step_config, _state(env), speed, turn, holo, env._reward_table, weights)
        everywhere = advance(dense, _state(env), speed, turn, holo, env._reward_table, weights)
        assert gathered.keys() == everywhere.keys()
        for key, value in gathered.items():
            assert torch.equal(value, everywhere[key]), key
        contacts += int(gathered["collided"].sum())
        td = step_mdp(env.step(td))
    assert contacts > 0  # the contact path ran
