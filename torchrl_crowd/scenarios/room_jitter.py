"""``RoomJitter``: any rectangular-room scenario with its walls moved outward by a random amount per episode.

A training-time randomization of the room only: the starts, goals and crowd of the wrapped scenario
are kept, each of the four walls is pushed away from the room by its own ``U(0, max_shift)`` metres,
and a share ``open_fraction`` of the episodes has no wall within any scan's reach (the walls are
moved ``open_distance`` metres out). A robot trained in one fixed room otherwise learns to steer by
its walls and fails where they are farther away or absent (docs/robots.md § Robustness suite).
"""
from __future__ import annotations

import math

import torch

from .base import Episodes, Scenario, box_walls, uniform

__all__ = ["RoomJitter"]


class RoomJitter(Scenario):
    """Wraps a scenario whose room is four axis-aligned walls and randomizes the wall positions.

    Args:
        base: the wrapped scenario (its starts, goals, capacity and clearances are used as they are).
        max_shift: largest outward move of each wall (m), drawn uniformly per wall and episode.
        open_fraction: probability that an episode's walls are moved ``open_distance`` out (an open room).
        open_distance: outward move of the walls of an open episode (m); larger than any scan range.

    Raises:
        ValueError: a negative ``max_shift`` or ``open_distance``, ``open_fraction`` outside ``[0, 1]``, or
            (when sampled) a base scenario whose walls are not a 4-wall axis-aligned rectangle.
    """

    def __init__(self, base: Scenario, max_shift: float = 0.0, open_fraction: float = 0.0, open_distance: float = 100.0):
        if not isinstance(base, Scenario):
            raise TypeError(f"RoomJitter wraps a Scenario object, got {type(base).__name__}")
        for what, value in (("max_shift", max_shift), ("open_distance", open_distance)):
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"RoomJitter: {what} must be a finite number >= 0 (metres), got {value}")
        if not 0.0 <= open_fraction <= 1.0:
            raise ValueError(f"RoomJitter: open_fraction is a probability in [0, 1], got {open_fraction}")
        self.base, self.max_shift = base, float(max_shift)
        self.open_fraction, self.open_distance = float(open_fraction), float(open_distance)
        self.name, self.max_humans, self.default_humans = base.name, base.max_humans, base.default_humans
        self.extent, self.fixed_num_envs = base.extent, base.fixed_num_envs

    def capacity(self, robot: bool) -> int:
        return self.base.capacity(robot)

    def check_humans(self, n_humans: int, robot: bool) -> None:
        self.base.check_humans(n_humans, robot)

    def start_clearance(self, robot: bool) -> tuple[float, float]:
        """The base scenario's: walls only move away from the starts."""
        return self.base.start_clearance(robot)

    def sample(self, num_envs, n_humans, robot, generator, device) -> Episodes:
        eps = self.base.sample(num_envs, n_humans, robot, generator, device)
        lo, hi = _rectangle_bounds(eps.walls, self.base)  # [B, 2] each
        shift = uniform(generator, (num_envs, 4), 0.0, self.max_shift, device)  # left, bottom, right, top
        is_open = torch.rand(num_envs, generator=generator, device=device) < self.open_fraction
        shift = torch.where(is_open.unsqueeze(-1), torch.full_like(shift, self.open_distance), shift)
        eps.walls = box_walls(lo - shift[:, :2], hi + shift[:, 2:])
        return eps

    def __repr__(self) -> str:
        return (f"RoomJitter({self.base!r}, max_shift={self.max_shift:g}, open_fraction={self.open_fraction:g}, "
                f"open_distance={self.open_distance:g})")


def _rectangle_bounds(walls: torch.Tensor, base: Scenario) -> tuple[torch.Tensor, torch.Tensor]:
    """``(lo, hi)`` corners ``[B, 2]`` of the rectangle formed by ``walls`` ``[B, 4, 2, 2]``.

    Raises:
        ValueError: ``walls`` are not four segments on the boundary of their bounding box.
    """
    if walls.shape[1] != 4:
        raise ValueError(f"RoomJitter needs a room of 4 walls; {base!r} has {walls.shape[1]}. Fix: wrap a scenario with "
                         "a rectangular room (square_cross, circle_cross, open_room with walls=True).")
    points = walls.flatten(1, 2)  # [B, 8, 2]
    lo, hi = points.amin(1), points.amax(1)
    on_edge = torch.minimum((points - lo.unsqueeze(1)).abs(), (points - hi.unsqueeze(1)).abs()).amin(-1) < 1e-4
    horizontal = (walls[:, :, 0, 1] - walls[:, :, 1, 1]).abs() < 1e-4
    vertical = (walls[:, :, 0, 0] - walls[:, :, 1, 0]).abs() < 1e-4
    if not bool(on_edge.all()) or not bool((horizontal ^ vertical).all()):
        raise ValueError(f"RoomJitter needs 4 axis-aligned walls around the room; {base!r} has others. Fix: wrap a "
                         "rectangular-room scenario, or move custom walls in the scenario itself.")
    return lo, hi
