"""Trajectory metrics comparing simulated pedestrians with real ones (plain tensor functions).

Conventions shared by every function here:

* positions are metres, time runs along the dimension just before the agent dimension:
  ``[..., T, A, 2]``; any leading batch dimensions (episodes, samples) are kept;
* ``valid [..., T, A]`` says which entries count (a real person inside its episode, a simulated
  one before its real arrival); ``None`` means all;
* a quantity that has no valid data (an agent never valid, a pair never together) is ``NaN`` in
  the output, so that callers drop it with ``~isnan`` instead of averaging a made-up value.

Winding-angle sign: :func:`winding_angle` accumulates the change of the bearing
``θ_ij = atan2(p_i − p_j)`` of agent ``i`` seen from agent ``j``. ``λ_ij > 0`` means the pair
turned **counter-clockwise** around each other. In a head-on encounter this happens when each
pedestrian keeps to its **right** (they pass left shoulder to left shoulder); ``λ_ij < 0`` means
both kept to their left. A complete pass turns the pair by half a turn, ``|λ| ≈ π``;
``λ_ij = λ_ji``.
"""
from __future__ import annotations

import math

import torch

from torchrl_crowd.sim.geometry import linear_closest_approach, wrap_angle

__all__ = [
    "last_valid_step",
    "displacement_errors",
    "ade_fde_k",
    "pairwise_distances",
    "count_collisions",
    "min_separation",
    "walking_speed",
    "goal_heading_error",
    "winding_angle",
    "pairwise_winding_angles",
    "wasserstein_1d",
    "histogram_intersection",
]


def _check_positions(name: str, positions: torch.Tensor, min_dim: int) -> None:
    if not isinstance(positions, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(positions).__name__}")
    if positions.dim() < min_dim or positions.shape[-1] != 2:
        raise ValueError(f"{name} must be [..., T, A, 2] (at least {min_dim} dims, last = 2), got {list(positions.shape)}")


def _resolve_valid(valid: torch.Tensor | None, shape: torch.Size, device, name: str = "valid") -> torch.Tensor:
    if valid is None:
        return torch.ones(shape, dtype=torch.bool, device=device)
    if valid.dtype != torch.bool:
        raise ValueError(f"{name} must be a bool tensor, got {valid.dtype}")
    try:
        return valid.to(device).expand(shape)
    except RuntimeError:
        raise ValueError(f"{name} of shape {list(valid.shape)} does not broadcast to {list(shape)}") from None


def _check_finite_where_valid(name: str, positions: torch.Tensor, valid: torch.Tensor) -> None:
    bad = ~torch.isfinite(positions).all(-1) & valid
    if bool(bad.any()):
        raise ValueError(f"{name} has NaN/inf at {int(bad.sum())} valid entries; mark them invalid or fix the data")


def last_valid_step(valid: torch.Tensor) -> torch.Tensor:
    """Index of each agent's last valid step: ``valid [..., T, A]`` bool → ``[..., A]`` long, ``-1`` where none."""
    steps = torch.arange(valid.shape[-2], device=valid.device).view(-1, 1)
    return torch.where(valid, steps, torch.full_like(steps, -1)).amax(-2)


def displacement_errors(pred: torch.Tensor, real: torch.Tensor, valid: torch.Tensor | None = None
                        ) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-sample average and final displacement errors.

    Args:
        pred: ``[..., K, T, A, 2]`` simulated positions (m), ``K`` samples.
        real: ``[..., T, A, 2]`` real positions (m).
        valid: ``[..., T, A]`` bool, the steps that count for each agent; the *final* step of an
            agent is its last valid step. ``None``: all.

    Returns:
        ``(ade [..., K, A], fde [..., K, A])`` in metres; ``NaN`` for agents without valid steps.

    Raises:
        ValueError: on mismatched shapes or NaN/inf at valid entries.
    """
    _check_positions("pred", pred, 4)
    _check_positions("real", real, 3)
    if pred.shape[-3:] != real.shape[-3:] or pred.shape[:-4] != real.shape[:-3]:
        raise ValueError(f"pred {list(pred.shape)} must be real {list(real.shape)} with a sample dim K inserted before T")
    valid = _resolve_valid(valid, real.shape[:-1], real.device)
    _check_finite_where_valid("real", real, valid)
    _check_finite_where_valid("pred", pred, valid.unsqueeze(-3).expand(pred.shape[:-1]))
    error = torch.linalg.vector_norm(pred - real.unsqueeze(-4), dim=-1)  # [..., K, T, A]
    error = torch.where(valid.unsqueeze(-3), error, torch.zeros_like(error))
    count = valid.sum(-2)  # [..., A]
    ade = error.sum(-2) / count.unsqueeze(-2).clamp(min=1)
    last = last_valid_step(valid)  # [..., A]
    last_index = last.clamp(min=0).unsqueeze(-2).unsqueeze(-2).expand(*error.shape[:-2], 1, error.shape[-1])
    fde = error.gather(-2, last_index).squeeze(-2)
    none = (count == 0).unsqueeze(-2)
    nan = torch.full_like(ade, math.nan)
    return torch.where(none, nan, ade), torch.where(none, nan, fde)


def ade_fde_k(pred: torch.Tensor, real: torch.Tensor, valid: torch.Tensor | None = None
              ) -> tuple[torch.Tensor, torch.Tensor]:
    """ADE_K and FDE_K: per agent, the minimum over the ``K`` samples.

    The trajectory-prediction convention: the best sample is picked independently for ADE and
    for FDE. Callers average over agents (dropping ``NaN`` padding agents).

    Args:
        pred: ``[..., K, T, A, 2]`` simulated positions (m).
        real: ``[..., T, A, 2]`` real positions (m).
        valid: ``[..., T, A]`` bool or ``None`` (see :func:`displacement_errors`).

    Returns:
        ``(ade [..., A], fde [..., A])`` in metres, ``NaN`` for agents without valid steps.

    Example:
        >>> real = torch.zeros(5, 1, 2)
        >>> pred = torch.stack([real + 1.0, real + 0.5])  # K = 2 samples
        >>> ade_fde_k(pred, real)[0]
        tensor([0.7071])
    """
    ade, fde = displacement_errors(pred, real, valid)
    return ade.amin(-2), fde.amin(-2)


def pairwise_distances(positions: torch.Tensor) -> torch.Tensor:
    """Centre-to-centre distances ``[..., T, A, A]`` (m) of positions ``[..., T, A, 2]``."""
    _check_positions("positions", positions, 3)
    return torch.linalg.vector_norm(positions.unsqueeze(-2) - positions.unsqueeze(-3), dim=-1)


def _pair_mask(valid: torch.Tensor) -> torch.Tensor:
    """``[..., T, A, A]`` both valid and not the same agent."""
    n_agents = valid.shape[-1]
    eye = torch.eye(n_agents, dtype=torch.bool, device=valid.device)
    return valid.unsqueeze(-1) & valid.unsqueeze(-2) & ~eye


def count_collisions(positions: torch.Tensor, radii: torch.Tensor, valid: torch.Tensor | None = None,
                     swept: bool = False) -> torch.Tensor:
    """Number of collisions: contact onsets of agent pairs.

    A pair ``i < j`` is in contact at a step where both are valid and their discs overlap
    (centre distance ``< r_i + r_j``); each run of consecutive contact steps counts once. With
    ``swept=True`` a pair is also in contact at step ``t`` when, both valid at ``t − 1`` and ``t`` and
    moving in straight lines between them, their discs touch *during* that interval — the test
    :class:`~torchrl_crowd.envs.CrowdEnv` applies to every step, here on the recorded samples.

    Args:
        positions: ``[..., T, A, 2]`` (m).
        radii: ``[..., A]`` (m).
        valid: ``[..., T, A]`` bool or ``None``.
        swept: also count the contacts between two samples (closest approach of linear motion).

    Returns:
        ``[...]`` int64 collision counts.
    """
    _check_positions("positions", positions, 3)
    valid = _resolve_valid(valid, positions.shape[:-1], positions.device)
    if radii.shape != positions.shape[:-3] + positions.shape[-2:-1]:
        raise ValueError(f"radii must be [..., A] = {list(positions.shape[:-3] + positions.shape[-2:-1])}, got {list(radii.shape)}")
    if bool((radii < 0).any()) or not bool(torch.isfinite(radii).all()):
        raise ValueError("radii must be finite and >= 0")
    _check_finite_where_valid("positions", positions, valid)
    reach = (radii.unsqueeze(-1) + radii.unsqueeze(-2)).unsqueeze(-3)  # [..., 1, A, A]
    clean = torch.nan_to_num(positions)
    contact = (pairwise_distances(clean) < reach) & _pair_mask(valid)
    if swept and positions.shape[-3] > 1:
        relative = clean.unsqueeze(-2) - clean.unsqueeze(-3)  # [..., T, A, A, 2]
        between = linear_closest_approach(relative[..., :-1, :, :, :], relative[..., 1:, :, :, :]) < reach
        both = _pair_mask(valid[..., :-1, :]) & _pair_mask(valid[..., 1:, :])
        contact[..., 1:, :, :] |= between & both
    contact = torch.triu(contact.to(torch.uint8), diagonal=1).bool()
    onset = contact.clone()
    onset[..., 1:, :, :] = contact[..., 1:, :, :] & ~contact[..., :-1, :, :]
    return onset.sum((-3, -2, -1))


def min_separation(positions: torch.Tensor, valid: torch.Tensor | None = None,
                   radii: torch.Tensor | None = None) -> torch.Tensor:
    """Per agent the smallest distance to any other agent over the episode (``nn-dist``).

    Args:
        positions: ``[..., T, A, 2]`` (m).
        valid: ``[..., T, A]`` bool or ``None``: only steps where both agents are valid count.
        radii: ``[..., A]`` (m): given, the surface-to-surface distance is returned; ``None``:
            centre-to-centre.

    Returns:
        ``[..., A]`` metres, ``NaN`` for an agent that is never together with another.
    """
    _check_positions("positions", positions, 3)
    valid = _resolve_valid(valid, positions.shape[:-1], positions.device)
    _check_finite_where_valid("positions", positions, valid)
    distance = pairwise_distances(torch.nan_to_num(positions))
    if radii is not None:
        if radii.shape != positions.shape[:-3] + positions.shape[-2:-1]:
            raise ValueError(f"radii must be [..., A], got {list(radii.shape)}")
        distance = distance - (radii.unsqueeze(-1) + radii.unsqueeze(-2)).unsqueeze(-3)
    distance = torch.where(_pair_mask(valid), distance, torch.full_like(distance, math.inf))
    nearest = distance.amin(-1).amin(-2)  # [..., A]
    return torch.where(torch.isinf(nearest), torch.full_like(nearest, math.nan), nearest)




def walking_speed(positions: torch.Tensor, dt: float, valid: torch.Tensor | None = None) -> torch.Tensor:
    """Per agent its mean speed over the steps where it is valid at both ends (m/s).

    Args:
        positions: ``[..., T, A, 2]`` (m).
        dt: seconds between consecutive positions (> 0).
        valid: ``[..., T, A]`` bool or ``None`` (all valid).

    Returns:
        ``[..., A]`` m/s, ``NaN`` for an agent with no valid step pair.
    """
    _check_positions("positions", positions, 3)
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"walking_speed: dt must be a positive number of seconds, got {dt}")
    valid = _resolve_valid(valid, positions.shape[:-1], positions.device)
    _check_finite_where_valid("positions", positions, valid)
    both = valid[..., 1:, :] & valid[..., :-1, :]
    step = torch.nan_to_num(positions[..., 1:, :, :] - positions[..., :-1, :, :])
    speed = torch.linalg.vector_norm(step, dim=-1) / dt
    count = both.sum(-2)
    total = torch.where(both, speed, torch.zeros_like(speed)).sum(-2)
    return torch.where(count > 0, total / count.clamp_min(1), torch.full_like(total, math.nan))


def goal_heading_error(positions: torch.Tensor, goals: torch.Tensor, valid: torch.Tensor | None = None,
                       min_step: float = 0.05) -> torch.Tensor:
    """Per agent the mean angle between where it walks and where its goal is (rad).

    For every step valid at both ends whose length is at least ``min_step`` (m; shorter steps have
    no direction to speak of), the unsigned angle between the step ``p(t+1) − p(t)`` and the
    direction ``g − p(t)`` to the goal. A walk straight at the goal scores 0; an arc, a zig-zag or
    a detour scores its deviation whichever side it takes. Read from positions only, so real people
    and any model are scored alike.

    Args:
        positions: ``[..., T, A, 2]`` (m).
        goals: ``[..., A, 2]`` (m), broadcast over ``T``.
        valid: ``[..., T, A]`` bool or ``None`` (all valid).
        min_step: shortest step counted (m, >= 0).

    Returns:
        ``[..., A]`` rad in ``[0, π]``, ``NaN`` for an agent with no counted step.
    """
    _check_positions("positions", positions, 3)
    if not (min_step >= 0 and math.isfinite(min_step)):
        raise ValueError(f"goal_heading_error: min_step must be a finite length >= 0 (m), got {min_step}")
    if goals.shape[-1] != 2 or goals.shape[-2] != positions.shape[-2]:
        raise ValueError(f"goal_heading_error: goals must be [..., A, 2] with A = {positions.shape[-2]} as in "
                         f"positions {list(positions.shape)}, got {list(goals.shape)}")
    valid = _resolve_valid(valid, positions.shape[:-1], positions.device)
    _check_finite_where_valid("positions", positions, valid)
    start = torch.nan_to_num(positions[..., :-1, :, :])
    step = torch.nan_to_num(positions[..., 1:, :, :]) - start
    to_goal = goals.unsqueeze(-3) - start
    counted = valid[..., 1:, :] & valid[..., :-1, :] & (torch.linalg.vector_norm(step, dim=-1) >= max(min_step, 1e-9))
    angle = wrap_angle(torch.atan2(step[..., 1], step[..., 0]) - torch.atan2(to_goal[..., 1], to_goal[..., 0])).abs()
    count = counted.sum(-2)
    total = torch.where(counted, angle, torch.zeros_like(angle)).sum(-2)
    return torch.where(count > 0, total / count.clamp_min(1), torch.full_like(total, math.nan))


def winding_angle(traj_i: torch.Tensor, traj_j: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
    """Winding angle of a pair, ``λ_ij = Σ_k wrap(θ_ij(t_{k+1}) − θ_ij(t_k))``, ``θ_ij = atan2(p_i − p_j)``.

    Sign: ``λ > 0`` — the pair turned counter-clockwise around each other (head-on: both kept to
    their right); ``λ < 0`` — clockwise (both kept left). ``|λ| ≈ π`` for a complete pass.

    Args:
        traj_i: ``[..., T, 2]`` positions of agent ``i`` (m).
        traj_j: ``[..., T, 2]`` positions of agent ``j`` (m).
        valid: ``[..., T]`` bool, steps where both are present (only increments between two valid
            consecutive steps are summed); ``None``: all.

    Returns:
        ``[...]`` radians; ``NaN`` when no two consecutive steps are valid.
    """
    if traj_i.shape != traj_j.shape or traj_i.dim() < 2 or traj_i.shape[-1] != 2:
        raise ValueError(f"traj_i and traj_j must both be [..., T, 2], got {list(traj_i.shape)} and {list(traj_j.shape)}")
    valid = _resolve_valid(valid, traj_i.shape[:-1], traj_i.device)
    _check_finite_where_valid("traj_i", traj_i, valid)
    _check_finite_where_valid("traj_j", traj_j, valid)
    relative = torch.nan_to_num(traj_i - traj_j)
    bearing = torch.atan2(relative[..., 1], relative[..., 0])
    step = wrap_angle(bearing[..., 1:] - bearing[..., :-1])
    both = valid[..., 1:] & valid[..., :-1]
    total = torch.where(both, step, torch.zeros_like(step)).sum(-1)
    return torch.where(both.any(-1), total, torch.full_like(total, math.nan))


def pairwise_winding_angles(positions: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
    """Winding angle of every pair of agents, ``[..., A, A]`` (rad; symmetric; ``NaN`` on the diagonal).

    Args:
        positions: ``[..., T, A, 2]`` (m).
        valid: ``[..., T, A]`` bool or ``None``.

    Returns:
        ``[..., A, A]``: entry ``(i, j)`` is :func:`winding_angle` of agents ``i`` and ``j`` over the
        steps where both are valid.
    """
    _check_positions("positions", positions, 3)
    valid = _resolve_valid(valid, positions.shape[:-1], positions.device)
    n_agents = positions.shape[-2]
    traj_i = positions.unsqueeze(-2).expand(*positions.shape[:-1], n_agents, 2)  # [..., T, A(i), A(j), 2]
    traj_j = positions.unsqueeze(-3).expand_as(traj_i)
    both = valid.unsqueeze(-1) & valid.unsqueeze(-2)
    angles = winding_angle(traj_i.movedim(-4, -2), traj_j.movedim(-4, -2), both.movedim(-3, -1))
    eye = torch.eye(n_agents, dtype=torch.bool, device=positions.device)
    return torch.where(eye, torch.full_like(angles, math.nan), angles)


def _samples(name: str, values: torch.Tensor) -> torch.Tensor:
    values = torch.as_tensor(values).reshape(-1).double()
    values = values[~torch.isnan(values)]
    if values.numel() == 0:
        raise ValueError(f"{name} holds no (non-NaN) samples")
    if not bool(torch.isfinite(values).all()):
        raise ValueError(f"{name} holds infinite samples")
    return values


def wasserstein_1d(samples_a: torch.Tensor, samples_b: torch.Tensor) -> float:
    """1-D Wasserstein-1 (earth mover's) distance between two empirical distributions.

    ``W1 = ∫ |F_a(x) − F_b(x)| dx`` over the empirical CDFs; ``NaN`` samples are dropped. In the
    samples' unit (m for separations, rad for winding angles); 0 for identical distributions.

    Args:
        samples_a: any shape, flattened.
        samples_b: any shape, flattened.

    Returns:
        The distance as a float.
    """
    a = torch.sort(_samples("samples_a", samples_a)).values
    b = torch.sort(_samples("samples_b", samples_b)).values
    support = torch.sort(torch.cat([a, b])).values
    cdf_a = torch.searchsorted(a, support[:-1], right=True).double() / a.numel()
    cdf_b = torch.searchsorted(b, support[:-1], right=True).double() / b.numel()
    return float(((cdf_a - cdf_b).abs() * (support[1:] - support[:-1])).sum())


def histogram_intersection(samples_a: torch.Tensor, samples_b: torch.Tensor, bins: int = 20,
                           value_range: tuple[float, float] | None = None) -> float:
    """Overlap ``Σ_bins min(p_a, p_b)`` of two normalised histograms, in ``[0, 1]`` (1 = identical).

    Samples outside ``value_range`` fall in the first / last bin so that no mass is lost.

    Args:
        samples_a: any shape, flattened (``NaN`` dropped).
        samples_b: any shape, flattened (``NaN`` dropped).
        bins: number of equal-width bins (>= 1).
        value_range: ``(low, high)``; ``None``: the joint min and max of the samples.

    Returns:
        The intersection as a float.
    """
    if not isinstance(bins, int) or bins < 1:
        raise ValueError(f"bins must be a positive int, got {bins!r}")
    a = _samples("samples_a", samples_a)
    b = _samples("samples_b", samples_b)
    if value_range is None:
        low, high = float(torch.minimum(a.min(), b.min())), float(torch.maximum(a.max(), b.max()))
    else:
        low, high = map(float, value_range)
    if not (math.isfinite(low) and math.isfinite(high) and high >= low):
        raise ValueError(f"value_range must be finite with high >= low, got {(low, high)}")
    if high == low:
        high = low + 1.0

    def normalised(values: torch.Tensor) -> torch.Tensor:
        index = ((values - low) / (high - low) * bins).floor().long().clamp(0, bins - 1)
        return torch.bincount(index, minlength=bins).double() / values.numel()

    return float(torch.minimum(normalised(a), normalised(b)).sum())
