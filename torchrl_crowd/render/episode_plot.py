"""Top-down picture of one episode: walls, trajectories, discs at start and end, goals, scan rays."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Polygon

from .episode_data import EpisodeData, episode_data, scan_rays
from .style import COLLISION_COLOR, ROBOT_COLOR, SCAN_COLOR, WALL_COLOR, agent_color, new_figure, scene_limits, style_axes

__all__ = ["plot_episode", "render_frame"]

#: at most this many scan rays are drawn as lines (all of them as hit points): 720 lines are a
#: grey smear at talk resolution
_MAX_RAY_LINES = 60


def draw_walls(ax, walls: np.ndarray) -> None:
    """Wall segments ``[W, 2, 2]`` (m) as thick dark lines."""
    if walls.shape[0]:
        ax.add_collection(LineCollection(walls, colors=WALL_COLOR, linewidths=3.0, capstyle="round", zorder=2))


def _heading_tick(ax, centre, heading, radius, color, zorder) -> None:
    tip = centre + radius * np.array([np.cos(heading), np.sin(heading)])
    ax.plot([centre[0], tip[0]], [centre[1], tip[1]], color="white", linewidth=1.4, solid_capstyle="round", zorder=zorder)
    ax.plot([centre[0], tip[0]], [centre[1], tip[1]], color=color, linewidth=0.6, zorder=zorder + 0.1)


def _draw_agent(ax, data: EpisodeData, agent: int, last: int, label: str) -> None:
    robot = bool(data.is_robot[agent])
    color = agent_color(agent, robot)
    radius = float(data.radius[agent])
    path = data.position[: last + 1, agent]
    ax.plot(path[:, 0], path[:, 1], color=color, linewidth=2.4 if robot else 1.8, alpha=0.95, zorder=4, solid_capstyle="round")
    # a dot per second: speed and waiting read off the spacing
    per_second = max(1, int(round(1.0 / data.dt)))
    ticks = path[::per_second]
    ax.plot(ticks[:, 0], ticks[:, 1], linestyle="none", marker="o", markersize=2.6, color=color, markeredgecolor="white", markeredgewidth=0.4, zorder=5)

    start, end = path[0], path[-1]
    ax.add_patch(Circle(start, radius, facecolor=color, alpha=0.18, edgecolor="none", zorder=3))
    ax.add_patch(Circle(start, radius, facecolor="none", edgecolor=color, linewidth=1.3, linestyle=(0, (3, 2)), zorder=3))
    ax.text(*start, label, ha="center", va="center", fontsize=7, fontweight="bold", color=color, zorder=6)
    ax.add_patch(Circle(end, radius, facecolor=color, alpha=0.75, edgecolor=color, linewidth=1.3, zorder=6))
    if data.heading is not None:
        _heading_tick(ax, end, data.heading[last, agent], radius, color, zorder=7)
    goal = data.goal[0, agent]
    ax.plot(*goal, marker="*", markersize=15 if robot else 12, color=color, markeredgecolor="white", markeredgewidth=0.8, zorder=8)


def scan_polygon(origin: np.ndarray, angles: np.ndarray, ranges: np.ndarray, full_circle: bool) -> np.ndarray:
    """``[N, 2]`` outline of the area a scan sees: the hit points, closed through the sensor
    when the field of view is narrower than 360°."""
    hits = origin + ranges[:, None] * np.stack((np.cos(angles), np.sin(angles)), axis=-1)
    return hits if full_circle else np.concatenate((origin[None], hits), axis=0)


def _draw_scan(ax, rollout, data: EpisodeData, agent: int, step: int, env_index: int, human_fov_deg: float) -> None:
    angles, ranges = scan_rays(rollout, agent, step=step, env_index=env_index, human_fov_deg=human_fov_deg)
    origin = data.position[step, agent]
    outline = scan_polygon(origin, angles, ranges, bool(data.is_robot[agent]))
    ax.add_patch(Polygon(outline, closed=True, facecolor=SCAN_COLOR, alpha=0.07, edgecolor="none", zorder=1.5))
    hits = origin + ranges[:, None] * np.stack((np.cos(angles), np.sin(angles)), axis=-1)  # [n_rays, 2]
    every = max(1, len(angles) // _MAX_RAY_LINES)
    segments = np.stack((np.broadcast_to(origin, hits[::every].shape), hits[::every]), axis=1)
    ax.add_collection(LineCollection(segments, colors=SCAN_COLOR, linewidths=0.35, alpha=0.18, zorder=1.6))
    # rays at full range hit nothing: only real returns get a dot
    returned = ranges < ranges.max() - 1e-6 if ranges.size else ranges.astype(bool)
    ax.plot(hits[returned, 0], hits[returned, 1], linestyle="none", marker=".", markersize=1.4, color=SCAN_COLOR, zorder=9)
    ax.plot(*origin, marker="o", markersize=3, color=SCAN_COLOR, zorder=9)
    if step % data.n_poses != 0:
        # the agents where the scan saw them, so its shadows line up with discs
        for other in np.nonzero(data.active[step])[0]:
            color = agent_color(other, bool(data.is_robot[other]))
            ax.add_patch(Circle(data.position[step, other], data.radius[other], facecolor="none", edgecolor=color, linewidth=1.0, alpha=0.9, zorder=3))


def _legend(ax, data: EpisodeData, scan_label: str | None, collided: bool) -> None:
    handles = []
    if (data.present & ~data.is_robot).any():
        handles.append(Line2D([], [], color=agent_color(0, False), linewidth=1.8, label="human"))
    if (data.present & data.is_robot).any():
        handles.append(Line2D([], [], color=ROBOT_COLOR, linewidth=2.4, label="robot"))
    handles += [
        Line2D([], [], linestyle="none", marker="o", markersize=9, markerfacecolor="none", markeredgecolor="#555555", label="start"),
        Line2D([], [], linestyle="none", marker="o", markersize=9, markerfacecolor="#777777", markeredgecolor="#555555", label="end"),
        Line2D([], [], linestyle="none", marker="*", markersize=11, color="#555555", label="goal"),
        Line2D([], [], linestyle="none", marker="o", markersize=3, color="#555555", label="1 s"),
    ]
    if collided:
        handles.append(Line2D([], [], linestyle="none", marker="X", markersize=8, color=COLLISION_COLOR, label="collision"))
    if scan_label is not None:
        handles.append(Patch(facecolor=SCAN_COLOR, alpha=0.25, edgecolor=SCAN_COLOR, label=scan_label))
    # anchored below the axes with a pad in font units, so it clears the x label whatever the
    # axes' aspect ratio
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.0), borderaxespad=4.2, ncol=min(len(handles), 5), frameon=False, fontsize=8)


def plot_episode(
    rollout,
    path: str | os.PathLike | None = None,
    env_index: int = 0,
    scan_agent: int | None = None,
    ax=None,
    title: str | None = None,
    *,
    scan_step: int = 0,
    human_fov_deg: float = 110.0,
    dpi: int = 150,
):
    """Draws one episode top-down and optionally saves it as a PNG.

    Humans get one colour each, the robot is black. Each agent's disc is drawn with its true
    radius at the start (dashed, labelled with its index, ``R`` for the robot) and at the end
    (filled, with a heading tick); the path carries a dot per second; stars mark goals; red
    crosses mark collisions. Walls are dark segments. Axes are metres, equal scale.

    Args:
        rollout: TensorDict with batch ``[B, T]`` or ``[T]`` (e.g. ``env.rollout(...)``) holding
            ``("world", …)`` ``position``, ``goal``, ``radius``, ``walls``, ``active``, ``is_robot``
            (``heading`` and ``(G, "info", "collided")`` used when present).
        path: where to save the PNG (parent folders are created); ``None`` to only draw.
        env_index: which env of a ``[B, T]`` rollout.
        scan_agent: world index of an agent (humans ``0 … H−1``, robot ``H``) whose scan rays to
            draw at ``scan_step``, read from ``(G, "observation", "scan")``; ``None`` for no rays.
        ax: a Matplotlib ``Axes`` to draw on (for multi-panel figures); a new figure otherwise.
        title: axes title; defaults to the agent count and the episode length.
        scan_step: time index of the drawn scan.
        human_fov_deg: the humans' field of view the env used (for the ray directions).
        dpi: resolution of the saved PNG.

    Returns:
        matplotlib.figure.Figure: the figure drawn on.

    Example:
        >>> from torchrl_crowd.envs import CrowdEnv
        >>> from torchrl_crowd.render import plot_episode
        >>> env = CrowdEnv("circle_cross", num_envs=1, n_humans=5, seed=0, n_rays=90)
        >>> rollout = env.rollout(50)
        >>> figure = plot_episode(rollout, "episode.png", scan_agent=5)
    """
    data = episode_data(rollout, env_index)
    if not data.present.any():
        raise ValueError("the episode has no active agent to draw (every ('world', 'active') entry is False)")
    present = np.nonzero(data.present)[0]
    points = np.concatenate([data.position[:, present].reshape(-1, 2), data.goal[0, present]], axis=0)
    xlim, ylim = scene_limits(data.walls, points, margin=0.2 + float(data.radius[present].max()))
    if ax is None:
        # size the figure to the scene's aspect ratio: a corridor gets a wide, short figure
        aspect = (ylim[1] - ylim[0]) / (xlim[1] - xlim[0])
        figure = new_figure(6.4, float(np.clip(6.4 * aspect + 0.9, 3.2, 8.5)), dpi=dpi)
        ax = figure.add_subplot()
    else:
        figure = ax.figure
    last = data.last_active_pose()

    draw_walls(ax, data.walls)
    if scan_agent is not None:
        _draw_scan(ax, rollout, data, int(scan_agent), scan_step, env_index, human_fov_deg)
    for agent in present:
        label = "R" if data.is_robot[agent] else str(agent)
        _draw_agent(ax, data, agent, last[agent], label)
    collided = False
    if data.collided is not None:
        events = data.collided & data.present[None, :]
        if events.any():
            collided = True
            where = data.position[events]
            ax.plot(where[:, 0], where[:, 1], linestyle="none", marker="X", markersize=9, color=COLLISION_COLOR, markeredgecolor="white", markeredgewidth=0.8, zorder=10)

    style_axes(ax, xlim, ylim)
    if title is None:
        n_present_humans = int((data.present & ~data.is_robot).sum())
        robot = " + robot" if (data.present & data.is_robot).any() else ""
        title = f"{n_present_humans} humans{robot} · {(data.n_poses - 1) * data.dt:.1f} s"
    ax.set_title(title, fontsize=11)
    scan_label = None
    if scan_agent is not None:
        who = "robot" if data.is_robot[int(scan_agent)] else f"human {int(scan_agent)}"
        scan_label = f"{who} scan, t = {(scan_step % data.n_poses) * data.dt:.1f} s"
    _legend(ax, data, scan_label, collided)
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        figure.savefig(path, dpi=dpi)
    return figure


def render_frame(rollout, env_index: int = 0, *, title: str | None = None, dpi: int = 80) -> np.ndarray:
    """The picture of :func:`plot_episode` as pixels: an ``[H, W, 3]`` uint8 RGB array.

    For ``render()`` APIs (``CrowdEnv.render(mode="rgb_array")``, PettingZoo, gymnasium video
    recorders). A one-pose rollout ``[1]`` draws the scene at that instant.

    Args:
        rollout: as for :func:`plot_episode` (``[B, T]`` or ``[T]`` with the ``("world", …)`` keys).
        env_index: which env of a ``[B, T]`` rollout.
        title: axes title (default: that of :func:`plot_episode`).
        dpi: pixels per inch of the figure (its size in inches follows the scene's aspect ratio).
    """
    figure = plot_episode(rollout, env_index=env_index, title=title, dpi=dpi)
    figure.canvas.draw()
    return np.asarray(figure.canvas.buffer_rgba())[..., :3].copy()
