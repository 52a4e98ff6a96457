"""One step of the crowd's physics as a pure tensor function: motion, swept collisions, goals, reward, endings.

:class:`~torchrl_crowd.envs.CrowdEnv` validates the actions, calls :func:`advance` and packs what it
returns into TensorDicts. Keeping the step a function of tensors (no env object, no TensorDict)
makes it testable on its own and lets ``torch.compile`` fuse it (``CrowdEnv(compile_step=...)``, opt-in:
on the measured CPUs no faster, ``docs/benchmarks.md``). Eager, the exact swept tests are gathered on
the few close agents and pairs; with ``StepConfig(dense=True)`` (the compiled step) they run on every
agent and pair (no data-dependent shape, no host synchronisation on a GPU), bitwise the same eagerly.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..sim.geometry import (pairwise_surface_distance, point_segment_distance, swept_disc_contacts,
                            swept_disc_segment_contact, wrap_angle)
from ..sim.kinematics import holonomic_step, unicycle_step

__all__ = ["StepConfig", "advance", "move", "resolve", "reward_terms", "REWARD_COLUMNS"]

#: the rows of :func:`advance`'s ``reward_table`` ``[8, A]``: the :class:`~torchrl_crowd.envs.RewardParams`
#: fields, per agent (the robot's or the humans' values)
REWARD_COLUMNS = ("goal", "collision", "comfort_distance", "progress_weight", "discomfort_weight", "time_penalty",
                  "turn_penalty", "detour_penalty")


@dataclass(frozen=True)
class StepConfig:
    """The constants of a step (Python values: a compiled step specialises on them).

    Attributes:
        dt: s. goal_tolerance: m. max_range: m, cap of the reported ``min_separation``.
        n_holonomic: the first ``n_holonomic`` agents (the humans) move holonomically; 0 for none.
        on_done: ``"leave"``, ``"stop"`` or ``"new_goal"`` (see :class:`~torchrl_crowd.envs.CrowdEnv`).
        charges_turns, charges_detours: whether a reward charges the turn / detour cost (the step
            measures heading changes and step lengths only then).
        weight_terms: per-agent reward-weight groups of terms (``CrowdEnv.reward_weight_terms``).
        dense: run the exact swept tests on every agent and pair (for a compiled step).
    """

    dt: float
    goal_tolerance: float
    max_range: float
    n_holonomic: int
    on_done: str
    charges_turns: bool
    charges_detours: bool
    weight_terms: tuple[tuple[str, ...], ...]
    dense: bool = False


def reward_terms(config: StepConfig, reward_table, collided, reached, progress, min_sep, moving, weights,
                 turned, walked) -> dict[str, torch.Tensor]:
    """Weighted terms of eq. (1)–(2), each ``[B, A]``; they sum to ``r_main``.

    Args:
        config: the step's constants (``dt``, ``weight_terms``).
        reward_table: ``[8, A]`` reward parameters per agent (rows :data:`REWARD_COLUMNS`).
        collided, reached, moving: ``[B, A]`` bool; progress: ``[B, A]`` m closer to the goal;
        min_sep: ``[B, A]`` m, surface distance to the nearest other agent.
        weights: ``[B, A, K]`` per-agent weights of the groups ``config.weight_terms`` (CCP's w_g, w_ca), or ``None``.
        turned, walked: ``[B, A]`` heading change (rad) and step length (m), for the turn penalty ``c_ω``
            and the detour penalty ``c_p``; ``None`` where no reward charges them.

    Returns:
        ``{"goal", "collision", "progress", "discomfort"}`` → ``[B, A]``; the effort costs (time, turn,
        detour) are in ``"progress"``.
    """
    r_goal, r_coll, d_comf, a1, a2, c_t, c_turn, c_detour = reward_table.unbind(0)  # [A] each
    costs = c_t * config.dt  # the optional effort costs, charged with the progress
    if turned is not None:
        costs = costs + c_turn * turned
    if walked is not None:
        costs = costs + c_detour * (walked - progress).clamp_min(0.0)
    shaping = moving & ~collided & ~reached
    zero = torch.zeros_like(progress)
    discomfort = torch.where(min_sep < d_comf, min_sep - d_comf, zero)
    terms = {
        "goal": torch.where(reached, r_goal.expand_as(zero), zero),
        "collision": torch.where(collided, r_coll.expand_as(zero), zero),
        "progress": torch.where(shaping, a1 * progress - costs, zero),
        "discomfort": torch.where(shaping, a2 * discomfort, zero),
    }
    if weights is not None:
        for k, names in enumerate(config.weight_terms):
            for name in names:
                terms[name] = terms[name] * weights[..., k]
    return terms


def move(config: StepConfig, state: dict[str, torch.Tensor], speed: torch.Tensor, turn: torch.Tensor,
         holo: torch.Tensor, wall_distance=point_segment_distance) -> dict[str, torch.Tensor]:
    """The first half of :func:`advance`: integrate the motion and stop the agents that touch a wall.

    Returns:
        dict of ``"pos"`` / ``"vel"`` ``[B, A, 2]``, ``"heading"`` ``[B, A]`` after the step, and
        ``"moving"``, ``"hit_wall"``, ``"stopped"`` ``[B, A]`` bool and ``"wall_fraction"`` ``[B, A]``
        (the part of the move done at the first wall contact, 1 without one).
    """
    start, heading_before, radius, walls = state["pos"], state["heading"], state["radius"], state["walls"]
    moving = state["present"] & ~(state["terminated"] | state["truncated"])  # [B, A] agents still in their episode
    pos, heading, vel = unicycle_step(start, heading_before, speed, turn, config.dt)
    if config.n_holonomic:
        h = slice(0, config.n_holonomic)
        hp, hh, hv = holonomic_step(start[:, h], heading_before[:, h], holo[:, h], config.dt)
        pos, heading, vel = (torch.cat((held, rest[:, h.stop:]), dim=1)
                             for held, rest in ((hp, pos), (hh, heading), (hv, vel)))
    m2 = moving.unsqueeze(-1)
    pos = torch.where(m2, pos, start)
    vel = torch.where(m2, vel, torch.zeros_like(vel))
    # collisions are tested along the whole straight move of the step (swept discs), so no step
    # length lets an agent pass through a wall or another agent unflagged. An agent touching a
    # wall stops at the contact point; steps without contact keep their end position as is.
    at_wall = wall_distance(pos, walls) if walls.shape[1] else None
    hit_wall, wall_fraction = swept_disc_segment_contact(start, pos, radius, walls, at_wall, dense=config.dense)
    stopped = moving & hit_wall
    pos = torch.where(stopped.unsqueeze(-1), start + wall_fraction.unsqueeze(-1) * (pos - start), pos)
    vel = torch.where(stopped.unsqueeze(-1), wall_fraction.unsqueeze(-1) * vel, vel)
    heading = torch.where(moving, heading, heading_before)
    return {"pos": pos, "vel": vel, "heading": heading, "moving": moving, "hit_wall": hit_wall, "stopped": stopped,
            "wall_fraction": wall_fraction}


def resolve(config: StepConfig, state: dict[str, torch.Tensor], moved: dict[str, torch.Tensor],
            reward_table: torch.Tensor, weights: torch.Tensor | None,
            surface_distance=pairwise_surface_distance) -> dict[str, torch.Tensor]:
    """The second half of :func:`advance`: agent contacts, goals, reward and endings after :func:`move`.

    Returns:
        :func:`advance`'s dict.
    """
    start, heading_before, goal = state["pos"], state["heading"], state["goal"]
    present, active = state["present"], state["active"]
    terminated, truncated = state["terminated"], state["truncated"]
    pos, heading, moving, stopped = moved["pos"], moved["heading"], moved["moving"], moved["stopped"]
    wall_fraction, radius = moved["wall_fraction"], state["radius"]
    steps = state["steps"] + 1

    # collisions: with present obstacles (active agents, closest approach during the step) and walls
    contact, surface = swept_disc_contacts(start, pos, radius, active,
                                           torch.where(stopped, wall_fraction, torch.ones_like(wall_fraction)),
                                           surface=surface_distance(pos, radius, active), dense=config.dense)
    collided = moving & (contact.any(-1) | moved["hit_wall"])
    dist_before = torch.linalg.vector_norm(goal - start, dim=-1)
    dist_after = torch.linalg.vector_norm(goal - pos, dim=-1)
    reached = moving & ~collided & (dist_after < config.goal_tolerance)

    min_sep = surface.amin(-1).clamp_max(config.max_range)
    turned = wrap_angle(heading - heading_before).abs() if config.charges_turns else None
    walked = torch.linalg.vector_norm(pos - start, dim=-1) if config.charges_detours else None
    terms = reward_terms(config, reward_table, collided, reached, dist_before - dist_after, min_sep, moving,
                          weights, turned, walked)

    # episode bookkeeping
    timeout = (steps >= state["max_steps"]).unsqueeze(-1)
    new_start = state["start"]
    if config.on_done == "new_goal":
        turn_back = reached.unsqueeze(-1)
        goal, new_start = torch.where(turn_back, new_start, goal), torch.where(turn_back, goal, new_start)
        finished = collided
    else:
        finished = collided | reached
    terminated = terminated | finished | ~present
    truncated = truncated | (timeout & ~terminated)
    if config.on_done == "leave":
        active = active & ~finished
    out = {"pos": pos, "vel": moved["vel"], "heading": heading, "steps": steps, "goal": goal, "start": new_start,
           "active": active, "terminated": terminated, "truncated": truncated, "reached": reached,
           "collided": collided, "min_sep": min_sep}
    out.update({f"reward_{name}": value for name, value in terms.items()})
    return out


def advance(config: StepConfig, state: dict[str, torch.Tensor], speed: torch.Tensor, turn: torch.Tensor,
            holo: torch.Tensor, reward_table: torch.Tensor, weights: torch.Tensor | None,
            wall_distance=point_segment_distance, surface_distance=pairwise_surface_distance) -> dict[str, torch.Tensor]:
    """One step of every env: :func:`move`, then :func:`resolve`.

    Args:
        config: the step's constants.
        state: ``"pos"`` ``[B, A, 2]``, ``"heading"`` ``[B, A]``, ``"goal"`` / ``"start"`` ``[B, A, 2]``,
            ``"radius"`` ``[B, A]``, ``"present"`` / ``"active"`` / ``"terminated"`` / ``"truncated"``
            ``[B, A]`` bool, ``"steps"`` ``[B]`` long, ``"max_steps"`` ``[B]`` long (or a 0-d tensor),
            ``"walls"`` ``[B, W, 2, 2]``.
        speed, turn: ``[B, A]`` m/s and rad/s (unicycle command). holo: ``[B, A, 2]`` m/s, the
            holonomic agents' world velocity.
        reward_table: ``[8, A]``, the reward parameters of every agent (rows :data:`REWARD_COLUMNS`).
        weights: ``[B, A, K]`` per-agent reward weights, or ``None``.
        wall_distance, surface_distance: the end-of-step distance kernels
            (:func:`~torchrl_crowd.sim.point_segment_distance`,
            :func:`~torchrl_crowd.sim.pairwise_surface_distance`, or compiled versions of them).

    Returns:
        dict of the new ``"pos"``, ``"vel"``, ``"heading"``, ``"steps"``, ``"goal"``, ``"start"``,
        ``"active"``, ``"terminated"``, ``"truncated"`` and the step's ``"reached"``, ``"collided"``,
        ``"min_sep"`` ``[B, A]`` (surface distance to the nearest other active agent, capped at
        ``max_range``) and ``"reward_<term>"`` ``[B, A]`` for the four terms of eq. (1)–(2).
    """
    moved = move(config, state, speed, turn, holo, wall_distance)
    return resolve(config, state, moved, reward_table, weights, surface_distance)
