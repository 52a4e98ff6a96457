"""MotionFeature: what an onlooker sees of each agent's walk, as a small per-step vector.

The paper's discriminator q(z | s) reads the trajectory feature f_β(τ), which L_ce trains together
with it: the codes can then be told apart by features a path does not show (the encoder reads the
agent's own velocity history, so tiny z-dependent jitter is enough), and r_aux saturates at no
behavioural cost. A discriminator reading *this* vector instead can only be satisfied by codes that
differ in where the agent walks (DIAYN's x-y prior, adapted to goal-directed walking): the signed
offset from the start→goal line, progress, speed, and where the nearest neighbour is relative to the
agent. ``model.discriminator_input: motion`` of a recipe selects it (docs/training.md, ablation).

Frame: the *route frame* of an agent is fixed at its episode start — x along the start→goal line,
y to its left — so "walks left of the straight line" is one sign whatever the room or direction.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from torchrl_crowd.transforms._reset_mask import group_reset_mask

__all__ = ["MotionFeature", "MOTION_FEATURES", "motion_features"]

#: names of the entries of ``(G, "motion")``, in order
MOTION_FEATURES = (
    "lateral_offset_m",      # signed distance from the start→goal line, left positive (m)
    "progress",              # projection on the line / its length (0 at start, 1 at the goal)
    "speed_along",           # velocity along the line / v_pref
    "speed_lateral",         # velocity to the left of the line / v_pref
    "neighbour_forward",     # nearest other agent, forward of the agent's velocity direction / range
    "neighbour_left",        # same, to its left / range
    "neighbour_clearance",   # surface-to-surface distance to it / range (1 when none in range)
    "neighbour_present",     # 1 when another agent is within range
)


def motion_features(position: torch.Tensor, velocity: torch.Tensor, origin: torch.Tensor, goal: torch.Tensor,
                    v_pref: torch.Tensor, others: torch.Tensor, others_radius: torch.Tensor,
                    others_valid: torch.Tensor, radius: torch.Tensor, neighbour_range: float) -> torch.Tensor:
    """The motion vector of every agent ``[..., n, 8]`` (entries: :data:`MOTION_FEATURES`).

    Args:
        position, velocity: the agents' ``[..., n, 2]`` (m, m/s).
        origin: where their episode started ``[..., n, 2]``; goal ``[..., n, 2]``.
        v_pref: preferred speeds ``[..., n]`` (m/s, > 0).
        others: positions of every agent of the env ``[..., A, 2]``; ``others_radius`` ``[..., A]``.
        others_valid: ``[..., n, A]`` bool, true where agent ``a`` counts as a neighbour of agent
            ``i`` (present, and not ``i`` itself).
        radius: the agents' radii ``[..., n]``.
        neighbour_range: neighbours beyond this centre distance (m) are ignored.
    """
    route = goal - origin
    length = torch.linalg.vector_norm(route, dim=-1, keepdim=True)
    along = route / length.clamp_min(1e-6)                       # [..., n, 2]
    left = torch.stack((-along[..., 1], along[..., 0]), dim=-1)
    rel = position - origin
    lateral = (rel * left).sum(-1)
    progress = (rel * along).sum(-1) / length.squeeze(-1).clamp_min(1e-6)
    v_scale = v_pref.clamp_min(1e-6)
    speed_along = (velocity * along).sum(-1) / v_scale
    speed_lateral = (velocity * left).sum(-1) / v_scale

    # nearest neighbour in the agent's own walking frame (its velocity, or its route when standing)
    speed = torch.linalg.vector_norm(velocity, dim=-1, keepdim=True)
    forward = torch.where(speed > 1e-3, velocity / speed.clamp_min(1e-6), along)
    forward_left = torch.stack((-forward[..., 1], forward[..., 0]), dim=-1)
    offset = others.unsqueeze(-3) - position.unsqueeze(-2)     # [..., n, A, 2]
    centre = torch.linalg.vector_norm(offset, dim=-1)            # [..., n, A]
    valid = others_valid & (centre <= neighbour_range)
    masked = torch.where(valid, centre, torch.full_like(centre, float("inf")))
    nearest = masked.argmin(-1, keepdim=True)                    # [..., n, 1]
    present = valid.any(-1)
    near_offset = offset.gather(-2, nearest.unsqueeze(-1).expand(*nearest.shape, 2)).squeeze(-2)
    near_centre = centre.gather(-1, nearest).squeeze(-1)
    near_radius = others_radius.unsqueeze(-2).expand_as(centre).gather(-1, nearest).squeeze(-1)
    clearance = (near_centre - near_radius - radius).clamp_min(0.0) / neighbour_range
    zero = torch.zeros_like(lateral)
    n_forward = torch.where(present, (near_offset * forward).sum(-1) / neighbour_range, zero)
    n_left = torch.where(present, (near_offset * forward_left).sum(-1) / neighbour_range, zero)
    clearance = torch.where(present, clearance.clamp(max=1.0), torch.ones_like(lateral))
    return torch.stack((lateral, progress, speed_along, speed_lateral, n_forward, n_left, clearance,
                        present.to(lateral.dtype)), dim=-1)


class MotionFeature(Transform):
    """Writes ``(G, "motion")`` ``[B, n, 8]`` (:data:`MOTION_FEATURES`) at every reset and step.

    Reads the env's ``(G, "info")`` (``position``, ``velocity``, ``goal``), ``(G, "observation",
    "state")`` (v_pref at index 4, radius at 5) and ``"world"`` (every agent's position, radius,
    ``active``); carries each agent's episode start at ``(G, "motion_origin")`` ``[B, n, 2]``,
    refreshed for the envs that reset (partial resets keep the others').

    Args:
        group: agent group (its agents must be a contiguous block of ``"world"`` starting at
            ``offset``: humans are agents ``0..H-1`` of :class:`~torchrl_crowd.envs.CrowdEnv`).
        offset: index of the group's first agent in ``"world"``.
        neighbour_range: neighbours farther than this (m, centre to centre) are ignored.
    """

    def __init__(self, group: str = "humans", offset: int = 0, neighbour_range: float = 3.0) -> None:
        if not neighbour_range > 0:
            raise ValueError(f"MotionFeature: neighbour_range must be > 0 (m), got {neighbour_range}.")
        if int(offset) != offset or offset < 0:
            raise ValueError(f"MotionFeature: offset must be a non-negative integer, got {offset!r}.")
        self.group = group
        self.offset = int(offset)
        self.neighbour_range = float(neighbour_range)
        self.motion_key = (group, "motion")
        self.origin_key = (group, "motion_origin")
        super().__init__(in_keys=[], out_keys=[self.motion_key, self.origin_key])

    def _write(self, tensordict: TensorDictBase, origin: torch.Tensor) -> TensorDictBase:
        G = self.group
        info = tensordict.get((G, "info"))
        state = tensordict.get((G, "observation", "state"))
        world = tensordict.get("world")
        position = info.get("position")
        n = position.shape[-2]
        everyone = world.get("position")
        n_all = everyone.shape[-2]
        own = torch.arange(n, device=position.device) + self.offset
        not_self = own.unsqueeze(-1) != torch.arange(n_all, device=position.device)    # [n, A]
        present = world.get("active").to(torch.bool) & ~world.get("done").to(torch.bool)  # [B, A]
        valid = not_self & present.unsqueeze(-2)
        tensordict.set(self.origin_key, origin)
        tensordict.set(self.motion_key, motion_features(
            position, info.get("velocity"), origin, info.get("goal"), state[..., 4], everyone, world.get("radius"),
            valid, state[..., 5], self.neighbour_range))
        return tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        position = tensordict_reset.get((self.group, "info", "position"))
        previous = None if tensordict is None else tensordict.get(self.origin_key, None)
        origin = position.clone()
        if previous is not None:
            resetting = group_reset_mask(tensordict, self.group, position.shape[:-1], position.device).unsqueeze(-1)
            origin = torch.where(resetting, origin, previous.to(position.device))
        return self._write(tensordict_reset, origin)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        origin = tensordict.get(self.origin_key, None)
        if origin is None:
            raise KeyError(f"MotionFeature: {self.origin_key} missing from the step input; reset the env through "
                           "the TransformedEnv that holds this transform.")
        return self._write(next_tensordict, origin)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        agent_shape = observation_spec[self.group].shape
        device = observation_spec.device
        observation_spec[self.motion_key] = Unbounded(shape=(*agent_shape, len(MOTION_FEATURES)), device=device)
        observation_spec[self.origin_key] = Unbounded(shape=(*agent_shape, 2), device=device)
        return observation_spec

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError("MotionFeature is an env transform: append it to a TransformedEnv, it has no offline form.")
