"""``square_cross``: a 3.7×5.6 m room; humans start on all four sides and cross to the opposite one."""
from __future__ import annotations

import torch

from .base import Episodes, Scenario, rectangle_walls, uniform

__all__ = ["SquareCross"]


class SquareCross(Scenario):
    """Square crossing of the paper's real-world test (Fig. 6).

    The room spans ``x ∈ [−width/2, width/2]``, ``y ∈ [−height/2, height/2]``. Each side has three
    start slots ``inset`` metres from its wall; a human starting at a slot walks to the mirrored
    point on the opposite side. Humans are dealt to the sides in turn (a random side order per
    episode), so 4 humans come from 4 different directions. The robot starts in the bottom-left
    corner area and heads for the top-right corner or the middle of the top wall (chosen at random,
    ``robot_goals="paper"``, the paper's real-world test), or for a point drawn uniformly on the
    humans' goal line at the top, from the top-left to the top-right corner (``robot_goals="line"``:
    the goal's bearing from the start then varies over 30° instead of taking two values, so a robot
    trained here cannot reach its goal without reading where it is). With a robot, the bottom side's
    left slot (0.34 m from the robot's start) is never dealt to a human; by default
    (``robot_neighbours="kept_free"``) neither are the left side's lower slot (1.3 m ahead of the
    robot's start, left of its way) nor the top side's left slot (whose goal is the robot's start), so
    no human starts near the robot or walks at it from the start. ``robot_neighbours="dealt"`` deals
    those two slots as well: a human may then start 1.3 m ahead of the robot and cross its path in the
    first seconds, or walk head-on towards its start — the encounters of circle_cross's neighbouring
    slots, which the default room never shows a robot. Goals are not obstacles, and a finished agent
    leaves the scene by default (``on_done="leave"``).

    Args:
        width: room width along x (m); height: room length along y (m).
        inset: distance of the start/goal lines from the walls (m).
        position_noise: half-width of the uniform jitter of starts and goals (m).
        robot_goals: ``"paper"`` or ``"line"`` (above).
        robot_neighbours: ``"kept_free"`` or ``"dealt"`` (above).
    """

    #: accepted values of ``robot_goals``
    ROBOT_GOALS = ("paper", "line")
    #: accepted values of ``robot_neighbours``
    ROBOT_NEIGHBOURS = ("kept_free", "dealt")

    name = "square_cross"
    default_humans = 4

    def __init__(self, width: float = 3.7, height: float = 5.6, inset: float = 0.5, position_noise: float = 0.1,
                 robot_goals: str = "paper", robot_neighbours: str = "kept_free"):
        if width < 2.5 or height < 2.5:
            raise ValueError(f"SquareCross needs width and height >= 2.5 m for its slots, got {width} × {height}")
        if not (0.35 <= inset < min(width, height) / 4) or position_noise < 0 or position_noise > 0.15:
            raise ValueError("SquareCross needs 0.35 <= inset < min(width, height)/4 and 0 <= position_noise <= 0.15")
        if robot_goals not in self.ROBOT_GOALS:
            raise ValueError(f"SquareCross: unknown robot_goals {robot_goals!r}; choose one of {list(self.ROBOT_GOALS)} "
                             "('paper': the top-right corner or the middle of the top wall, 'line': anywhere on the "
                             "top goal line)")
        if robot_neighbours not in self.ROBOT_NEIGHBOURS:
            raise ValueError(f"SquareCross: unknown robot_neighbours {robot_neighbours!r}; choose one of "
                             f"{list(self.ROBOT_NEIGHBOURS)} ('kept_free': no human starts next to the robot or walks "
                             "to its start, 'dealt': those two slots are dealt to humans too)")
        self.width, self.height, self.inset, self.position_noise = width, height, inset, position_noise
        self.robot_goals, self.robot_neighbours = robot_goals, robot_neighbours
        self.extent = (width / 2, height / 2)
        hx, hy = width / 2 - inset, height / 2 - inset
        lat_x = [-0.75 * hx, 0.0, 0.75 * hx]
        lat_y = [-0.45 * hy, 0.0, 0.45 * hy]
        # sides: 0 bottom, 1 right, 2 top, 3 left; slots [side, 3, 2] and the mirrored goals
        starts = [[(x, -hy) for x in lat_x], [(hx, y) for y in lat_y], [(x, hy) for x in lat_x], [(-hx, y) for y in lat_y]]
        goals = [[(x, hy) for x in lat_x], [(-hx, y) for y in lat_y], [(x, -hy) for x in lat_x], [(hx, y) for y in lat_y]]
        self._slot_start = torch.tensor(starts)
        self._slot_goal = torch.tensor(goals)
        # with a robot: the bottom side's left slot (on the robot's start) is never dealt; with
        # robot_neighbours="kept_free" neither are the left side's lower slot (next to the start) and the
        # top side's left slot (whose goal is the start)
        self._robot_blocked = torch.zeros(4, 3, dtype=torch.bool)
        self._robot_blocked[0, 0] = True
        if robot_neighbours == "kept_free":
            self._robot_blocked[3, 0] = True
            self._robot_blocked[2, 0] = True
        self._robot_start = (-hx, -hy)
        self._robot_goals = torch.tensor([(hx, hy), (0.0, hy + 0.5 * inset - 0.05)])
        self._goal_line = (hx, hy)  # robot_goals="line": x in [-hx, hx] at y = hy
        self.max_humans = 12 - int(self._robot_blocked.sum())  # with the robot

    def capacity(self, robot: bool) -> int:
        return self.max_humans if robot else 12

    def start_clearance(self, robot: bool) -> tuple[float, float]:
        """The smallest distance between two usable start slots (and the robot's start), less the
        jitter of both, and the start lines' distance from the walls less the jitter."""
        points = self._slot_start.reshape(-1, 2)
        if robot:
            points = torch.cat((points[~self._robot_blocked.reshape(-1)], torch.tensor([self._robot_start])))
        gaps = torch.cdist(points, points) + torch.eye(points.shape[0]) * 1e9
        jitter = 2 * 2 ** 0.5 * self.position_noise
        return float(gaps.min()) - jitter, self.inset - self.position_noise

    def sample(self, num_envs, n_humans, robot, generator, device) -> Episodes:
        slot_start = self._slot_start.to(device)
        slot_goal = self._slot_goal.to(device)
        keys = torch.rand(num_envs, 4, 3, generator=generator, device=device)
        blocked = self._robot_blocked.to(device) if robot else torch.zeros(4, 3, dtype=torch.bool, device=device)
        keys = keys + blocked.float() * 10.0  # blocked slots sort last within their side
        slot_order = torch.argsort(keys, dim=-1)  # [B, 4, 3] slot index by rank within each side
        usable_rank = torch.arange(3, device=device) < (3 - blocked.sum(-1, keepdim=True))  # [4, 3]
        # deal humans to the sides in turn: the (side, rank) cell is dealt at time rank·4 + side's turn
        side_turn = torch.argsort(torch.rand(num_envs, 4, generator=generator, device=device), dim=-1).argsort(-1)
        deal_time = torch.arange(3, device=device).view(1, 1, 3) * 4 + side_turn.unsqueeze(-1)  # [B, 4, 3]
        deal_time = deal_time + (~usable_rank).unsqueeze(0) * 1000
        order = torch.argsort(deal_time.flatten(1), dim=-1)[:, :n_humans]  # [B, H] cells side*3 + rank
        side, rank = order // 3, order % 3
        rows = torch.arange(num_envs, device=device).unsqueeze(-1)
        slot = slot_order[rows, side, rank]  # [B, H]
        start = slot_start[side, slot]
        goal = slot_goal[side, slot]
        noise = self.position_noise
        start = start + uniform(generator, start.shape, -noise, noise, device)
        goal = goal + uniform(generator, goal.shape, -noise, noise, device)
        if robot:
            r_start = torch.tensor(self._robot_start, device=device).expand(num_envs, 1, 2)
            r_start = r_start + uniform(generator, (num_envs, 1, 2), -noise, noise, device)
            if self.robot_goals == "line":
                hx, hy = self._goal_line
                r_goal = torch.stack((uniform(generator, (num_envs, 1), -hx, hx, device),
                                      torch.full((num_envs, 1), hy, device=device)), dim=-1)
            else:
                pick = torch.randint(0, 2, (num_envs,), generator=generator, device=device)
                r_goal = self._robot_goals.to(device)[pick].unsqueeze(1)
            start = torch.cat((start, r_start), dim=1)
            goal = torch.cat((goal, r_goal), dim=1)
        walls = rectangle_walls(self.width / 2, self.height / 2, device).expand(num_envs, 4, 2, 2)
        return Episodes(start=start, goal=goal, walls=walls.clone())

    def __repr__(self) -> str:
        goals = "" if self.robot_goals == "paper" else f", robot_goals={self.robot_goals!r}"
        neighbours = "" if self.robot_neighbours == "kept_free" else f", robot_neighbours={self.robot_neighbours!r}"
        return f"SquareCross(width={self.width}, height={self.height}{goals}{neighbours})"
