"""``Room``: custom walls (any list of segments) with rectangular start and goal regions."""
from __future__ import annotations

import torch

from .base import Episodes, Scenario, sample_with_clearance, uniform

__all__ = ["Room"]


def _as_tensor(value, shape_tail, what):
    tensor = torch.as_tensor(value, dtype=torch.float32)
    if tensor.numel() == 0:
        return tensor.reshape(0, *shape_tail)
    if tensor.dim() != 1 + len(shape_tail) or tuple(tensor.shape[1:]) != tuple(shape_tail):
        raise ValueError(f"{what} must have shape [N, {', '.join(map(str, shape_tail))}], got {tuple(tensor.shape)}")
    if not torch.isfinite(tensor).all():
        raise ValueError(f"{what} contains NaN or inf")
    return tensor


class Room(Scenario):
    """A room of your own: wall segments plus start and goal regions.

    Each agent draws a start region at random and a point uniformly inside it; its goal is drawn in
    the paired goal region (``goal_regions[i]`` for ``start_regions[i]``) when both lists have the
    same length, otherwise in a random goal region other than its start region index when possible.
    Starts and goals keep ``clearance`` between agents and ``wall_clearance`` from walls.

    Args:
        walls: ``[W, 2, 2]`` segments ``((x0, y0), (x1, y1))`` in metres (a polygon is its edges).
        start_regions: ``[S, 4]`` rectangles ``(x_min, y_min, x_max, y_max)``.
        goal_regions: ``[G, 4]`` rectangles.
        max_humans: capacity reported to the env.
        clearance: minimum centre distance between two starts and between two goals (m).
        wall_clearance: minimum distance of starts and goals from every wall (m).
        name: a label for renders and logs.

    Example:
        >>> room = Room(walls=[[[-3, -1], [3, -1]], [[-3, 1], [3, 1]]],
        ...             start_regions=[[-2.8, -0.8, -2.2, 0.8], [2.2, -0.8, 2.8, 0.8]],
        ...             goal_regions=[[2.2, -0.8, 2.8, 0.8], [-2.8, -0.8, -2.2, 0.8]])
    """

    default_humans = 2

    def __init__(self, walls, start_regions, goal_regions, max_humans: int = 8, clearance: float = 0.8,
                 wall_clearance: float = 0.35, name: str = "room"):
        self.walls = _as_tensor(walls, (2, 2), "Room walls")
        self.start_regions = _as_tensor(start_regions, (4,), "Room start_regions")
        self.goal_regions = _as_tensor(goal_regions, (4,), "Room goal_regions")
        for what, regions in (("start_regions", self.start_regions), ("goal_regions", self.goal_regions)):
            if regions.shape[0] == 0:
                raise ValueError(f"Room needs at least one rectangle in {what}")
            if (regions[:, 2] < regions[:, 0]).any() or (regions[:, 3] < regions[:, 1]).any():
                raise ValueError(f"Room {what}: each rectangle is (x_min, y_min, x_max, y_max) with max >= min")
        if max_humans < 1 or clearance <= 0 or wall_clearance < 0:
            raise ValueError("Room needs max_humans >= 1, clearance > 0 and wall_clearance >= 0")
        self.max_humans, self.clearance, self.wall_clearance, self.name = max_humans, clearance, wall_clearance, name
        pts = torch.cat((self.walls.reshape(-1, 2), self.start_regions.reshape(-1, 2), self.goal_regions.reshape(-1, 2)))
        self.extent = (float(pts[:, 0].abs().max()) + 0.5, float(pts[:, 1].abs().max()) + 0.5)

    def start_clearance(self, robot: bool) -> tuple[float, float]:
        """Starts are rejection-sampled ``clearance`` apart and ``wall_clearance`` from every wall."""
        return self.clearance, self.wall_clearance if self.walls.shape[0] else float("inf")

    @staticmethod
    def _in_regions(regions, index, generator, device):
        rect = regions[index]  # [n, A, 4]
        u = torch.rand(rect.shape[:-1] + (2,), generator=generator, device=device)
        return rect[..., :2] + u * (rect[..., 2:] - rect[..., :2])

    def _draw(self, n, n_agents, generator, device):
        from ..sim.geometry import point_segment_distance

        starts_r, goals_r = self.start_regions.to(device), self.goal_regions.to(device)
        s_idx = torch.randint(0, starts_r.shape[0], (n, n_agents), generator=generator, device=device)
        if goals_r.shape[0] == starts_r.shape[0]:
            g_idx = s_idx
        else:
            g_idx = torch.randint(0, goals_r.shape[0], (n, n_agents), generator=generator, device=device)
        start = self._in_regions(starts_r, s_idx, generator, device)
        goal = self._in_regions(goals_r, g_idx, generator, device)
        if self.walls.shape[0] > 0:
            walls = self.walls.to(device).expand(n, -1, 2, 2)
            near = (point_segment_distance(start, walls) < self.wall_clearance).any(-1).any(-1)
            near |= (point_segment_distance(goal, walls) < self.wall_clearance).any(-1).any(-1)
            # push rejected draws onto each other so the clearance test rejects them too
            start = torch.where(near.view(-1, 1, 1), torch.zeros_like(start), start)
        return start, goal

    def sample(self, num_envs, n_humans, robot, generator, device) -> Episodes:
        n_agents = n_humans + int(robot)
        start, goal = sample_with_clearance(
            lambda n: self._draw(n, n_agents, generator, device), num_envs, self.clearance, rounds=200,
            what=f"agents in room {self.name!r}",
        )
        walls = self.walls.to(device).expand(num_envs, -1, 2, 2).clone()
        return Episodes(start=start, goal=goal, walls=walls)

    def __repr__(self) -> str:
        return f"Room(name={self.name!r}, walls={self.walls.shape[0]}, starts={self.start_regions.shape[0]}, goals={self.goal_regions.shape[0]})"
