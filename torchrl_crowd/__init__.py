"""torchrl_crowd: batched crowd-navigation environments and diversity-aware crowd models on TorchRL.

Importing the package is cheap (torch is imported by the submodules that need it), so the
``torchrl-crowd`` command line starts fast. :func:`make_env` builds either env. The robot-only
env is registered with gymnasium as ``torchrl_crowd/RobotNav-v0``
(:class:`~torchrl_crowd.envs.gym_env.RobotNavEnv`) by ``import torchrl_crowd`` when gymnasium is
already imported, and by any import of :mod:`torchrl_crowd.envs` whatever the order.

Example:
    >>> import torchrl_crowd
    >>> env = torchrl_crowd.make_env("circle_cross", num_envs=4, n_humans=5, n_rays=32, seed=0)
    >>> env.rollout(3)["humans", "observation", "scan"].shape
    torch.Size([4, 3, 5, 32])
    >>> robot_env = torchrl_crowd.make_env("square_cross", num_envs=2, crowd="sfm_c", n_rays=32)
    >>> robot_env.action_keys
    [('robot', 'action')]
"""
from __future__ import annotations

import sys
from typing import Any

__version__ = "0.1.0"

__all__ = ["__version__", "make_env", "GYMNASIUM_ID"]

#: gymnasium id of the robot-only env (:class:`torchrl_crowd.envs.gym_env.RobotNavEnv`)
GYMNASIUM_ID = "torchrl_crowd/RobotNav-v0"


def make_env(scenario: str = "circle_cross", num_envs: int = 1, *, crowd: Any = None, device: Any = "cpu",
             seed: int | None = 0, **kwargs):
    """A TorchRL env of this package, by scenario name (VMAS's ``make_env`` is the model).

    Args:
        scenario: ``"circle_cross"``, ``"square_cross"``, ``"open_room"`` or a scenario object.
        num_envs: batch size ``B``.
        crowd: ``None`` gives the multi-agent :class:`~torchrl_crowd.envs.CrowdEnv`, every human an
            agent of group ``"humans"`` ``[B, H]`` (``robot=True`` adds the robot). A crowd model —
            a name (``"sfm_c"``, ``"orca"``, a zoo crowd such as ``"proposed_3c/square_cross"``, a
            checkpoint path) or a model object — gives the robot-only env of
            :func:`~torchrl_crowd.robots.make_robot_env`: the crowd moves the humans, the single
            group ``"robot"`` ``[B, 1]`` learns.
        device: torch device of every tensor.
        seed: env seed (``None``: random).
        **kwargs: the other arguments of :class:`~torchrl_crowd.envs.CrowdEnv` (``n_humans``,
            ``robot``, ``n_rays``, ``compile_raycast`` …) or, with ``crowd``, of
            :func:`~torchrl_crowd.robots.make_robot_env` (``n_humans``, ``network``, ``reward`` …).

    Returns:
        A :class:`~torchrl_crowd.envs.CrowdEnv`, or with ``crowd`` a ``TransformedEnv`` around one.

    Raises:
        ValueError: an unknown scenario, crowd or argument value (the message names it).
    """
    if crowd is None:
        from torchrl_crowd.envs import CrowdEnv

        return CrowdEnv(scenario=scenario, num_envs=num_envs, device=device, seed=seed, **kwargs)
    from torchrl_crowd.robots import make_robot_env

    return make_robot_env(scenario, crowd, num_envs=num_envs, device=device, seed=seed, **kwargs)


def _register_gymnasium() -> None:
    """Register :data:`GYMNASIUM_ID` (its entry point is a string: nothing of this package is imported)."""
    import gymnasium

    if GYMNASIUM_ID not in gymnasium.registry:
        gymnasium.register(id=GYMNASIUM_ID, entry_point="torchrl_crowd.envs.gym_env:RobotNavEnv")


# importing gymnasium costs ~0.6 s without torch loaded, 7x `torchrl-crowd --help`: here, register only when it
# is loaded already (torchrl_crowd.envs, which imports torch, registers it in any case)
if "gymnasium" in sys.modules:
    _register_gymnasium()
