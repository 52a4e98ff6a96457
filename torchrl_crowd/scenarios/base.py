"""What a scenario is: walls plus a sampler of starts and goals for ``[B, A]`` agents."""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import torch

__all__ = ["Episodes", "Scenario", "box_walls", "initial_headings", "rectangle_walls", "sample_with_clearance"]


@dataclass
class Episodes:
    """Initial conditions of ``B`` episodes with ``A`` agent slots (humans first, robot last).

    Attributes:
        start: ``[B, A, 2]`` start positions, metres.
        goal: ``[B, A, 2]`` goal positions, metres.
        walls: ``[B, W, 2, 2]`` wall segments.
        heading: ``[B, A]`` initial headings (rad) or ``None`` to face the goal.
        v_pref: ``[B, A]`` preferred speeds (m/s) or ``None`` for the env's sampled range.
        radius: ``[B, A]`` radii (m) or ``None`` for the env's default radius.
        active: ``[B, A]`` bool, ``False`` for padding slots, or ``None`` (all present).
        velocity: ``[B, A, 2]`` initial world velocities (m/s) or ``None`` (at rest).
    """

    start: torch.Tensor
    goal: torch.Tensor
    walls: torch.Tensor
    heading: torch.Tensor | None = None
    v_pref: torch.Tensor | None = None
    radius: torch.Tensor | None = None
    active: torch.Tensor | None = None
    velocity: torch.Tensor | None = None


class Scenario(ABC):
    """Base class: a room (walls) and a way to draw starts and goals.

    Subclasses set :attr:`name`, :attr:`max_humans` (capacity with a robot present — without a
    robot the robot's slot is free for one more human) and :attr:`default_humans`, and implement
    :meth:`sample`.
    """

    name: str = "scenario"
    max_humans: int = 0
    default_humans: int = 1
    #: half extents (m) of the area drawn by renders when there are no walls
    extent: tuple[float, float] = (4.0, 4.0)
    #: episodes are explicit (Replay): ``num_envs`` must equal their number
    fixed_num_envs: int | None = None

    def capacity(self, robot: bool) -> int:
        """Largest number of humans the scenario can place (with or without a robot)."""
        return self.max_humans if robot else self.max_humans + 1

    def check_humans(self, n_humans: int, robot: bool) -> None:
        """Raises ``ValueError`` when ``n_humans`` is negative or beyond this scenario's capacity."""
        if not isinstance(n_humans, int) or isinstance(n_humans, bool):
            raise TypeError(f"n_humans must be an int, got {type(n_humans).__name__}")
        if n_humans < 0:
            raise ValueError(f"n_humans must be >= 0, got {n_humans}")
        cap = self.capacity(robot)
        if n_humans > cap:
            raise ValueError(
                f"scenario {self.name!r} holds at most {cap} humans{' with a robot' if robot else ''}, "
                f"got n_humans={n_humans}; use fewer humans or a larger room (e.g. scenarios.Room)"
            )
        if n_humans == 0 and not robot:
            raise ValueError("an env needs at least one agent: set n_humans >= 1 or robot=True")

    def start_clearance(self, robot: bool) -> tuple[float, float]:
        """``(separation, wall_distance)`` this scenario guarantees at the start of an episode, in metres.

        ``separation``: the smallest centre distance two starts can have; ``wall_distance``: the
        smallest distance of a start from a wall. ``inf`` where the scenario guarantees nothing
        (the default; a scenario that gives its own radii, like ``Replay``, needs no check).
        """
        return math.inf, math.inf

    def check_radius(self, radius: float, n_agents: int, robot: bool) -> None:
        """Raises ``ValueError`` when agents of ``radius`` (m) could overlap each other or a wall at their starts.

        Such agents would all collide at the first step; the message names the radius, the
        scenario's clearance and the largest radius it admits.
        """
        separation, wall_distance = self.start_clearance(robot)
        if n_agents >= 2 and 2 * radius > separation:
            raise ValueError(
                f"radius={radius:g} m: scenario {self.name!r} may start two agents {separation:.3f} m apart (centre to "
                f"centre), so discs of radius > {separation / 2:.3f} m would overlap and collide at the first step. "
                f"Fix: radius <= {separation / 2:.3f} m, or a roomier scenario (scenario_kwargs).")
        if radius > wall_distance:
            raise ValueError(
                f"radius={radius:g} m: scenario {self.name!r} may start an agent {wall_distance:.3f} m from a wall, so "
                f"discs of radius > {wall_distance:.3f} m would touch it and collide at the first step. "
                f"Fix: radius <= {wall_distance:.3f} m, or a roomier scenario (scenario_kwargs).")

    @abstractmethod
    def sample(self, num_envs: int, n_humans: int, robot: bool, generator: torch.Generator, device) -> Episodes:
        """Draws ``num_envs`` episodes; see :class:`Episodes`."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


def initial_headings(episodes: Episodes) -> torch.Tensor:
    """``[B, A]`` start headings (rad): ``episodes.heading``, or facing each agent's goal when it is ``None``."""
    if episodes.heading is not None:
        return episodes.heading
    delta = episodes.goal - episodes.start
    return torch.atan2(delta[..., 1], delta[..., 0])


def rectangle_walls(half_x: float, half_y: float, device=None) -> torch.Tensor:
    """The 4 walls of an axis-aligned room centred at the origin: ``[4, 2, 2]``."""
    half = torch.tensor([[half_x, half_y]], dtype=torch.float32, device=device)
    return box_walls(-half, half)[0]


def box_walls(lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """The 4 walls of axis-aligned rooms with corners ``lo`` and ``hi`` ``[B, 2]``: ``[B, 4, 2, 2]``
    (bottom, right, top, left; each from one corner to the next counter-clockwise)."""
    x0, y0, x1, y1 = lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1]
    corners = torch.stack((torch.stack((x0, y0), -1), torch.stack((x1, y0), -1),
                           torch.stack((x1, y1), -1), torch.stack((x0, y1), -1)), dim=1)  # [B, 4, 2]
    return torch.stack((corners, corners.roll(-1, dims=1)), dim=2)


def _min_pair_distance(points: torch.Tensor) -> torch.Tensor:
    """``[N, A, 2]`` → ``[N]`` smallest distance between two of the A points (inf when A < 2)."""
    n_agents = points.shape[1]
    if n_agents < 2:
        return torch.full(points.shape[:1], math.inf, device=points.device)
    dist = torch.cdist(points, points)
    eye = torch.eye(n_agents, dtype=torch.bool, device=points.device)
    return dist.masked_fill(eye, math.inf).amin(dim=(-1, -2))


def sample_with_clearance(draw, num_envs: int, clearance: float, rounds: int = 50, what: str = "agents"):
    """Rejection sampling, vectorised over envs: redraws only the envs whose starts or goals are
    closer than ``clearance`` (m, centre to centre).

    Args:
        draw: ``draw(n) -> (start [n, A, 2], goal [n, A, 2])``.
        num_envs: number of episodes wanted.
        clearance: minimum centre distance between any two starts and any two goals.
        rounds: redraw attempts before giving up.

    Returns:
        ``(start [num_envs, A, 2], goal [num_envs, A, 2])``.

    Raises:
        RuntimeError: when some env still has no valid placement after ``rounds`` attempts.
    """
    start, goal = draw(num_envs)
    bad = (_min_pair_distance(start) < clearance) | (_min_pair_distance(goal) < clearance)
    for _ in range(rounds):
        if not bool(bad.any()):
            return start, goal
        idx = bad.nonzero().squeeze(-1)
        new_start, new_goal = draw(idx.numel())
        start[idx], goal[idx] = new_start, new_goal
        bad[idx] = (_min_pair_distance(new_start) < clearance) | (_min_pair_distance(new_goal) < clearance)
    if bool(bad.any()):
        raise RuntimeError(
            f"could not place {start.shape[1]} {what} with {clearance:.2f} m clearance after {rounds} attempts; "
            "use fewer agents or larger start/goal regions"
        )
    return start, goal


def uniform(generator: torch.Generator, shape, low: float, high: float, device) -> torch.Tensor:
    """``U(low, high)`` of ``shape`` from ``generator``."""
    return low + (high - low) * torch.rand(shape, generator=generator, device=device)
