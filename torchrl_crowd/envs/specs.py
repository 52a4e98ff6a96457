"""TorchRL specs of :class:`~torchrl_crowd.envs.CrowdEnv` (the key table of ``docs/tensordict.md``)."""
from __future__ import annotations

import torch
from torchrl.data import Bounded, Categorical, Composite, Unbounded

__all__ = ["group_observation_spec", "group_action_spec", "world_spec", "done_spec", "flat_observation_size",
           "INFO_FLOAT_KEYS", "STATE_SIZE", "OBSERVATION_MODES"]

#: per-agent float info entries and their trailing size
INFO_FLOAT_KEYS = {
    "min_separation": 1,
    "reward_goal": 1,
    "reward_collision": 1,
    "reward_progress": 1,
    "reward_discomfort": 1,
    "position": 2,
    "velocity": 2,
    "goal": 2,
    "heading": 1,
}


def _flag(shape, device) -> Categorical:
    return Categorical(2, shape=torch.Size(shape), dtype=torch.bool, device=device)


#: size of the ``state`` observation: d_g, h_g, v_forward, v_left, v_pref, radius
STATE_SIZE = 6

#: values of ``CrowdEnv(observation_mode=...)``
OBSERVATION_MODES = ("nested", "flat")


def flat_observation_size(n_rays: int, scans: bool) -> int:
    """``D`` of a flat observation: the :data:`STATE_SIZE` state entries, then ``n_rays`` ranges if the group scans."""
    return STATE_SIZE + (n_rays if scans else 0)


def group_observation_spec(batch: int, n: int, n_rays: int, max_range: float, scans: bool, device,
                           flat: bool = False) -> Composite:
    """Observation + info spec of one group with ``n`` agents: ``Composite`` of shape ``[batch, n]``.

    ``flat=False``: ``observation`` is ``Composite(state=[batch, n, 6], scan=[batch, n, n_rays])``.
    ``flat=True``: ``observation`` is one ``Unbounded`` ``[batch, n, D]`` tensor, the state then the
    scan (:func:`flat_observation_size`); unbounded because the state part is.
    """
    if flat:
        observation = Unbounded(shape=(batch, n, flat_observation_size(n_rays, scans)), device=device)
    else:
        obs = {"state": Unbounded(shape=(batch, n, STATE_SIZE), device=device)}
        if scans:
            obs["scan"] = Bounded(0.0, max_range, shape=(batch, n, n_rays), device=device)
        observation = Composite(obs, shape=(batch, n), device=device)
    info = {key: Unbounded(shape=(batch, n, size), device=device) for key, size in INFO_FLOAT_KEYS.items()}
    info.update(reached_goal=_flag((batch, n, 1), device), collided=_flag((batch, n, 1), device),
                active=_flag((batch, n, 1), device))
    return Composite(
        observation=observation,
        info=Composite(info, shape=(batch, n), device=device),
        shape=(batch, n),
        device=device,
    )


def group_action_spec(batch: int, n: int, holonomic: bool, device) -> Composite:
    """``Composite(action=Bounded[batch, n, 2])``: unicycle ``(v ∈ [0, 1], ω ∈ [−1, 1])`` or holonomic ``[−1, 1]²``."""
    low = torch.tensor([-1.0 if holonomic else 0.0, -1.0], device=device).expand(batch, n, 2).clone()
    high = torch.ones(batch, n, 2, device=device)
    return Composite(action=Bounded(low, high, shape=(batch, n, 2), device=device), shape=(batch, n), device=device)


def world_spec(batch: int, n_agents: int, n_walls: int, device) -> Composite:
    """The privileged ``"world"`` state: ``Composite`` of shape ``[batch]``."""
    f = lambda *s: Unbounded(shape=(batch, *s), device=device)  # noqa: E731
    return Composite(
        position=f(n_agents, 2), velocity=f(n_agents, 2), heading=f(n_agents), goal=f(n_agents, 2),
        radius=f(n_agents), v_pref=f(n_agents), omega_max=f(n_agents),
        active=_flag((batch, n_agents), device), done=_flag((batch, n_agents), device),
        is_robot=_flag((batch, n_agents), device), walls=f(n_walls, 2, 2), time=f(1), dt=f(1),
        holonomic=_flag((batch, n_agents), device), max_range=f(1), fov_deg=f(n_agents),
        shape=(batch,), device=device,
    )


def done_spec(batch: int, groups: dict[str, int], device) -> Composite:
    """Root and per-group ``done`` / ``terminated`` / ``truncated`` flags."""
    flags = lambda *s: {k: _flag(s, device) for k in ("done", "terminated", "truncated")}  # noqa: E731
    spec = Composite(flags(batch, 1), shape=(batch,), device=device)
    for group, n in groups.items():
        spec[group] = Composite(flags(batch, n, 1), shape=(batch, n), device=device)
    return spec
