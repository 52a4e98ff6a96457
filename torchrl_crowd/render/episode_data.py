"""One episode of a rollout TensorDict, as NumPy arrays ready to draw.

Renders read only the privileged ``("world", …)`` state (docs/tensordict.md) plus, for scan rays,
``(G, "observation", "scan")``. A rollout from ``env.rollout`` holds at step ``t`` the state
*before* action ``t`` at the root and the state after it under ``"next"``; the trajectory of an
episode is therefore the ``T`` root states followed by the last ``"next"`` state (``T + 1``
poses).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

__all__ = ["EpisodeData", "episode_data", "scan_rays"]

_WORLD_KEYS = ("position", "goal", "radius", "walls", "active", "is_robot")


@dataclass
class EpisodeData:
    """The drawable content of one episode (``P = T + 1`` poses when ``"next"`` is present).

    Attributes:
        position: ``[P, A, 2]`` agent centres, metres.
        heading: ``[P, A]`` headings (rad), or ``None`` when the rollout lacks them.
        goal: ``[P, A, 2]`` goals, metres.
        radius: ``[A]`` disc radii, metres.
        walls: ``[W, 2, 2]`` wall segments, metres.
        active: ``[P, A]`` bool, agent present in the scene.
        is_robot: ``[A]`` bool.
        present: ``[A]`` bool, the agent is active at some pose (padding slots are not).
        collided: ``[P, A]`` bool, collision event at that pose, or ``None``.
        dt: step length (s).
    """

    position: np.ndarray
    heading: np.ndarray | None
    goal: np.ndarray
    radius: np.ndarray
    walls: np.ndarray
    active: np.ndarray
    is_robot: np.ndarray
    present: np.ndarray
    collided: np.ndarray | None
    dt: float

    @property
    def n_poses(self) -> int:
        return self.position.shape[0]

    @property
    def n_agents(self) -> int:
        return self.position.shape[1]

    def last_active_pose(self) -> np.ndarray:
        """``[A]`` int: index of the last pose at which each agent is still in the scene.

        With ``on_done="leave"`` an agent leaves when it finishes; the pose where it finished is
        the first inactive one, so it is kept (drawn) too.
        """
        n_poses = self.n_poses
        last_seen = n_poses - 1 - np.argmax(self.active[::-1], axis=0)  # [A] last active pose
        left_early = self.present & (last_seen < n_poses - 1)
        return np.where(left_early, last_seen + 1, n_poses - 1)


def _to_numpy(tensor: torch.Tensor) -> np.ndarray:
    return tensor.detach().to("cpu").numpy()


def _select_env(rollout, env_index: int):
    """``[B, T]`` or ``[T]`` rollout → the ``[T]`` rollout of env ``env_index``."""
    if rollout.batch_dims == 2:
        n_envs = rollout.batch_size[0]
        if not -n_envs <= env_index < n_envs:
            raise IndexError(f"env_index={env_index} is out of range for a rollout of {n_envs} envs")
        return rollout[env_index]
    if rollout.batch_dims == 1:
        if env_index not in (0, -1):
            raise IndexError(f"env_index={env_index} given, but the rollout has a single env (batch {list(rollout.batch_size)})")
        return rollout
    raise ValueError(
        f"expected a rollout TensorDict with batch [B, T] or [T], got batch {list(rollout.batch_size)}; "
        "pass the output of env.rollout(...) or a collector batch reshaped to [B, T]"
    )


def episode_data(rollout, env_index: int = 0) -> EpisodeData:
    """Extracts one episode from a rollout.

    Args:
        rollout: TensorDict with batch ``[B, T]`` or ``[T]`` holding the ``("world", …)`` keys
            (``position``, ``goal``, ``radius``, ``walls``, ``active``, ``is_robot``; ``heading``
            optional) at the root and, optionally, under ``"next"``.
        env_index: which env of a ``[B, T]`` rollout.

    Returns:
        EpisodeData: NumPy arrays of that episode.

    Raises:
        KeyError: when a required world key is missing.
        ValueError: when the rollout shape is not ``[B, T]`` / ``[T]`` or positions are not finite.
    """
    episode = _select_env(rollout, env_index)
    missing = [key for key in _WORLD_KEYS if ("world", key) not in episode.keys(include_nested=True)]
    if missing:
        raise KeyError(
            f"rollout lacks the world keys {missing}; renders need ('world', …) {list(_WORLD_KEYS)} "
            "(see docs/tensordict.md), as produced by CrowdEnv"
        )
    world = episode["world"]
    has_next = ("next", "world", "position") in episode.keys(include_nested=True)

    def poses(key: str) -> torch.Tensor:
        value = world[key]
        if has_next:
            value = torch.cat((value, episode["next", "world", key][-1:]), dim=0)
        return value

    position = _to_numpy(poses("position")).astype(np.float64)
    if position.ndim != 3 or position.shape[-1] != 2:
        raise ValueError(f"('world', 'position') must be [T, A, 2] per env, got {list(position.shape)}")
    if not np.isfinite(position).all():
        raise ValueError("('world', 'position') holds NaN/inf values; the rollout is corrupt")
    heading = _to_numpy(poses("heading")).astype(np.float64) if "heading" in world.keys() else None
    collided_poses = None
    is_robot = _to_numpy(world["is_robot"][0]).astype(bool)
    # the groups' agents in the world tensors: humans first, the robot last
    columns = {"humans": np.nonzero(~is_robot)[0], "robot": np.nonzero(is_robot)[0]}
    event_keys = {group: ("next", group, "info", "collided") for group in columns}
    event_keys = {group: key for group, key in event_keys.items() if key in episode.keys(include_nested=True)}
    if event_keys:
        # a collision during step t is seen at pose t + 1; a robot env's rollout may hold the robot's flags only
        collided_poses = np.zeros(position.shape[:2], dtype=bool)
        for group, key in event_keys.items():
            events = _to_numpy(episode[key][..., 0]).astype(bool)                         # [T, agents of the group]
            if events.shape[1] == len(columns[group]):
                collided_poses[1 : events.shape[0] + 1, columns[group]] = events
    active = _to_numpy(poses("active")).astype(bool)
    dt_key = ("world", "dt")
    dt = float(episode[dt_key][0].reshape(-1)[0]) if dt_key in episode.keys(include_nested=True) else 0.1
    return EpisodeData(
        position=position,
        heading=heading,
        goal=_to_numpy(poses("goal")).astype(np.float64),
        radius=_to_numpy(world["radius"][0]).astype(np.float64),
        walls=_to_numpy(world["walls"][0]).astype(np.float64).reshape(-1, 2, 2),
        active=active,
        is_robot=is_robot,
        present=active.any(axis=0),
        collided=collided_poses,
        dt=dt,
    )


def scan_rays(
    rollout, agent: int, step: int = 0, env_index: int = 0, human_fov_deg: float = 110.0
) -> tuple[np.ndarray, np.ndarray]:
    """Directions and ranges of one agent's scan at one step.

    The agent is a ``("world", …)`` index (humans ``0 … H−1``, the robot ``H``). Ray angles follow
    docs/tensordict.md: 360° FOV → ray ``i`` at ``heading − π + 2π·i/n``; narrower FOV →
    ``heading − fov/2 + fov·i/(n−1)`` with ``fov = human_fov_deg`` for humans.

    Args:
        rollout: ``[B, T]`` or ``[T]`` rollout with ``(G, "observation", "scan")``.
        agent: world index of the agent.
        step: time index ``t`` (the scan observed before action ``t``).
        env_index: env of a ``[B, T]`` rollout.
        human_fov_deg: the humans' field of view the env was built with (degrees).

    Returns:
        ``(angles [n_rays] rad, world frame; ranges [n_rays] m)``.
    """
    episode = _select_env(rollout, env_index)
    is_robot = _to_numpy(episode["world", "is_robot"][0]).astype(bool)
    n_agents = is_robot.shape[0]
    if not 0 <= agent < n_agents:
        raise IndexError(f"scan_agent={agent} is out of range for {n_agents} agents (humans 0..H-1, robot H)")
    n_humans = int((~is_robot).sum())
    group, row = ("robot", agent - n_humans) if is_robot[agent] else ("humans", agent)
    key = (group, "observation", "scan")
    if key not in episode.keys(include_nested=True):
        raise KeyError(f"rollout has no {key}; build the env with scans=True to draw scan rays")
    n_steps = episode.batch_size[0]
    if not -n_steps <= step < n_steps:
        raise IndexError(f"scan step {step} is out of range for a rollout of {n_steps} steps")
    ranges = _to_numpy(episode[key][step, row]).astype(np.float64)
    heading = float(episode["world", "heading"][step, agent])
    n_rays = ranges.shape[0]
    if is_robot[agent]:
        angles = heading - math.pi + 2.0 * math.pi * np.arange(n_rays) / n_rays
    else:
        fov = math.radians(human_fov_deg)
        offsets = np.linspace(-fov / 2, fov / 2, n_rays) if n_rays > 1 else np.zeros(1)
        angles = heading + offsets
    return angles, ranges
