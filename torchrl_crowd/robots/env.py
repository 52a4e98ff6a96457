"""The robot's training and test env: a crowd model moves the humans, the robot is the only learner.

``make_robot_env`` stacks, on a :class:`~torchrl_crowd.envs.CrowdEnv` with a robot:

1. :class:`~torchrl_crowd.transforms.CrowdDriver` around the crowd (a rule-based model by name, a zoo
   model or a checkpoint), checked against the env first (:func:`check_crowd_compatible`);
2. :class:`~torchrl.envs.InitTracker` (``is_init``, where episodes start);
3. :class:`~torchrl_crowd.transforms.ScanStack` on the robot's scans (DMCA: 3, DRL-VO: 10);
4. for DRL-VO the pedestrian kinematic map and, optionally, DRL-VO's reward.

Only the robot's group is left in the specs, so any single-agent TorchRL learner sees a plain env.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import torch

__all__ = ["resolve_crowd", "check_crowd_compatible", "make_robot_env", "CrowdMismatchError", "NETWORK_STACK"]

#: scans a network reads per step, by network name
NETWORK_STACK = {"dmca": 3, "drl_vo": 10}


class CrowdMismatchError(ValueError):
    """A crowd model cannot drive the humans of this env (kinematics, scan settings); both values are named."""


def resolve_crowd(name: str, device: Any = "cpu", **kwargs) -> torch.nn.Module:
    """A crowd model from a name: rule-based (``sfm_c`` …), a zoo model or a checkpoint path.

    Args:
        name: ``sfm_a``, ``sfm_c``, ``orca``, ``pt_orca``, ``constant_velocity``; a zoo name such as
            ``proposed_3c/square_cross``; or a training run / checkpoint path.
        device: device of a learned crowd's networks.
        **kwargs: the model's keyword arguments (``z``, ``sample``, ``seed`` for a learned crowd).

    Raises:
        ValueError: the name is neither a rule-based model nor a loadable checkpoint (the message lists both).
    """
    from torchrl_crowd import crowds
    from torchrl_crowd.crowds import LearnedCrowd

    if name in crowds.RULE_BASED:
        return crowds.get(name, **kwargs)
    if Path(name).parts[:1] == ("spdiff",):  # the data-driven crowd of the zoo (docs/spdiff.md)
        from torchrl_crowd.crowds.spdiff import SPDiff

        return SPDiff.load(name, device=device, **kwargs)
    try:
        return LearnedCrowd.load(name, device=device, **kwargs)
    except FileNotFoundError as err:
        raise ValueError(
            f"crowd {name!r}: not a rule-based model {sorted(crowds.RULE_BASED)} and {err}"
        ) from None
    except TypeError as err:
        raise ValueError(f"crowd {name!r}: bad keyword arguments {sorted(kwargs)} ({err}).") from None


def check_crowd_compatible(crowd_model: torch.nn.Module, env) -> None:
    """Refuse a crowd that would move the humans of ``env`` wrongly, naming both values.

    Checks the human kinematics of every crowd model, and for a learned crowd the scan settings it
    was trained with (ray count, range, field of view) against the env's.

    Raises:
        CrowdMismatchError: on the first mismatch.
    """
    base = getattr(env, "base_env", env)
    kinematics = getattr(crowd_model, "kinematics", None)
    if kinematics is not None and kinematics != base.human_kinematics:
        raise CrowdMismatchError(
            f"crowd kinematics {kinematics!r} != env human_kinematics {base.human_kinematics!r}: the crowd's actions "
            f"would be read as the wrong commands. Fix: build the crowd with kinematics={base.human_kinematics!r} or "
            f"the env with human_kinematics={kinematics!r}."
        )
    recipe = getattr(crowd_model, "recipe", None)
    if recipe is None:
        return
    if "humans" not in base.scan_groups:
        raise CrowdMismatchError("a learned crowd reads the humans' scans, but the env casts none for them "
                                 f"(scans={list(base.scan_groups)}). Fix: build it with scans=True.")
    trained = recipe["env"]
    fov = trained.get("kwargs", {}).get("human_fov_deg", 110.0)
    env_fov = base.human_fov_deg
    checks = (("n_rays", trained["n_rays"], base.n_rays), ("max_range", float(trained["max_range"]), base.max_range))
    for key, crowd_value, env_value in checks:
        if crowd_value != env_value:
            raise CrowdMismatchError(
                f"crowd {key}={crowd_value!r} (what the learned crowd was trained with) != env {key}={env_value!r}. "
                f"Fix: build the env with {key}={crowd_value!r} or use a crowd trained at {key}={env_value!r}."
            )
    if float(fov) != env_fov:
        raise CrowdMismatchError(
            f"crowd human_fov_deg={fov!r} (what the learned crowd was trained with) != env human_fov_deg={env_fov!r}. "
            f"Fix: build the env with human_fov_deg={fov!r}."
        )


def make_robot_env(scenario: str = "square_cross", crowd: str | torch.nn.Module = "sfm_c", n_humans: int = 4,
                   num_envs: int = 32, *, network: str = "dmca", n_stack: int | None = None, reward: str = "paper",
                   seed: int | None = 0, device: Any = "cpu", crowd_kwargs: Mapping[str, Any] | None = None,
                   kinematic_map: bool | None = None, **env_kwargs):
    """The robot-only env of the paper's robot experiments (Table II).

    Args:
        scenario: ``square_cross``, ``circle_cross``, ``open_room`` or a scenario object.
        crowd: a crowd name (see :func:`resolve_crowd`) or a crowd model.
        n_humans: humans moved by the crowd.
        num_envs: batched envs ``B``.
        network: ``"dmca"`` or ``"drl_vo"`` (decides the scan stack and whether the kinematic map is built).
        n_stack: scans kept in ``("robot", "observation", "scan_stack")`` (default: the network's).
        reward: ``"paper"`` (the env's eq. 1-2) or ``"drl_vo"`` (:class:`~torchrl_crowd.transforms.DRLVOReward`).
        seed: env seed.
        device: env and crowd device.
        crowd_kwargs: keyword arguments of the crowd when it is given by name.
        kinematic_map: build ``("robot", "observation", "kinematic_map")`` (default: for DRL-VO).
        **env_kwargs: any other :class:`~torchrl_crowd.envs.CrowdEnv` argument (``n_rays``, ``dt`` …).

    Returns:
        ``TransformedEnv`` with batch ``[B]`` and the single group ``"robot"`` ``[B, 1]``.

    Raises:
        ValueError: an unknown network / reward / crowd; :class:`CrowdMismatchError` for an incompatible crowd.
    """
    from torchrl.envs import InitTracker, TransformedEnv

    from torchrl_crowd.envs import CrowdEnv
    from torchrl_crowd.transforms import CrowdDriver, ScanStack

    if network not in NETWORK_STACK:
        raise ValueError(f"make_robot_env: unknown network {network!r}; choose one of {sorted(NETWORK_STACK)}.")
    if reward not in ("paper", "drl_vo"):
        raise ValueError(f"make_robot_env: unknown reward {reward!r}; choose 'paper' or 'drl_vo'.")
    if isinstance(n_humans, bool) or not isinstance(n_humans, int) or n_humans < 1:
        raise ValueError(f"make_robot_env: n_humans={n_humans!r}; the crowd needs at least one human to move. Fix: "
                         "n_humans >= 1, or CrowdEnv(robot=True, n_humans=0) for a robot alone.")
    if not isinstance(crowd, str) and crowd_kwargs:
        raise ValueError("make_robot_env: crowd_kwargs only apply to a crowd given by name.")
    crowd_model = resolve_crowd(crowd, device=device, **dict(crowd_kwargs or {})) if isinstance(crowd, str) else crowd
    # a rule-based crowd reads "world", so only the robot casts rays unless the caller says otherwise
    env_kwargs.setdefault("scans", True if getattr(crowd_model, "recipe", None) is not None else ("robot",))
    base = CrowdEnv(scenario=scenario, num_envs=num_envs, n_humans=n_humans, robot=True, device=device, seed=seed,
                    learning_groups=("robot",), **env_kwargs)
    check_crowd_compatible(crowd_model, base)
    env = TransformedEnv(base, CrowdDriver(crowd_model))
    env.append_transform(InitTracker())
    env.append_transform(ScanStack(NETWORK_STACK[network] if n_stack is None else n_stack, group="robot"))
    if kinematic_map if kinematic_map is not None else network == "drl_vo":
        from torchrl_crowd.transforms import KinematicMap

        env.append_transform(KinematicMap(group="robot"))
    if reward == "drl_vo":
        from torchrl_crowd.transforms import DRLVOReward

        env.append_transform(DRLVOReward())
    return env
