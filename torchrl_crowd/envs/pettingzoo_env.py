"""A PettingZoo ``ParallelEnv`` over a single :class:`~torchrl_crowd.envs.CrowdEnv` scene.

For tools of the PettingZoo ecosystem (wrappers, baselines, the API tests, TorchRL's
``PettingZooWrapper``). Agents are named ``"humans_0" … "humans_{H-1}"`` and ``"robot"`` (the
group keys of the env, :attr:`CrowdEnv.group_keys`), so PettingZoo's ``"<group>_<index>"``
convention groups them as ``"humans"`` and ``"robot"``, the groups of ``CrowdEnv``.

Each agent observes the env's ``(G, "observation")`` entry of its row: a dict ``{"scan": [R] m,
"state": [6]}`` with the default ``observation_mode="nested"``, one ``[6 + R]`` array with
``observation_mode="flat"``. It acts with the env's normalised ``(v, ω)`` action ``[2]``. An agent
leaves :attr:`agents` once it is terminated (goal or collision) or truncated (time limit), as
PettingZoo requires; the remaining agents are truncated when the episode ends for the root env
(``learning_groups`` all done). Actions given for agents that have left are ignored (their agent
no longer moves), so a caller may keep sending one action per possible agent.

The adapter converts one step at a time between NumPy dicts and TensorDicts: it is for
compatibility, not speed; train with the batched ``CrowdEnv`` itself.
"""
from __future__ import annotations

import functools

import numpy as np
import torch
from gymnasium import logger, spaces
from pettingzoo import ParallelEnv

from .specs import STATE_SIZE

__all__ = ["CrowdParallelEnv"]

RENDER_MODES = ("rgb_array",)


def _bounds(spec, row: int) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` float32 arrays of agent ``row`` of a ``[1, n, d]`` TorchRL spec (bounded or not)."""
    low = spec.space.low[0, row].detach().cpu().numpy().astype(np.float32)
    high = spec.space.high[0, row].detach().cpu().numpy().astype(np.float32)
    return low, high


def _box(spec, row: int) -> spaces.Box:
    """Gymnasium Box of agent ``row`` of a ``[1, n, d]`` TorchRL spec."""
    low, high = _bounds(spec, row)
    return spaces.Box(low=low, high=high, dtype=np.float32)


class CrowdParallelEnv(ParallelEnv):
    """PettingZoo parallel API over one ``CrowdEnv`` scene (``num_envs=1``).

    Args:
        env: an existing ``CrowdEnv`` with ``num_envs=1``; when ``None`` one is built from
            ``env_kwargs``.
        render_mode: ``None`` or ``"rgb_array"`` (:meth:`render` returns an ``[H, W, 3]`` uint8 frame).
        **env_kwargs: ``CrowdEnv`` arguments (``scenario``, ``n_humans``, ``robot``, ``seed``,
            ``observation_mode`` …); ``num_envs`` must be 1 if given.

    Example:
        >>> from torchrl_crowd.envs import CrowdParallelEnv
        >>> env = CrowdParallelEnv(scenario="circle_cross", n_humans=5, n_rays=90)
        >>> observations, infos = env.reset(seed=0)
        >>> actions = {agent: env.action_space(agent).sample() for agent in env.agents}
        >>> observations, rewards, terminations, truncations, infos = env.step(actions)

        Through TorchRL, with agents that finish at different times:

        >>> from torchrl.envs import PettingZooWrapper
        >>> wrapped = PettingZooWrapper(env, use_mask=True, done_on_any=False)
        >>> wrapped.group_map == env.group_map
        True
    """

    metadata = {"render_modes": list(RENDER_MODES), "name": "torchrl_crowd_v0", "is_parallelizable": True}

    def __init__(self, env=None, render_mode: str | None = None, **env_kwargs):
        from torchrl_crowd.envs import CrowdEnv

        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be None or one of {list(RENDER_MODES)}, got {render_mode!r}")
        if env is None:
            if env_kwargs.setdefault("num_envs", 1) != 1:
                raise ValueError(f"CrowdParallelEnv wraps one scene: num_envs must be 1, got {env_kwargs['num_envs']}")
            env = CrowdEnv(**env_kwargs)
        elif env_kwargs:
            raise ValueError("pass either an env or CrowdEnv keyword arguments, not both")
        if tuple(env.batch_size) != (1,):
            raise ValueError(f"CrowdParallelEnv wraps one scene: the env must have num_envs=1, got batch {list(env.batch_size)}")
        self.env = env
        self.render_mode = render_mode
        self._flat = env.observation_mode == "flat"
        keys = env.group_keys
        # (TensorDict key of the group, row in the group) of every agent name, in world order
        self._slots = {f"{keys['humans']}_{i}": (keys["humans"], i) for i in range(env.n_humans)}
        if env.has_robot:
            self._slots[keys["robot"]] = (keys["robot"], 0)
        self.possible_agents = list(self._slots)
        self.agents: list[str] = []
        self._td = None

    @property
    def group_map(self) -> dict[str, list[str]]:
        """Agent names per group key: what ``PettingZooWrapper`` builds by default from the names."""
        groups: dict[str, list[str]] = {}
        for agent, (group, _) in self._slots.items():
            groups.setdefault(group, []).append(agent)
        return groups

    # -- spaces (cached: PettingZoo requires the same object on every call) -------------------
    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> spaces.Space:
        group, row = self._slot(agent)
        spec = self.env.observation_spec[group, "observation"]
        if not self._flat:
            return spaces.Dict({name: _box(spec[name], row) for name in ("scan", "state") if name in spec.keys()})
        # the flat spec is unbounded as a whole; the Box keeps the scan's [0, max_range] bounds
        low, high = _bounds(spec, row)
        low[STATE_SIZE:], high[STATE_SIZE:] = 0.0, self.env.max_range
        return spaces.Box(low=low, high=high, dtype=np.float32)

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Box:
        group, row = self._slot(agent)
        return _box(self.env.full_action_spec[group, "action"], row)

    def _slot(self, agent: str) -> tuple[str, int]:
        if agent not in self._slots:
            raise KeyError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        return self._slots[agent]

    # -- conversion ----------------------------------------------------------------------------
    def _observations(self, td, agents) -> dict:
        out = {}
        for agent in agents:
            group, row = self._slots[agent]
            observation = td[group, "observation"]
            if self._flat:
                out[agent] = observation[0, row].detach().cpu().numpy().astype(np.float32)
            else:
                out[agent] = {name: value[0, row].detach().cpu().numpy().astype(np.float32)
                              for name, value in observation.items()}
        return out

    def _infos(self, td, agents) -> dict:
        infos = {}
        for agent in agents:
            group, row = self._slots[agent]
            info = td[group, "info"]
            infos[agent] = {
                "reached_goal": bool(info["reached_goal"][0, row, 0]),
                "collided": bool(info["collided"][0, row, 0]),
                "min_separation": float(info["min_separation"][0, row, 0]),
            }
        return infos

    # -- API -----------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Starts a new episode; returns ``(observations, infos)`` for every agent.

        The infos hold the same entries as those of :meth:`step` (``reached_goal``, ``collided``,
        ``min_separation``), so wrappers that size their info specs at reset see all of them.
        """
        if seed is not None:
            self.env.set_seed(int(seed))
        self._td = self.env.reset()
        self.agents = list(self.possible_agents)
        return self._observations(self._td, self.agents), self._infos(self._td, self.agents)

    def step(self, actions: dict):
        """Applies one action per live agent; live agents without an action stand still.

        Actions of agents that have already left :attr:`agents` (finished earlier in the episode)
        are ignored; a name that is not one of :attr:`possible_agents` raises ``KeyError``.

        Returns:
            ``(observations, rewards, terminations, truncations, infos)`` dicts over the agents
            that were live before this step.
        """
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        unknown = sorted(set(actions) - set(self.possible_agents))
        if unknown:
            raise KeyError(f"actions for unknown agents {unknown}; agents are {self.possible_agents}")
        live = self.agents
        td = self._td.clone()
        for group in self.env.group_keys.values():
            spec = self.env.full_action_spec[group, "action"]
            td.set((group, "action"), torch.zeros(spec.shape, dtype=spec.dtype, device=self.env.device))
        for agent in live:
            if agent not in actions:
                continue
            group, row = self._slots[agent]
            value = torch.as_tensor(np.asarray(actions[agent], dtype=np.float32), device=self.env.device)
            if value.shape != (2,):
                raise ValueError(f"action of {agent} must have shape (2,), got {tuple(value.shape)}")
            td[group, "action"][0, row] = value
        td = self.env.step(td)
        nxt = td["next"]
        episode_over = bool(nxt["done"].all())
        observations = self._observations(nxt, live)
        infos = self._infos(nxt, live)
        rewards, terminations, truncations = {}, {}, {}
        for agent in live:
            group, row = self._slots[agent]
            rewards[agent] = float(nxt[group, "reward"][0, row, 0])
            terminations[agent] = bool(nxt[group, "terminated"][0, row, 0])
            truncations[agent] = bool(nxt[group, "truncated"][0, row, 0]) or (episode_over and not terminations[agent])
        self.agents = [agent for agent in live if not (terminations[agent] or truncations[agent])]
        self._td = _step_mdp(self.env, td)
        return observations, rewards, terminations, truncations, infos

    def render(self):
        """With ``render_mode="rgb_array"``: the current scene as an ``[H, W, 3]`` uint8 array
        (:meth:`CrowdEnv.render`); with ``render_mode=None``: a warning and ``None``."""
        if self.render_mode is None:
            logger.warn("render() called without a render mode: build CrowdParallelEnv(..., render_mode='rgb_array')")
            return None
        if self._td is None:
            raise RuntimeError("call reset() before render()")
        return self.env.render(mode="rgb_array")

    def close(self):
        self.env.close()


def _step_mdp(env, td):
    from torchrl.envs.utils import step_mdp

    return step_mdp(td, reward_keys=env.reward_keys, done_keys=env.done_keys, action_keys=env.action_keys)
