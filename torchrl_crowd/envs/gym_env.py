"""The robot-only env as a `gymnasium <https://gymnasium.farama.org>`_ env: ``torchrl_crowd/RobotNav-v0``.

One robot among a crowd moved by a crowd model (rule-based by name, a zoo crowd or a checkpoint),
the env of the robot experiments (:func:`~torchrl_crowd.robots.make_robot_env`) with a batch of
one, behind gymnasium's single-agent API:

* observation: a ``Dict`` of the robot's observations, numpy ``float32`` — ``"scan"``
  ``(n_rays,)`` ranges in metres (``[0, max_range]``), ``"scan_stack"`` ``(n_stack, n_rays)`` the
  last scans (oldest first), ``"state"`` ``(6,)`` (goal and velocity in the robot's frame, see
  docs/tensordict.md), plus ``"kinematic_map"`` for ``network="drl_vo"``;
* action: ``Box(2,)`` normalised unicycle command ``(v / v_pref ∈ [0, 1], ω / ω_max ∈ [−1, 1])``;
* reward: the robot's reward (eq. 1-2 of the paper, or DRL-VO's with ``reward="drl_vo"``);
* ``terminated``: the robot reached its goal or collided; ``truncated``: the time limit;
* ``info``: ``reached_goal``, ``collided``, ``min_separation`` (m) and ``time`` (s).

The id is registered on import of this module, and on ``import torchrl_crowd`` once gymnasium
is imported (the package itself stays cheap to import)::

    import gymnasium
    import torchrl_crowd  # registers torchrl_crowd/RobotNav-v0

    env = gymnasium.make("torchrl_crowd/RobotNav-v0", crowd="sfm_c")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

For batched training stay with TorchRL (:func:`~torchrl_crowd.robots.make_robot_env`): this
wrapper steps one scene at a time.
"""
from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from torchrl.envs.utils import step_mdp

from torchrl_crowd import GYMNASIUM_ID, _register_gymnasium

__all__ = ["RobotNavEnv", "ENV_ID", "register_envs"]

#: the gymnasium id of :class:`RobotNavEnv`
ENV_ID = GYMNASIUM_ID

_INFO_KEYS = ("reached_goal", "collided", "min_separation")


def _box(spec, low: float | None = None, high: float | None = None) -> spaces.Box:
    """A float32 ``Box`` for one robot entry of a TorchRL spec of shape ``[1, 1, *shape]``."""
    shape = tuple(spec.shape[2:])
    bounded = hasattr(spec, "space") and hasattr(spec.space, "low")
    lo = spec.space.low.reshape(shape).cpu().numpy() if bounded else np.full(shape, -np.inf)
    hi = spec.space.high.reshape(shape).cpu().numpy() if bounded else np.full(shape, np.inf)
    if low is not None:
        lo = np.maximum(lo, low)
    if high is not None:
        hi = np.minimum(hi, high)
    return spaces.Box(lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32)


class RobotNavEnv(gymnasium.Env):
    """One robot navigating among a crowd (``torchrl_crowd/RobotNav-v0``); see the module docstring.

    Args:
        scenario: ``"square_cross"``, ``"circle_cross"``, ``"open_room"`` (or a scenario object).
        crowd: what moves the humans: ``"sfm_c"``, ``"sfm_a"``, ``"orca"``, ``"pt_orca"``,
            ``"constant_velocity"``, a zoo crowd (``"proposed_3c/square_cross"``) or a checkpoint path.
        n_humans: humans in the scene.
        network: ``"dmca"`` (3 stacked scans) or ``"drl_vo"`` (10 scans and the kinematic map).
        reward: ``"paper"`` or ``"drl_vo"``.
        render_mode: ``None`` or ``"rgb_array"`` (``render()`` returns an ``[H, W, 3]`` uint8 frame).
        device: torch device of the simulation.
        **env_kwargs: any other :func:`~torchrl_crowd.robots.make_robot_env` /
            :class:`~torchrl_crowd.envs.CrowdEnv` argument (``n_rays``, ``max_range``, ``dt``,
            ``time_limit``, ``crowd_kwargs`` …).

    Raises:
        ValueError: an unknown ``render_mode``, crowd, network or reward (the message lists the choices).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario: str = "square_cross", crowd: str = "sfm_c", n_humans: int = 4, *,
                 network: str = "dmca", reward: str = "paper", render_mode: str | None = None,
                 device: Any = "cpu", **env_kwargs):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r}: choose None or 'rgb_array'.")
        if "num_envs" in env_kwargs:
            raise ValueError("num_envs: the gymnasium env steps one scene; for a batch use "
                             "torchrl_crowd.robots.make_robot_env(num_envs=B).")
        from torchrl_crowd.robots import make_robot_env

        self.render_mode = render_mode
        self._env = make_robot_env(scenario, crowd, n_humans, num_envs=1, network=network, reward=reward,
                                   seed=None, device=device, **env_kwargs)
        base = self._env.base_env
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / base.dt))}
        observation_spec = self._env.observation_spec["robot", "observation"]
        self._observation_keys = sorted(observation_spec.keys())
        self.observation_space = spaces.Dict({
            key: _box(observation_spec[key], low=0.0 if key.startswith("scan") else None,
                      high=base.max_range if key.startswith("scan") else None)
            for key in self._observation_keys
        })
        self.action_space = _box(self._env.full_action_spec["robot", "action"])
        self._td = None

    def _observation(self, td) -> dict[str, np.ndarray]:
        observation = td["robot", "observation"]
        return {key: observation[key][0, 0].detach().cpu().numpy().astype(np.float32, copy=False)
                for key in self._observation_keys}

    def _info(self, td) -> dict[str, Any]:
        info = td["robot", "info"]
        out = {key: info[key][0, 0].item() if info[key][0, 0].numel() == 1 else info[key][0, 0].cpu().numpy()
               for key in _INFO_KEYS if key in info.keys()}
        out["time"] = float(td["world", "time"].reshape(-1)[0])
        return out

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode; ``seed`` reseeds the simulation (same seed, same episode)."""
        super().reset(seed=seed)
        if seed is not None:
            self._env.set_seed(int(seed))
        self._td = self._env.reset()
        return self._observation(self._td), self._info(self._td)

    def step(self, action):
        """Apply one normalised ``(v, ω)`` command; returns ``(obs, reward, terminated, truncated, info)``.

        Raises:
            RuntimeError: ``step`` before ``reset``.
            ValueError: an action of the wrong shape or with NaN/inf (the env clips finite
                out-of-bounds actions to the action space).
        """
        if self._td is None:
            raise RuntimeError("step() before reset(): call env.reset() first.")
        action = np.asarray(action, dtype=np.float32)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action: expected shape {self.action_space.shape}, got {action.shape}.")
        self._td.set(("robot", "action"), torch.as_tensor(action, device=self._env.device).reshape(1, 1, -1))
        stepped = self._env.step(self._td)
        nxt = stepped["next"]
        reward = float(nxt["robot", "reward"].reshape(-1)[0])
        terminated = bool(nxt["terminated"].reshape(-1)[0])
        truncated = bool(nxt["truncated"].reshape(-1)[0]) and not terminated
        self._td = step_mdp(stepped, reward_keys=self._env.reward_keys, done_keys=self._env.done_keys,
                            action_keys=self._env.action_keys)
        return self._observation(nxt), reward, terminated, truncated, self._info(nxt)

    def render(self):
        """An ``[H, W, 3]`` uint8 top-down frame with ``render_mode="rgb_array"``, else ``None``."""
        if self.render_mode != "rgb_array":
            return None
        return self._env.base_env.render(mode="rgb_array")

    def close(self):
        self._env.close()


def register_envs() -> None:
    """Register :data:`ENV_ID` with gymnasium (idempotent; importing this module calls it)."""
    _register_gymnasium()


register_envs()
