"""``CrowdEnv(compile_collisions=...)`` and ``compile_step=...``: the compiled kernels change nothing but rounding."""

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
@pytest.mark.parametrize("option, scenario, robot", [("compile_collisions", "square_cross", False),
                                                     ("compile_collisions", "circle_cross", True),
                                                     ("compile_step", "circle_cross", True)])
def test_compiled_kernels_give_the_eager_steps(option, scenario, robot, step_side_by_side):
    # the same seeded random actions (dt 0.25 s: many wall and agent contacts) on both envs. The compiled
    # distances give bitwise the eager positions; the compiled whole step rounds differently (same flags)
    envs = [CrowdEnv(scenario, num_envs=64, n_humans=5, robot=robot, scans=False, seed=1, dt=0.25,
                     **{option: choice}) for choice in (False, True)]
    assert envs[1].compiles_collisions if option == "compile_collisions" else envs[1].compiles_step
    exact = ("position", "velocity") if option == "compile_collisions" else ()
    tds = [env.reset() for env in envs]
    generator = torch.Generator().manual_seed(0)
    collisions = 0
    for _ in range(40):
        stepped = step_side_by_side(envs, tds, generator)
        eager, compiled = (td["next"] for td in stepped)
        for group in envs[0].group_names:
            for key in ("collided", "reached_goal", "active", *exact):
                assert torch.equal(eager[group, "info", key], compiled[group, "info", key]), (group, key)
            for key in ("position", "velocity", "min_separation", "reward_progress"):
                torch.testing.assert_close(compiled[group, "info", key], eager[group, "info", key], atol=1e-5,
                                           rtol=1e-5)
            assert torch.equal(eager[group, "done"], compiled[group, "done"])
        collisions += int(eager["humans", "info", "collided"].sum())
        tds = [step_mdp(td) for td in stepped]
    assert collisions > 0  # the test exercised the contact path
    assert envs[1]._pos.is_contiguous()  # the env keeps its row-major state
