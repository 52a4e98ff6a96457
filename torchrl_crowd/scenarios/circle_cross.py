"""``circle_cross``: agents on a circle in an 8×8 m room, each heading for the opposite point."""
from __future__ import annotations

import math

import torch

from .base import Episodes, Scenario, rectangle_walls, uniform

__all__ = ["CircleCross"]


class CircleCross(Scenario):
    """Circle crossing (CrowdNav's classic test), inside walls.

    Humans start on a circle of radius ``circle_radius`` at distinct angular slots with angular
    jitter and radial noise, and head for the diametrically opposite point (plus its own noise).
    Slots guarantee the start and goal clearances without rejection.

    Where the robot starts is ``robot_start``:

    * ``"random"`` (default): like a human, on a random slot of the circle, heading for the opposite
      point — any direction of travel;
    * ``"south"``: CrowdNav's placement (Chen et al., ICRA 2019, the circle crossing the paper's
      Table II cites): at ``(0, −circle_radius)`` with its goal at ``(0, +circle_radius)``, no noise,
      so the robot always crosses the room from bottom to top; the humans take the other slots.

    Args:
        room_size: side of the square room (m).
        circle_radius: radius of the start circle (m).
        n_slots: angular slots on the circle; capacity is ``n_slots`` agents.
        position_noise: radial noise half-width (m); angular jitter is a quarter slot.
        robot_start: ``"random"`` or ``"south"`` (above).
    """

    name = "circle_cross"
    default_humans = 5

    #: accepted values of ``robot_start``
    ROBOT_STARTS = ("random", "south")

    def __init__(self, room_size: float = 8.0, circle_radius: float = 3.2, n_slots: int = 12, position_noise: float = 0.2,
                 robot_start: str = "random"):
        if room_size <= 0 or circle_radius <= 0 or n_slots < 1 or position_noise < 0:
            raise ValueError("CircleCross needs room_size > 0, circle_radius > 0, n_slots >= 1, position_noise >= 0")
        if robot_start not in self.ROBOT_STARTS:
            raise ValueError(f"CircleCross: unknown robot_start {robot_start!r}; choose one of {list(self.ROBOT_STARTS)} "
                             "('south': CrowdNav's fixed bottom-to-top crossing, 'random': any slot)")
        if circle_radius + position_noise + 0.3 >= room_size / 2:
            raise ValueError(
                f"circle_radius {circle_radius} + noise {position_noise} + an agent radius does not fit in a "
                f"{room_size} m room; shrink the circle or enlarge the room"
            )
        self.room_size = room_size
        self.circle_radius = circle_radius
        self.n_slots = n_slots
        self.position_noise = position_noise
        self.robot_start = robot_start
        self.max_humans = n_slots - 1
        self.extent = (room_size / 2, room_size / 2)

    def start_clearance(self, robot: bool) -> tuple[float, float]:
        """Adjacent slots are at least half a slot apart in angle (a quarter-slot jitter each), on a
        circle of radius at least ``circle_radius - position_noise``; the outermost start is
        ``circle_radius + position_noise`` from the centre."""
        spacing = 2 * math.pi / self.n_slots
        separation = 2 * (self.circle_radius - self.position_noise) * math.sin(spacing / 4) if self.n_slots > 1 else math.inf
        return separation, self.room_size / 2 - (self.circle_radius + self.position_noise)

    def sample(self, num_envs, n_humans, robot, generator, device) -> Episodes:
        n_agents = n_humans + int(robot)
        slot_order = torch.argsort(torch.rand(num_envs, self.n_slots, generator=generator, device=device), dim=-1)
        slots = slot_order[:, :n_agents].float()
        spacing = 2 * math.pi / self.n_slots
        offset = uniform(generator, (num_envs, 1), 0.0, 2 * math.pi, device)
        jitter = uniform(generator, (num_envs, n_agents), -0.25 * spacing, 0.25 * spacing, device)
        radial = uniform(generator, (num_envs, n_agents), -self.position_noise, self.position_noise, device)
        goal_radial = uniform(generator, (num_envs, n_agents), -self.position_noise, self.position_noise, device)
        if robot and self.robot_start == "south":
            # turn the slots so that the robot's (the last agent's) lies exactly at -π/2, without noise;
            # the humans keep their jitter on the other slots, so the clearances are unchanged
            offset = -0.5 * math.pi - slots[:, -1:] * spacing
            robot_column = torch.arange(n_agents, device=device) == n_agents - 1
            jitter, radial, goal_radial = (torch.where(robot_column, torch.zeros_like(t), t)
                                           for t in (jitter, radial, goal_radial))
        angle = offset + slots * spacing + jitter
        radius = self.circle_radius + radial
        start = torch.stack((radius * torch.cos(angle), radius * torch.sin(angle)), dim=-1)
        goal_radius = self.circle_radius + goal_radial
        goal = -start / radius.unsqueeze(-1) * goal_radius.unsqueeze(-1)
        walls = rectangle_walls(self.room_size / 2, self.room_size / 2, device).expand(num_envs, 4, 2, 2)
        return Episodes(start=start, goal=goal, walls=walls.clone())

    def __repr__(self) -> str:
        return (f"CircleCross(room_size={self.room_size}, circle_radius={self.circle_radius}, n_slots={self.n_slots}, "
                f"robot_start={self.robot_start!r})")
