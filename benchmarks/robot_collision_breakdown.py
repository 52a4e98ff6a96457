"""What a robot ran into: a human or a wall, where, and after how long — per robot and Table II cell.

Table II counts a collision without saying with what. For each robot (zoo name or checkpoint) and
each cell (scenario, crowd), one batched rollout of ``--envs`` episodes (deterministic robot
actions, env seed 0, each env's first episode, the cell's time limit) and, at the step each episode
ends: the outcome (goal, collision with a human, collision with a wall, timeout), which walls were
hit (the nearest wall segment: north / south / east / west of the room's centre) and the robot's mean
position there, the mean time of the collisions, and how far the robot strays from the straight line
between its start and its goal (the largest distance before the episode ends, mean over the episodes
that reached the goal and over those that timed out: a robot that follows the walls to its goal strays
by about the room's half-width), and, for the collisions with a human, who closed in (the robot's and
the human's speed towards each other at the collision, and the share of those collisions where the
human's was the larger) and where the hit human came from (the share that started left of the robot's
start-goal line, the distance between the two starts, the human's own speed at the collision)::

    python benchmarks/robot_collision_breakdown.py dmca/proposed_3c runs/robot/dmca_sfm_c-s1/checkpoints/iter_000060.pt

A robot named ``untrained:RECIPE`` is that recipe's networks before training
(``RobotPolicy.untrained``): it drives straight ahead at half speed, or turns towards its goal with
``robot.goal_steer`` > 0 — the reference a trained robot must beat::

    python benchmarks/robot_collision_breakdown.py untrained:recipes/robot/dmca_sfm_c.yaml

The default cells are Table II's three circle_cross ones with CrowdNav's south start
(``--cells`` takes ``scenario:crowd`` pairs, e.g. ``square_cross:sfm_c``). A collision is put on
the wall when the robot's disc is within ``--touch`` m of a wall and farther from every human, on
a human otherwise.
"""

from __future__ import annotations

import argparse

import torch

CELLS = ("circle_cross:proposed_3c/circle_cross", "circle_cross:p_rl/circle_cross", "circle_cross:sfm_a")


#: outcome codes of :func:`classify_endings`
GOAL, HUMAN, WALL, TIMEOUT = range(4)
#: wall sides of :func:`classify_endings` (index into this string; -1: no wall hit)
SIDES = "NSEW"


def classify_endings(rollout, touch: float) -> dict[str, torch.Tensor]:
    """How each env's first episode of a robot rollout ended, and where.

    Args:
        rollout: ``[B, T]`` TensorDict of a robot env with ``("next", "robot", "info", "reached_goal" | "collided")``
            ``[B, T, 1, 1]`` and ``("next", "world", "position" [B, T, A, 2] | "radius" [B, T, A] |
            "walls" [B, T, W, 2, 2])``, the robot the last of the ``A`` agents.
        touch: a collision with the robot's disc this close (m) to a wall, and farther from every human, is the
            wall's.

    Returns:
        ``outcome`` [B] (``GOAL``, ``HUMAN``, ``WALL``, ``TIMEOUT``), ``step`` [B] (index of the ending step;
        ``T - 1`` for a timeout), ``side`` [B] (index into ``SIDES`` of the wall hit, -1 otherwise: the nearest
        wall segment, north/south/east/west of the room's centre) and ``position`` [B, 2] (the robot's there).
    """
    from torchrl_crowd.sim.geometry import point_segment_distance

    info = rollout["next", "robot", "info"]
    reached = info["reached_goal"][..., 0, 0]                               # [B, T]
    collided = info["collided"][..., 0, 0]
    ended = reached | collided
    any_end = ended.any(-1)
    steps = ended.shape[-1]
    step = torch.where(any_end, ended.float().argmax(-1), torch.full_like(any_end, steps - 1, dtype=torch.long))
    rows = torch.arange(ended.shape[0])
    world = rollout["next", "world"]
    position = world["position"][rows, step]                                # [B, A, 2]
    radius = world["radius"][rows, step]                                    # [B, A]
    walls = world["walls"][rows, step]                                      # [B, W, 2, 2]
    robot = position[:, -1:]
    wall_gap, nearest = (point_segment_distance(robot, walls)[:, 0] - radius[:, -1:]).min(-1)
    human_gap = ((position[:, :-1] - robot).norm(dim=-1) - radius[:, :-1] - radius[:, -1:]).amin(-1)
    hit = collided[rows, step] & any_end
    on_wall = hit & (wall_gap <= touch) & (human_gap > wall_gap)
    outcome = torch.full_like(step, TIMEOUT)
    outcome[reached[rows, step] & any_end & ~hit] = GOAL
    outcome[hit & ~on_wall] = HUMAN
    outcome[on_wall] = WALL
    segment = walls[rows, nearest]                                          # [B, 2, 2] the nearest wall
    middle, edge = segment.mean(1), segment[:, 1] - segment[:, 0]
    horizontal = edge[:, 0].abs() >= edge[:, 1].abs()                       # a north or south wall
    side = torch.where(horizontal, torch.where(middle[:, 1] >= 0, 0, 1), torch.where(middle[:, 0] >= 0, 2, 3))
    return {"outcome": outcome, "step": step, "side": torch.where(on_wall, side, -1), "position": robot[:, 0]}


def nearest_human(rollout, step: torch.Tensor) -> torch.Tensor:
    """``[B]`` index of the human whose disc is nearest the robot's at each episode's ending step.

    Args:
        rollout: ``[B, T]`` TensorDict with ``("next", "world", "position")`` ``[B, T, A, 2]`` and
            ``("next", "world", "radius")`` ``[B, T, A]``, the robot the last of the ``A`` agents.
        step: ``[B]`` index of each episode's ending step (:func:`classify_endings`).
    """
    rows = torch.arange(step.shape[0])
    world = rollout["next", "world"]
    position, radius = world["position"][rows, step], world["radius"][rows, step]       # [B, A, 2], [B, A]
    distance = (position[:, :-1] - position[:, -1:]).norm(dim=-1)
    return (distance - radius[:, :-1]).argmin(-1)


def closing_speeds(rollout, step: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Who closed in: at each ending step, the speeds (m/s) at which the robot and its nearest human moved
    towards each other.

    With ``n`` the unit vector from the robot to the nearest human (gap between the discs),
    ``robot = v_robot · n`` and ``human = -v_human · n``; a human that walked into a standing robot gives
    ``robot ≈ 0, human > 0``. A human crossing the robot's way side-on gives ``human ≈ 0`` however fast it
    walks (its speed is :func:`hit_human_start`'s ``speed``).

    Args:
        rollout: ``[B, T]`` TensorDict with ``("next", "world", "position" | "velocity")`` ``[B, T, A, 2]`` and
            ``("next", "world", "radius")`` ``[B, T, A]``, the robot the last of the ``A`` agents.
        step: ``[B]`` index of each episode's ending step (:func:`classify_endings`).

    Returns:
        ``(robot, human)``, each ``[B]``.
    """
    rows = torch.arange(step.shape[0])
    world = rollout["next", "world"]
    position, velocity = world["position"][rows, step], world["velocity"][rows, step]     # [B, A, 2]
    nearest = nearest_human(rollout, step)
    offset = position[rows, nearest] - position[:, -1]                                     # [B, 2] robot → human
    direction = offset / offset.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    robot = (velocity[:, -1] * direction).sum(-1)
    human = -(velocity[rows, nearest] * direction).sum(-1)
    return robot, human


def hit_human_start(rollout, step: torch.Tensor) -> dict[str, torch.Tensor]:
    """Where the nearest human at each ending step came from, and how fast it walked then.

    Args:
        rollout: ``[B, T]`` TensorDict with ``("world", "position" | "goal")`` ``[B, T, A, 2]`` and
            ``("next", "world", "position" | "velocity" | "radius")``, the robot the last of the ``A`` agents.
        step: ``[B]`` index of each episode's ending step (:func:`classify_endings`).

    Returns:
        ``left`` [B] (bool: the human started left of the robot's start-goal line, looking from the start
        towards the goal), ``start_distance`` [B] (m, between the two starts) and ``speed`` [B] (m/s, the
        human's at the ending step).
    """
    rows = torch.arange(step.shape[0])
    nearest = nearest_human(rollout, step)
    start, goal = rollout["world", "position"][:, 0], rollout["world", "goal"][:, 0, -1]   # [B, A, 2], [B, 2]
    along = goal - start[:, -1]
    offset = start[rows, nearest] - start[:, -1]
    left = along[:, 0] * offset[:, 1] - along[:, 1] * offset[:, 0] > 0
    speed = rollout["next", "world", "velocity"][rows, step, nearest].norm(dim=-1)
    return {"left": left, "start_distance": offset.norm(dim=-1), "speed": speed}


def route_offset(rollout, step: torch.Tensor) -> torch.Tensor:
    """``[B]`` the robot's largest distance (m) from the straight line between its start and its goal over
    the steps ``0..step`` of each env's first episode.

    Args:
        rollout: ``[B, T]`` TensorDict with ``("world", "position" | "goal")`` ``[B, T, A, 2]`` and
            ``("next", "world", "position")``, the robot the last of the ``A`` agents.
        step: ``[B]`` index of each episode's ending step (:func:`classify_endings`).
    """
    start, goal = rollout["world", "position"][:, 0, -1], rollout["world", "goal"][:, 0, -1]   # [B, 2]
    path = rollout["next", "world", "position"][:, :, -1]                                      # [B, T, 2]
    along = goal - start
    normal = torch.stack((-along[:, 1], along[:, 0]), -1) / along.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    offset = ((path - start.unsqueeze(1)) * normal.unsqueeze(1)).sum(-1).abs()                 # [B, T]
    inside = torch.arange(path.shape[1]).unsqueeze(0) <= step.unsqueeze(1)
    return torch.where(inside, offset, torch.zeros_like(offset)).amax(-1)


def rollout_cell(name: str, scenario: str, crowd: str, envs: int, n_humans: int):
    """One robot's batched rollout in one cell: ``(rollout [envs, T], dt)``, deterministic actions, env seed 0,
    the recipe's time limit (circle_cross with CrowdNav's south start)."""
    from torchrl_crowd.robots import RobotPolicy
    from torchrl_crowd.scenarios import get as get_scenario

    policy = RobotPolicy.load(name)
    options = {"robot_start": "south"} if scenario == "circle_cross" else {}
    env = policy.make_env(scenario=get_scenario(scenario, **options), crowd=crowd, n_humans=n_humans,
                          num_envs=envs, seed=0)
    torch.manual_seed(0)
    steps = int(round(policy.recipe.env.time_limit / policy.recipe.env.dt))
    with torch.no_grad():
        rollout = env.rollout(steps, policy, break_when_any_done=False)
    env.close()
    return rollout, policy.recipe.env.dt


def breakdown(name: str, scenario: str, crowd: str, rollout, dt: float, touch: float) -> dict:
    """Outcome shares and where the collisions happened, for one robot's rollout (:func:`rollout_cell`) in one
    cell."""
    ending = classify_endings(rollout, touch)
    envs = ending["outcome"].shape[0]
    outcome, step = ending["outcome"], ending["step"].float()
    on_wall, on_human = outcome == WALL, outcome == HUMAN
    offset = route_offset(rollout, ending["step"])
    robot_closing, human_closing = closing_speeds(rollout, ending["step"])
    hit_start = hit_human_start(rollout, ending["step"])
    counts = torch.bincount(ending["side"][on_wall], minlength=len(SIDES)).tolist()
    return {
        "robot": name, "cell": f"{scenario}:{crowd}", "episodes": envs,
        **{key: float((outcome == code).float().mean())
           for key, code in (("goal", GOAL), ("human", HUMAN), ("wall", WALL), ("timeout", TIMEOUT))},
        "wall_xy": tuple(ending["position"][on_wall].mean(0).tolist()) if bool(on_wall.any()) else None,
        "walls_hit": " ".join(f"{side} {count}" for side, count in zip(SIDES, counts) if count),
        "wall_time_s": float((step[on_wall].mean() + 1) * dt) if bool(on_wall.any()) else float("nan"),
        "human_time_s": float((step[on_human].mean() + 1) * dt) if bool(on_human.any()) else float("nan"),
        **{f"offset_{key}_m": float(offset[outcome == code].mean()) if bool((outcome == code).any()) else float("nan")
           for key, code in (("goal", GOAL), ("timeout", TIMEOUT))},
        **({"robot_closing_mps": float(robot_closing[on_human].mean()), "human_closing_mps": float(human_closing[on_human].mean()),
            "human_faster_share": float((human_closing[on_human] > robot_closing[on_human]).float().mean()),
            "hit_from_left_share": float(hit_start["left"][on_human].float().mean()),
            "hit_start_distance_m": float(hit_start["start_distance"][on_human].mean()),
            "hit_human_speed_mps": float(hit_start["speed"][on_human].mean())}
           if bool(on_human.any()) else {key: float("nan") for key in (
               "robot_closing_mps", "human_closing_mps", "human_faster_share", "hit_from_left_share",
               "hit_start_distance_m", "hit_human_speed_mps")}),
    }


OUTCOME_WORDS = ("at the goal", "hit a human", "hit a wall", "timed out")


def short_label(name: str) -> str:
    """A figure label for a robot name: a zoo name as it is, a checkpoint as ``RUN_DIR@FILE`` (``dmca_x-s0@iter_000060``)."""
    from pathlib import Path

    path = Path(name)
    if path.suffix == ".pt" and path.parent.name == "checkpoints":
        return f"{path.parent.parent.name}@{path.stem}"
    return path.name if path.is_dir() else name


def plot_episode_grid(rollouts: dict[str, tuple[object, float]], touch: float, episodes: int, path: str) -> list[int]:
    """The same episodes (same starts) for each robot, one row per robot: the first ``episodes`` episodes in which
    the first robot hit a human, each drawn up to that robot's own ending step. Returns the env indices drawn.

    Args:
        rollouts: robot label → ``(rollout, dt)`` of :func:`rollout_cell`: its ``[B, T]`` rollout of one cell (the
            same env seed for every robot) and its step length (s).
        touch: as :func:`classify_endings`.
        episodes: columns of the grid.
        path: PNG to write.
    """
    from matplotlib.figure import Figure

    from torchrl_crowd.render.episode_plot import plot_episode

    endings = {label: classify_endings(rollout, touch) for label, (rollout, _) in rollouts.items()}
    first = next(iter(endings.values()))
    chosen = torch.nonzero(first["outcome"] == HUMAN).flatten()[:episodes].tolist()
    if not chosen:
        raise SystemExit("--figure: the first robot hit no human in the first cell; nothing to draw")
    figure = Figure(figsize=(3.6 * len(chosen), 3.9 * len(rollouts)), dpi=90)
    axes = figure.subplots(len(rollouts), len(chosen), squeeze=False)
    for row, (label, (rollout, dt)) in enumerate(rollouts.items()):
        for column, env_index in enumerate(chosen):
            step = int(endings[label]["step"][env_index])
            outcome = OUTCOME_WORDS[int(endings[label]["outcome"][env_index])]
            ax = axes[row, column]
            plot_episode(rollout[:, : step + 1], env_index=env_index, ax=ax, title=f"{label}: {outcome}, {(step + 1) * dt:.1f} s")
            if ax.get_legend() is not None:
                ax.get_legend().remove()
            ax.title.set_fontsize(9)
    figure.tight_layout()
    figure.savefig(path)
    return chosen


def _number(value: float, digits: int) -> str:
    """``value`` to ``digits`` decimals, a dash for NaN (no such episode)."""
    return "–" if value != value else f"{value:.{digits}f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("robots", nargs="+", help="robot zoo names (e.g. dmca/sfm_c), checkpoint paths or untrained:RECIPE")
    parser.add_argument("--cells", nargs="+", default=list(CELLS), help="scenario:crowd pairs")
    parser.add_argument("--envs", type=int, default=100, help="episodes per robot and cell")
    parser.add_argument("--n-humans", type=int, default=4)
    parser.add_argument("--touch", type=float, default=0.02, help="m: a collision this close to a wall is the wall's")
    parser.add_argument("--figure", default=None, help="PNG: the first cell's episodes where the first robot hit a human, "
                                                       "one row per robot (same starts)")
    parser.add_argument("--figure-episodes", type=int, default=4, help="columns of --figure")
    parser.add_argument("--labels", nargs="+", default=None, help="row labels of --figure, one per robot")
    args = parser.parse_args()
    torch.set_num_threads(1)
    cells = []
    for cell in args.cells:
        scenario, sep, crowd = cell.partition(":")
        if not sep or not scenario or not crowd:
            parser.error(f"--cells: {cell!r} is not scenario:crowd (e.g. circle_cross:sfm_a)")
        cells.append((scenario, crowd))
    if args.labels is not None and len(args.labels) != len(args.robots):
        parser.error(f"--labels: {len(args.labels)} labels for {len(args.robots)} robots; give one per robot")
    print("robot | cell | goal | human collision | wall collision | timeout | walls hit (episodes) | "
          "mean wall-hit position (x, y) [m] | "
          "mean time of wall / human hits [s] | off the start-goal line, goal / timeout episodes [m] | "
          "human hits: robot / human closing speed [m/s] | human hits where the human closed faster | "
          "human hits by a human that started left of the robot's line | hit human: start distance [m] / speed [m/s]")
    print("---|---|---|---|---|---|---|---|---|---|---|---|---|---")
    labels = args.labels or [short_label(name) for name in args.robots]
    kept = {}
    for name, label in zip(args.robots, labels):
        for index, (scenario, crowd) in enumerate(cells):
            rollout, dt = rollout_cell(name, scenario, crowd, args.envs, args.n_humans)
            if args.figure and index == 0:
                kept[label] = (rollout, dt)
            r = breakdown(name, scenario, crowd, rollout, dt, args.touch)
            where = "–" if r["wall_xy"] is None else f"({r['wall_xy'][0]:+.2f}, {r['wall_xy'][1]:+.2f})"
            print(f"{r['robot']} | {r['cell']} | {r['goal']:.2f} | {r['human']:.2f} | {r['wall']:.2f} | "
                  f"{r['timeout']:.2f} | {r['walls_hit'] or '–'} | {where} | {_number(r['wall_time_s'], 1)} / {_number(r['human_time_s'], 1)} | "
                  f"{_number(r['offset_goal_m'], 2)} / {_number(r['offset_timeout_m'], 2)} | "
                  f"{_number(r['robot_closing_mps'], 2)} / {_number(r['human_closing_mps'], 2)} | {_number(r['human_faster_share'], 2)} | "
                  f"{_number(r['hit_from_left_share'], 2)} | {_number(r['hit_start_distance_m'], 2)} / {_number(r['hit_human_speed_mps'], 2)}",
                  flush=True)
    if args.figure:
        chosen = plot_episode_grid(kept, args.touch, args.figure_episodes, args.figure)
        print(f"wrote {args.figure}: envs {chosen} of {cells[0][0]}:{cells[0][1]}")


if __name__ == "__main__":
    main()
