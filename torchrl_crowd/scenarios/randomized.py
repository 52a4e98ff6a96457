"""Training-time randomization of a scenario: its room (``RoomJitter``), its agents' initial headings
(``HeadingJitter``) and its handedness (``Mirror``).

Each wraps another scenario and keeps its capacity and clearances; they only change what a policy
trained in one fixed room could otherwise lean on. A robot trained in square_cross
steers by its walls and starts every episode facing its goal, and fails where walls are farther,
absent, or the goal lies elsewhere (docs/robots.md § Room and heading randomization in training).
"""
from __future__ import annotations

import math
from abc import abstractmethod

import torch

from .base import Episodes, Scenario, box_walls, initial_headings, uniform

__all__ = ["ScenarioWrapper", "RoomJitter", "HeadingJitter", "Mirror"]

#: which slots :class:`HeadingJitter` turns
HEADING_AGENTS = ("all", "humans", "robot")
#: the axes :class:`Mirror` may reflect across ("x": x -> -x, left and right swapped)
MIRROR_AXES = ("x", "y", "xy")


class ScenarioWrapper(Scenario):
    """A scenario that draws its episodes from ``base`` and changes them (:meth:`transform`).

    Name, capacity, clearances, extent and ``fixed_num_envs`` are the base scenario's.
    """

    def __init__(self, base: Scenario):
        if not isinstance(base, Scenario):
            raise TypeError(f"{type(self).__name__} wraps a Scenario object, got {type(base).__name__}")
        self.base = base
        self.name, self.max_humans, self.default_humans = base.name, base.max_humans, base.default_humans
        self.extent, self.fixed_num_envs = base.extent, base.fixed_num_envs

    def capacity(self, robot: bool) -> int:
        return self.base.capacity(robot)

    def check_humans(self, n_humans: int, robot: bool) -> None:
        self.base.check_humans(n_humans, robot)

    def start_clearance(self, robot: bool) -> tuple[float, float]:
        """The base scenario's (walls only ever move away from the starts)."""
        return self.base.start_clearance(robot)

    def sample(self, num_envs, n_humans, robot, generator, device) -> Episodes:
        return self.transform(self.base.sample(num_envs, n_humans, robot, generator, device), robot, generator)

    @abstractmethod
    def transform(self, episodes: Episodes, robot: bool, generator: torch.Generator) -> Episodes:
        """Changes ``episodes`` (``[B, A]`` slots, humans first, robot last) and returns them."""


class RoomJitter(ScenarioWrapper):
    """Moves each of the four walls of a rectangular room outward by ``U(0, max_shift)`` metres per episode.

    Args:
        base: the wrapped scenario; its room must be four axis-aligned walls.
        max_shift: largest outward move of each wall (m), drawn uniformly per wall and episode.
        open_fraction: probability that an episode's walls are moved ``open_distance`` out (an open room).
        open_distance: outward move of the walls of an open episode (m); larger than any scan range.

    Raises:
        ValueError: a negative ``max_shift`` or ``open_distance``, ``open_fraction`` outside ``[0, 1]``, or
            (when sampled) a base scenario whose walls are not a 4-wall axis-aligned rectangle.
    """

    def __init__(self, base: Scenario, max_shift: float = 0.0, open_fraction: float = 0.0, open_distance: float = 100.0):
        super().__init__(base)
        for what, value in (("max_shift", max_shift), ("open_distance", open_distance)):
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"RoomJitter: {what} must be a finite number >= 0 (metres), got {value}")
        if not 0.0 <= open_fraction <= 1.0:
            raise ValueError(f"RoomJitter: open_fraction is a probability in [0, 1], got {open_fraction}")
        self.max_shift, self.open_fraction, self.open_distance = float(max_shift), float(open_fraction), float(open_distance)

    def transform(self, episodes: Episodes, robot: bool, generator: torch.Generator) -> Episodes:
        num_envs, device = episodes.start.shape[0], episodes.start.device
        lo, hi = _rectangle_bounds(episodes.walls, self.base)  # [B, 2] each
        shift = uniform(generator, (num_envs, 4), 0.0, self.max_shift, device)  # left, bottom, right, top
        is_open = torch.rand(num_envs, generator=generator, device=device) < self.open_fraction
        shift = torch.where(is_open.unsqueeze(-1), torch.full_like(shift, self.open_distance), shift)
        episodes.walls = box_walls(lo - shift[:, :2], hi + shift[:, 2:])
        return episodes

    def __repr__(self) -> str:
        return (f"RoomJitter({self.base!r}, max_shift={self.max_shift:g}, open_fraction={self.open_fraction:g}, "
                f"open_distance={self.open_distance:g})")


class HeadingJitter(ScenarioWrapper):
    """Turns agents' initial headings away from their goal by ``U(−max_angle, max_angle)`` radians.

    Without it an agent starts facing its goal (or at the base scenario's headings, which are then
    turned), so a policy can reach the goal without ever reading where it is.

    Args:
        base: the wrapped scenario.
        max_angle: largest turn (rad), in ``[0, π]``; ``π`` draws the heading uniformly.
        agents: ``"all"``, ``"humans"`` or ``"robot"`` (the last slot, when the env has a robot).

    Raises:
        ValueError: ``max_angle`` outside ``[0, π]`` or an unknown ``agents``.
    """

    def __init__(self, base: Scenario, max_angle: float = math.pi, agents: str = "all"):
        super().__init__(base)
        if not math.isfinite(max_angle) or not 0.0 <= max_angle <= math.pi + 1e-9:
            raise ValueError(f"HeadingJitter: max_angle must be in [0, pi] radians, got {max_angle}")
        if agents not in HEADING_AGENTS:
            raise ValueError(f"HeadingJitter: agents must be one of {HEADING_AGENTS}, got {agents!r}")
        self.max_angle, self.agents = float(max_angle), agents

    def transform(self, episodes: Episodes, robot: bool, generator: torch.Generator) -> Episodes:
        heading = initial_headings(episodes)
        turn = uniform(generator, heading.shape, -self.max_angle, self.max_angle, heading.device)
        turned = torch.ones(heading.shape[-1], dtype=torch.bool, device=heading.device)
        if self.agents != "all":
            is_robot = torch.zeros_like(turned)
            is_robot[-1] = robot
            turned = is_robot if self.agents == "robot" else ~is_robot
        episodes.heading = torch.remainder(heading + turn * turned + math.pi, 2 * math.pi) - math.pi
        return episodes

    def __repr__(self) -> str:
        return f"HeadingJitter({self.base!r}, max_angle={self.max_angle:g}, agents={self.agents!r})"


class Mirror(ScenarioWrapper):
    """Reflects each episode through the origin's axes: ``x -> -x`` and/or ``y -> -y``, each with
    probability 1/2 per episode.

    Starts, goals, walls, initial headings and velocities are reflected together, so every episode is
    still one the base scenario's room allows (a room centred at the origin keeps its walls; a
    reflection of both axes is the half turn). In square_cross the robot then starts in any of the
    four corners instead of always the bottom-left one, and its two goals move with it: a policy can
    no longer learn one route through the room by heart. A reflection also swaps the sides on which
    people pass, so a crowd with a side preference meets the robot from the mirrored side.

    Args:
        base: the wrapped scenario.
        axes: ``"x"``, ``"y"`` or ``"xy"`` (each of the two drawn independently).

    Raises:
        ValueError: an unknown ``axes``.
    """

    def __init__(self, base: Scenario, axes: str = "xy"):
        super().__init__(base)
        if axes not in MIRROR_AXES:
            raise ValueError(f"Mirror: axes must be one of {MIRROR_AXES}, got {axes!r}")
        self.axes = axes

    def transform(self, episodes: Episodes, robot: bool, generator: torch.Generator) -> Episodes:
        num_envs, device = episodes.start.shape[0], episodes.start.device
        allowed = torch.tensor(["x" in self.axes, "y" in self.axes], device=device)
        flip = (torch.rand(num_envs, 2, generator=generator, device=device) < 0.5) & allowed  # [B, 2] reflect x, y
        sign = 1.0 - 2.0 * flip.float()  # [B, 2]
        episodes.start = episodes.start * sign.unsqueeze(1)
        episodes.goal = episodes.goal * sign.unsqueeze(1)
        episodes.walls = episodes.walls * sign.view(num_envs, 1, 1, 2)
        if episodes.velocity is not None:
            episodes.velocity = episodes.velocity * sign.unsqueeze(1)
        if episodes.heading is not None:  # None faces the (reflected) goal; a heading's unit vector reflects like a velocity
            heading = episodes.heading  # [B, A]
            episodes.heading = torch.atan2(torch.sin(heading) * sign[:, 1:], torch.cos(heading) * sign[:, :1])
        return episodes

    def __repr__(self) -> str:
        return f"Mirror({self.base!r}, axes={self.axes!r})"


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
