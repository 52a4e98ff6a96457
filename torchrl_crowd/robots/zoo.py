"""The robot zoo: trained robot policies shipped with the package, each with a measured card."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

__all__ = ["export_robot_to_zoo", "evaluate_robot_for_card"]


def evaluate_robot_for_card(policy, episodes: int = 500, seed: int = 0, num_envs: int = 50) -> dict[str, Any]:
    """Success / collision / timeout and navigation time of ``policy`` in its training scenario and crowd.

    Deterministic actions (the Gaussian's mean), ``episodes`` episodes from env seed ``seed`` (the
    CrowdNav conventions of :func:`torchrl_crowd.eval.evaluate_robot`).
    """
    import torch

    from torchrl_crowd.eval import evaluate_robot

    torch.manual_seed(seed)
    env = policy.make_env(num_envs=num_envs, seed=seed)
    summary = evaluate_robot(env, policy, episodes=episodes).as_dict()
    recipe = policy.recipe
    return {"training_scenario": {"scenario": recipe.env.scenario, "crowd": recipe.crowd.name,
                                  "n_humans": recipe.env.n_humans, "seed": seed, **summary}}


def export_robot_to_zoo(run_dir: str | os.PathLike, name: str, *, evaluate: bool = True, episodes: int = 500,
                        seed: int = 0, overwrite: bool = False, directory: str | os.PathLike | None = None) -> Path:
    """Copy a robot run's checkpoint into the robot zoo (``NAME.pt`` fp16 + ``NAME.json`` card), measured.

    Args:
        run_dir: a ``run.learner=robot`` run directory or checkpoint.
        name: robot-zoo name, ``NETWORK/CROWD`` by convention (``"dmca/sfm_c"``).
        evaluate: put the training-scenario success rate of the shipped weights into the card.
        episodes, seed: of that evaluation.
        overwrite: replace an existing model.
        directory: zoo root (default :data:`~torchrl_crowd.robots.ROBOT_ZOO`).

    Raises:
        torchrl_crowd.crowds.zoo.ZooError: as :func:`~torchrl_crowd.zoo_export.export_to_zoo`.
        ValueError: the checkpoint trained the crowd, not a robot.
    """
    from torchrl_crowd.crowds.zoo import update_card
    from torchrl_crowd.zoo_export import export_to_zoo
    from torchrl_crowd.robots.policy import ROBOT_ZOO, RobotPolicy

    root = Path(directory) if directory is not None else ROBOT_ZOO
    path = export_to_zoo(run_dir, name, directory=root, overwrite=overwrite)
    try:
        policy = RobotPolicy.load(path)
    except ValueError:
        path.unlink()
        path.with_suffix(".json").unlink()
        raise
    if evaluate:
        update_card(name, evaluate_robot_for_card(policy, episodes=episodes, seed=seed), directory=root)
    return path
