"""``open_room``: the 3.5×3.5 m workspace of the real-data comparison; 2–3 humans crossing."""
from __future__ import annotations

import math

import torch

from .base import Episodes, Scenario, sample_with_clearance, uniform

__all__ = ["OpenRoom"]


class OpenRoom(Scenario):
    """An open square workspace (no walls by default): every agent starts on a random side, a
    random point along it, and walks to a random point of the opposite side.

    Args:
        size: side of the workspace (m).
        inset: distance of starts and goals from the workspace border (m).
        walls: surround the workspace with walls (``False`` by default: the real workspace is open).
        clearance: minimum distance between two starts and between two goals (m, centre to centre).
    """

    name = "open_room"
    default_humans = 2
    max_humans = 3

    def __init__(self, size: float = 3.5, inset: float = 0.3, walls: bool = False, clearance: float = 0.8):
        if size <= 2 * inset + 0.6 or inset < 0 or clearance <= 0:
            raise ValueError(f"OpenRoom needs size > 2·inset + 0.6 and clearance > 0, got size={size}, inset={inset}")
        self.size, self.inset, self.with_walls, self.clearance = size, inset, walls, clearance
        self.extent = (size / 2, size / 2)

    def _draw(self, n, n_agents, generator, device):
        half = self.size / 2 - self.inset
        side = torch.randint(0, 4, (n, n_agents), generator=generator, device=device)
        along = uniform(generator, (n, n_agents), -half, half, device)
        along_goal = uniform(generator, (n, n_agents), -half, half, device)
        # side 0: bottom (y = −half) → top; 1: right → left; 2: top → bottom; 3: left → right
        ones = torch.ones_like(along)
        sx = torch.stack((along, half * ones, along, -half * ones), dim=-1)
        sy = torch.stack((-half * ones, along, half * ones, along), dim=-1)
        gx = torch.stack((along_goal, -half * ones, along_goal, half * ones), dim=-1)
        gy = torch.stack((half * ones, along_goal, -half * ones, along_goal), dim=-1)
        pick = side.unsqueeze(-1)
        start = torch.stack((sx.gather(-1, pick).squeeze(-1), sy.gather(-1, pick).squeeze(-1)), dim=-1)
        goal = torch.stack((gx.gather(-1, pick).squeeze(-1), gy.gather(-1, pick).squeeze(-1)), dim=-1)
        return start, goal

    def start_clearance(self, robot: bool) -> tuple[float, float]:
        """Starts are rejection-sampled ``clearance`` apart, on lines ``inset`` from the border (a wall only with ``walls``)."""
        return self.clearance, self.inset if self.with_walls else math.inf

    def sample(self, num_envs, n_humans, robot, generator, device) -> Episodes:
        from .base import rectangle_walls

        n_agents = n_humans + int(robot)
        start, goal = sample_with_clearance(
            lambda n: self._draw(n, n_agents, generator, device), num_envs, self.clearance, rounds=400, what="agents in open_room"
        )
        if self.with_walls:
            walls = rectangle_walls(self.size / 2, self.size / 2, device).expand(num_envs, 4, 2, 2).clone()
        else:
            walls = torch.zeros(num_envs, 0, 2, 2, device=device)
        return Episodes(start=start, goal=goal, walls=walls)

    def __repr__(self) -> str:
        return f"OpenRoom(size={self.size}, walls={self.with_walls})"
