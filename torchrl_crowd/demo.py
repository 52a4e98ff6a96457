"""One simulated crowd episode and its summary: what ``torchrl-crowd demo`` and ``torchrl-crowd render`` show.

:func:`run_episode` steps a :class:`~torchrl_crowd.envs.CrowdEnv` with a crowd model for the humans
and a simple or trained robot policy until every env is done; :func:`episode_metrics` summarises
it; :func:`straight_to_goal_actions` is the steering of the goal-seeking robot. The command line is
:mod:`torchrl_crowd._cli.demo`.
"""
from __future__ import annotations

import math
import time

import torch
from tensordict import TensorDictBase

__all__ = ["straight_to_goal_actions", "run_episode", "episode_metrics"]


def straight_to_goal_actions(world: TensorDictBase) -> torch.Tensor:
    """Normalised unicycle actions steering every agent straight at its goal.

    The env turns first (``θ ← θ + ω·dt``) and then moves along the new heading, so each agent
    turns as far as ``ω_max·dt`` allows and walks at ``v_pref`` times the cosine of the heading
    error left after the turn (zero beyond 90°), slowing down so as not to overshoot its goal.

    Args:
        world: the ``"world"`` sub-TensorDict, batch ``[B]``: ``position`` ``[B, A, 2]``,
            ``goal`` ``[B, A, 2]``, ``heading``, ``v_pref``, ``omega_max`` ``[B, A]``, ``dt`` ``[B, 1]``.

    Returns:
        ``[B, A, 2]`` actions ``(v / v_pref ∈ [0, 1], ω / ω_max ∈ [−1, 1])``.
    """
    to_goal = world["goal"] - world["position"]
    distance = torch.linalg.vector_norm(to_goal, dim=-1)
    error = torch.atan2(to_goal[..., 1], to_goal[..., 0]) - world["heading"]
    error = torch.atan2(torch.sin(error), torch.cos(error))
    max_turn = world["omega_max"] * world["dt"]
    turn = torch.clamp(error / max_turn, -1.0, 1.0)
    remaining = error - turn * max_turn
    no_overshoot = torch.clamp(distance / (world["v_pref"] * world["dt"]), max=1.0)
    speed = torch.clamp(torch.cos(remaining), min=0.0) * no_overshoot
    return torch.stack((speed, turn), dim=-1)


def _human_policy(humans, n_humans: int):
    """``(name, model or None, td -> [B, H, 2] human actions)`` for ``humans``.

    ``humans`` is ``"straight"``, a crowd name (``"orca"``, ``"sfm_c"``, a zoo model such as
    ``"proposed_3c/square_cross"``) or a crowd model (a TensorDict policy writing
    ``("humans", "action")``, e.g. from ``torchrl_crowd.crowds.get``).
    """
    if isinstance(humans, str) and humans != "straight":
        from torchrl_crowd.robots import resolve_crowd

        humans = resolve_crowd(humans)  # a rule-based name or a zoo crowd; a clear ValueError otherwise
    if isinstance(humans, str):
        return "straight", None, lambda td: straight_to_goal_actions(td["world"])[:, :n_humans]
    if not callable(humans):
        raise TypeError(f"humans must be 'orca', 'straight' or a callable crowd model, got {type(humans).__name__}")
    return type(humans).__name__, humans, lambda td: humans(td)["humans", "action"]


def run_episode(env, humans="orca", robot: str = "goal", max_steps: int | None = None, progress: bool = True):
    """Runs one episode of every env in ``env`` until the root ``done`` or ``max_steps``.

    Args:
        env: a :class:`~torchrl_crowd.envs.CrowdEnv`.
        humans: ``"orca"``, ``"straight"`` or a crowd model (TensorDict policy writing
            ``("humans", "action")``; a stateful one gets ``reset`` at the start, as
            :class:`~torchrl_crowd.transforms.CrowdDriver` does).
        robot: ``"goal"`` (straight to its goal), ``"random"`` (uniform random actions) or a robot
            policy writing ``("robot", "action")`` (e.g. a :class:`~torchrl_crowd.robots.RobotPolicy`;
            the env must then carry the inputs it reads, see :meth:`RobotPolicy.make_demo_env`).
        max_steps: step cap; defaults to the env's time limit.
        progress: print a line every simulated second.

    Returns:
        ``(rollout [B, T] TensorDict, info dict with "steps", "sim_seconds", "humans")``.
    """
    from torchrl.envs.utils import step_mdp

    if not callable(robot) and robot not in ("goal", "random"):
        raise ValueError(f"robot must be 'goal', 'random' or a robot policy, got {robot!r}")
    n_humans = env.n_humans
    humans_used, model, human_actions = _human_policy(humans, n_humans)
    if max_steps is None:
        max_steps = int(math.ceil(env.time_limit / env.dt))
    steps_per_second = max(1, int(round(1.0 / env.dt)))
    td = env.reset()
    if model is not None and hasattr(model, "reset"):
        td = model.reset(td, torch.ones(env.batch_size, dtype=torch.bool, device=env.device))
    frames, sim_seconds = [], 0.0
    arrived = {group: None for group in env.group_names}  # [B, n, 1] bool, reached at some step
    for step in range(max_steps):
        if env.has_robot and robot == "random":
            td.update(env.action_spec.rand())
        if n_humans:
            td.set(("humans", "action"), human_actions(td))
        if env.has_robot and callable(robot):
            td = robot(td)
        elif env.has_robot and robot == "goal":
            td.set(("robot", "action"), straight_to_goal_actions(td["world"])[:, n_humans:])
        start = time.perf_counter()
        td = env.step(td)
        sim_seconds += time.perf_counter() - start
        frames.append(td.clone())
        for group in env.group_names:
            event = td["next", group, "info", "reached_goal"]
            arrived[group] = event if arrived[group] is None else arrived[group] | event
        if progress and (step + 1) % steps_per_second == 0:
            reached = sum(int(flags.sum()) for flags in arrived.values())
            print(f"  t = {(step + 1) * env.dt:5.1f} s   agents at their goal so far: {reached}", flush=True)
        if bool(td["next", "done"].all()):
            break
        td = step_mdp(td, reward_keys=env.reward_keys, done_keys=env.done_keys, action_keys=env.action_keys)
    rollout = torch.stack(frames, dim=1)
    return rollout, {"steps": len(frames), "sim_seconds": sim_seconds, "humans": humans_used}


def episode_metrics(rollout, env) -> dict:
    """Summary of env 0 of a ``[B, T]`` rollout: success, collisions, minimum separation.

    Args:
        rollout: ``[B, T]`` rollout from :func:`run_episode`.
        env: the env that produced it.

    Returns:
        dict of plain floats, ints and bools (JSON-ready).
    """
    episode = rollout[0]
    metrics: dict = {"steps": int(episode.batch_size[0]), "episode_seconds": round(episode.batch_size[0] * env.dt, 3)}
    for group in env.group_names:
        info = episode["next", group, "info"]
        reached = info["reached_goal"].any(dim=0).squeeze(-1)  # [n]
        collided = info["collided"].any(dim=0).squeeze(-1)
        # separation only while the agent is in the scene (an agent that left reads max_range)
        active = episode[group, "info", "active"].squeeze(-1) if (group, "info", "active") in episode.keys(True) else None
        separation = info["min_separation"].squeeze(-1)
        if active is not None:
            separation = torch.where(active, separation, torch.full_like(separation, math.inf))
        metrics[group] = {
            "agents": int(reached.numel()),
            "reached_goal": int(reached.sum()),
            "collided": int(collided.sum()),
            "min_separation_m": round(float(separation.min()), 4),
        }
    if env.has_robot:
        robot = metrics["robot"]
        metrics["robot_success"] = bool(robot["reached_goal"] == 1 and robot["collided"] == 0)
        hit = episode["next", "robot", "info", "reached_goal"][:, 0, 0]
        metrics["robot_time_to_goal_s"] = round((int(hit.nonzero()[0]) + 1) * env.dt, 3) if bool(hit.any()) else None
    metrics["collisions"] = sum(metrics[g]["collided"] for g in env.group_names)
    metrics["min_separation_m"] = min(metrics[g]["min_separation_m"] for g in env.group_names)
    return metrics


def __getattr__(name: str):
    # the command is torchrl_crowd._cli.demo; `torchrl_crowd.demo.main` still imports
    if name == "main":
        from torchrl_crowd._cli.demo import main

        return main
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
