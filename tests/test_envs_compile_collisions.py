"""``CrowdEnv(compile_collisions=...)``: the compiled dense distances of the collision test change nothing."""

import pytest
import torch
from torchrl.envs.utils import step_mdp

from torchrl_crowd.envs import CrowdEnv
from torchrl_crowd.envs.crowd_env import AUTO_COMPILE_MIN_AGENTS


def test_small_batches_stay_eager_and_bad_compile_choice_raises():
    assert not CrowdEnv("square_cross", num_envs=8, n_humans=5, robot=False, scans=False).compiles_collisions
    large = CrowdEnv("square_cross", num_envs=-(-AUTO_COMPILE_MIN_AGENTS // 5), n_humans=5, robot=False, scans=False)
    assert large.compiles_collisions
    assert not CrowdEnv("square_cross", num_envs=2048, n_humans=5, robot=False, scans=False,
                        compile_collisions=False).compiles_collisions
    with pytest.raises(ValueError, match="compile_collisions must be True, False or 'auto'"):
        CrowdEnv("square_cross", num_envs=4, compile_collisions="fast")


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:torchrl_crowd. compiling")
@pytest.mark.parametrize("scenario, robot", [("square_cross", False), ("circle_cross", True)])
def test_compiled_collision_distances_give_the_eager_steps(scenario, robot):
    # the same seeded random actions (dt 0.25 s: many wall and agent contacts) on both envs
    envs = [CrowdEnv(scenario, num_envs=64, n_humans=5, robot=robot, scans=False, seed=1, dt=0.25,
                     compile_collisions=choice) for choice in (False, True)]
    tds = [env.reset() for env in envs]
    generator = torch.Generator().manual_seed(0)
    collisions = 0
    for _ in range(40):
        actions = {group: torch.rand(64, n, 2, generator=generator) * 2 - 1
                   for group, n in (("humans", 5), ("robot", 1)) if group in envs[0].group_names}
        for td in tds:
            for group, action in actions.items():
                td[group, "action"] = action.clone()
        stepped = [env.step(td) for env, td in zip(envs, tds)]
        eager, compiled = (td["next"] for td in stepped)
        for group in actions:
            for key in ("collided", "reached_goal", "active", "position", "velocity"):
                assert torch.equal(eager[group, "info", key], compiled[group, "info", key]), (group, key)
            torch.testing.assert_close(compiled[group, "info", "min_separation"], eager[group, "info", "min_separation"])
        collisions += int(eager["humans", "info", "collided"].sum())
        tds = [step_mdp(td) for td in stepped]
    assert collisions > 0  # the test exercised the contact path
