"""Reference ORCA: the row-subset formulation the batched solver replaced, kept to check it against.

Each linear-program step here re-optimises only the agents whose result violates the line
(``nonzero`` + ``index_copy``), exactly RVO2's control flow; ``torchrl_crowd.crowds.orca`` runs every
agent through every step with masks instead. tests/test_crowds_orca.py compares the two on random
scenes.
"""


from __future__ import annotations

import torch
from tensordict import TensorDictBase

from torchrl_crowd.crowds.base import (  # noqa: I001
    CrowdModel,
    check_positive,
    check_positive_int,
    det2,
    dot2,
    goal_velocity,
    wrap_angle,
)

#: RVO2's ``RVO_EPSILON``.
RVO_EPSILON = 1e-5
_INF = float("inf")


def _left_normal(direction: torch.Tensor) -> torch.Tensor:
    """``(−d.y, d.x)``: the direction rotated by +90° ``[..., 2]``."""
    return torch.stack((-direction[..., 1], direction[..., 0]), dim=-1)


def _right_normal(direction: torch.Tensor) -> torch.Tensor:
    """``(d.y, −d.x)``: the direction rotated by −90° ``[..., 2]``."""
    return torch.stack((direction[..., 1], -direction[..., 0]), dim=-1)


def _normalize(vector: torch.Tensor) -> torch.Tensor:
    """Unit vectors ``[..., 2]``; zero vectors stay zero instead of becoming NaN."""
    length = vector.norm(dim=-1, keepdim=True)
    return vector / length.clamp_min(1e-12)


def _leg_directions(relative_position, dist_sq, radius, leg):
    """Left and right tangent directions from the agent to a disc (RVO2's leg formulas).

    Args:
        relative_position: ``[..., 2]`` centre of the disc minus the agent position.
        dist_sq: ``[...]`` squared distance.
        radius: ``[...]`` disc radius.
        leg: ``[...]`` tangent length ``sqrt(dist_sq − radius²)``.

    Returns:
        ``(left [..., 2], right [..., 2])`` unit directions.
    """
    x, y = relative_position[..., 0], relative_position[..., 1]
    left = torch.stack((x * leg - y * radius, x * radius + y * leg), dim=-1) / dist_sq.unsqueeze(-1)
    right = torch.stack((x * leg + y * radius, -x * radius + y * leg), dim=-1) / dist_sq.unsqueeze(-1)
    return left, right


# ------------------------------------------------------------------------------ half-planes
def agent_half_planes(
    relative_position: torch.Tensor,
    relative_velocity: torch.Tensor,
    velocity: torch.Tensor,
    combined_radius: torch.Tensor,
    time_horizon: torch.Tensor,
    time_step: torch.Tensor,
):
    """ORCA half-planes induced by neighbouring agents (RVO2 ``Agent::computeNewVelocity``).

    Args:
        relative_position: ``[N, K, 2]`` neighbour position minus own position (m).
        relative_velocity: ``[N, K, 2]`` own velocity minus neighbour velocity (m/s).
        velocity: ``[N, 2]`` own current velocity (m/s).
        combined_radius: ``[N, K]`` sum of radii (m).
        time_horizon: ``[N]`` s.
        time_step: ``[N]`` s, horizon used when the discs already overlap.

    Returns:
        ``(point [N, K, 2], direction [N, K, 2])``: velocities left of ``direction`` through
        ``point`` are permitted.
    """
    inv_horizon = (1.0 / time_horizon).unsqueeze(-1)
    inv_step = (1.0 / time_step).unsqueeze(-1)
    dist_sq = dot2(relative_position, relative_position)
    radius_sq = combined_radius * combined_radius
    overlapping = dist_sq <= radius_sq

    # Not overlapping: project on the cut-off circle or on the nearest leg of the truncated cone.
    w = relative_velocity - inv_horizon.unsqueeze(-1) * relative_position
    w_length_sq = dot2(w, w)
    dot_product_1 = dot2(w, relative_position)
    on_cutoff = (dot_product_1 < 0) & (dot_product_1 * dot_product_1 > radius_sq * w_length_sq)
    w_length = w_length_sq.sqrt()
    unit_w = w / w_length.clamp_min(1e-12).unsqueeze(-1)
    cutoff_direction = _right_normal(unit_w)
    cutoff_u = (combined_radius * inv_horizon - w_length).unsqueeze(-1) * unit_w

    leg = (dist_sq - radius_sq).clamp_min(0.0).sqrt()
    safe_dist_sq = torch.where(overlapping, torch.ones_like(dist_sq), dist_sq)
    left_leg, right_leg = _leg_directions(relative_position, safe_dist_sq, combined_radius, leg)
    on_left_leg = det2(relative_position, w) > 0
    leg_direction = torch.where(on_left_leg.unsqueeze(-1), left_leg, -right_leg)
    leg_u = dot2(relative_velocity, leg_direction).unsqueeze(-1) * leg_direction - relative_velocity

    # Overlapping: resolve the overlap within one time step.
    w_step = relative_velocity - inv_step.unsqueeze(-1) * relative_position
    w_step_length = w_step.norm(dim=-1)
    unit_w_step = w_step / w_step_length.clamp_min(1e-12).unsqueeze(-1)
    step_direction = _right_normal(unit_w_step)
    step_u = (combined_radius * inv_step - w_step_length).unsqueeze(-1) * unit_w_step

    direction = torch.where(
        overlapping.unsqueeze(-1),
        step_direction,
        torch.where(on_cutoff.unsqueeze(-1), cutoff_direction, leg_direction),
    )
    u = torch.where(
        overlapping.unsqueeze(-1), step_u, torch.where(on_cutoff.unsqueeze(-1), cutoff_u, leg_u)
    )
    # Reciprocity: each agent takes half of the responsibility.
    point = velocity.unsqueeze(-2) + 0.5 * u
    return point, direction


def wall_half_planes(
    first_point: torch.Tensor,
    second_point: torch.Tensor,
    position: torch.Tensor,
    velocity: torch.Tensor,
    radius: torch.Tensor,
    time_horizon_obst: torch.Tensor,
):
    """ORCA half-planes of wall segments seen from the side where the agent is (two-vertex obstacles).

    The segment is oriented ``first_point → second_point`` with the agent on its right, like the
    obstacle edges RVO2 lets an agent see. Both vertices are convex. The "already covered" test
    is applied by the caller, since it depends on the previously built lines.

    Args:
        first_point: ``[N, W, 2]`` RVO2's ``obstacle1`` (m).
        second_point: ``[N, W, 2]`` ``obstacle2`` (m).
        position: ``[N, 2]`` agent position (m).
        velocity: ``[N, 2]`` agent velocity (m/s).
        radius: ``[N]`` agent radius (m).
        time_horizon_obst: ``[N]`` s.

    Returns:
        ``(point [N, W, 2], direction [N, W, 2], created [N, W] bool)``; ``created`` is false
        where RVO2 adds no line (collision with a vertex seen from behind, projection on a
        foreign leg).
    """
    inv_horizon = (1.0 / time_horizon_obst)[:, None]  # [N, 1]
    r = radius[:, None]
    pos = position[:, None, :]
    vel = velocity[:, None, :]
    unit_dir = _normalize(second_point - first_point)  # obstacle1.unitDir; obstacle2.unitDir = −unit_dir
    rel_1 = first_point - pos
    rel_2 = second_point - pos
    dist_sq_1 = dot2(rel_1, rel_1)
    dist_sq_2 = dot2(rel_2, rel_2)
    radius_sq = r * r
    obstacle_vector = second_point - first_point
    s = dot2(-rel_1, obstacle_vector) / dot2(obstacle_vector, obstacle_vector).clamp_min(1e-12)
    closest = -rel_1 - s.unsqueeze(-1) * obstacle_vector
    dist_sq_line = dot2(closest, closest)

    zeros2 = torch.zeros_like(rel_1)
    # Collisions (the agent's disc already touches the wall).
    hit_left_vertex = (s < 0) & (dist_sq_1 <= radius_sq)
    hit_right_vertex = (s > 1) & (dist_sq_2 <= radius_sq) & ~hit_left_vertex
    hit_segment = (s >= 0) & (s < 1) & (dist_sq_line <= radius_sq) & ~hit_left_vertex & ~hit_right_vertex
    # Right vertex hit: RVO2 adds a line only if the vertex is convex and seen from its outside.
    right_vertex_visible = det2(rel_2, -unit_dir) >= 0
    collision_direction = torch.where(
        hit_left_vertex.unsqueeze(-1),
        _normalize(_left_normal(rel_1)),
        torch.where(hit_right_vertex.unsqueeze(-1), _normalize(_left_normal(rel_2)), -unit_dir),
    )
    colliding = hit_left_vertex | hit_right_vertex | hit_segment
    collision_created = hit_left_vertex | hit_segment | (hit_right_vertex & right_vertex_visible)

    # No collision: the velocity obstacle is bounded by two legs and a cut-off line (or circle).
    only_left_vertex = (s < 0) & (dist_sq_line <= radius_sq)
    only_right_vertex = (s > 1) & (dist_sq_line <= radius_sq) & ~only_left_vertex
    single_vertex = only_left_vertex | only_right_vertex
    usual = ~single_vertex

    def legs(rel, dist_sq):
        safe = torch.where(dist_sq > radius_sq, dist_sq, torch.ones_like(dist_sq))
        leg = (safe - radius_sq).clamp_min(0.0).sqrt()
        return _leg_directions(rel, safe, r.expand_as(dist_sq), leg)

    left_from_1, right_from_1 = legs(rel_1, dist_sq_1)
    left_from_2, right_from_2 = legs(rel_2, dist_sq_2)
    use_2 = only_right_vertex.unsqueeze(-1)
    use_1 = only_left_vertex.unsqueeze(-1)
    left_leg = torch.where(use_2, left_from_2, left_from_1)
    right_leg = torch.where(use_1, right_from_1, right_from_2)

    # obstacle1 / obstacle2 after RVO2's reassignment for single-vertex cases.
    vertex_1 = torch.where(use_2, second_point, first_point)
    vertex_2 = torch.where(use_1, first_point, second_point)
    # Unit direction of obstacle1 (its edge to the next vertex) and of obstacle2, and the
    # opposite of obstacle1's previous edge — all ±unit_dir for a two-vertex obstacle.
    vertex_1_dir = torch.where(use_2, -unit_dir, unit_dir)
    vertex_2_dir = torch.where(use_1, unit_dir, -unit_dir)
    left_neighbor_reverse_dir = vertex_1_dir

    # A leg pointing into the neighbouring edge is replaced by that edge ("foreign" leg).
    left_foreign = det2(left_leg, left_neighbor_reverse_dir) >= 0
    left_leg = torch.where(left_foreign.unsqueeze(-1), left_neighbor_reverse_dir, left_leg)
    right_foreign = det2(right_leg, vertex_2_dir) <= 0
    right_leg = torch.where(right_foreign.unsqueeze(-1), vertex_2_dir, right_leg)

    left_cutoff = inv_horizon.unsqueeze(-1) * (vertex_1 - pos)
    right_cutoff = inv_horizon.unsqueeze(-1) * (vertex_2 - pos)
    cutoff_vector = right_cutoff - left_cutoff
    t = torch.where(
        single_vertex,
        torch.full_like(s, 0.5),
        dot2(vel - left_cutoff, cutoff_vector) / dot2(cutoff_vector, cutoff_vector).clamp_min(1e-12),
    )
    t_left = dot2(vel - left_cutoff, left_leg)
    t_right = dot2(vel - right_cutoff, right_leg)

    on_left_circle = ((t < 0) & (t_left < 0)) | (single_vertex & (t_left < 0) & (t_right < 0))
    on_right_circle = (t > 1) & (t_right < 0) & ~on_left_circle
    unit_w_left = _normalize(vel - left_cutoff)
    unit_w_right = _normalize(vel - right_cutoff)
    circle_unit = torch.where(on_right_circle.unsqueeze(-1), unit_w_right, unit_w_left)
    circle_centre = torch.where(on_right_circle.unsqueeze(-1), right_cutoff, left_cutoff)
    circle_direction = _right_normal(circle_unit)
    circle_point = circle_centre + (r * inv_horizon).unsqueeze(-1) * circle_unit

    inf = torch.full_like(s, _INF)
    on_cutoff_segment = (t >= 0) & (t <= 1) & usual
    cutoff_foot = left_cutoff + t.unsqueeze(-1) * cutoff_vector
    dist_sq_cutoff = torch.where(on_cutoff_segment, dot2(vel - cutoff_foot, vel - cutoff_foot), inf)
    left_foot = left_cutoff + t_left.unsqueeze(-1) * left_leg
    dist_sq_left = torch.where(t_left < 0, inf, dot2(vel - left_foot, vel - left_foot))
    right_foot = right_cutoff + t_right.unsqueeze(-1) * right_leg
    dist_sq_right = torch.where(t_right < 0, inf, dot2(vel - right_foot, vel - right_foot))

    choose_cutoff = (dist_sq_cutoff <= dist_sq_left) & (dist_sq_cutoff <= dist_sq_right)
    choose_left = ~choose_cutoff & (dist_sq_left <= dist_sq_right)
    choose_right = ~choose_cutoff & ~choose_left
    projected_direction = torch.where(
        choose_cutoff.unsqueeze(-1),
        -vertex_1_dir,
        torch.where(choose_left.unsqueeze(-1), left_leg, -right_leg),
    )
    projected_centre = torch.where(choose_right.unsqueeze(-1), right_cutoff, left_cutoff)
    projected_point = projected_centre + (r * inv_horizon).unsqueeze(-1) * _left_normal(projected_direction)
    projected_created = choose_cutoff | (choose_left & ~left_foreign) | (choose_right & ~right_foreign)

    on_circle = (on_left_circle | on_right_circle).unsqueeze(-1)
    free_point = torch.where(on_circle, circle_point, projected_point)
    free_direction = torch.where(on_circle, circle_direction, projected_direction)
    free_created = on_left_circle | on_right_circle | projected_created

    point = torch.where(colliding.unsqueeze(-1), zeros2, free_point)
    direction = torch.where(colliding.unsqueeze(-1), collision_direction, free_direction)
    created = torch.where(colliding, collision_created, free_created)
    return point, direction, created


# -------------------------------------------------------------------------- linear programs
def linear_program_1(point, direction, valid, line_no, radius, opt_velocity, direction_opt):
    """Optimum on line ``line_no`` subject to lines ``0 … line_no−1`` and the speed circle.

    Args:
        point, direction: ``[N, L, 2]`` lines.
        valid: ``[N, L]`` bool, lines that exist.
        line_no: index of the line to optimise on.
        radius: ``[N]`` maximum speed.
        opt_velocity: ``[N, 2]`` optimisation velocity (a unit direction if ``direction_opt``).
        direction_opt: optimise the direction ``opt_velocity`` instead of the distance to it.

    Returns:
        ``(result [N, 2], feasible [N] bool)``.
    """
    p = point[:, line_no]
    d = direction[:, line_no]
    dot_product = dot2(p, d)
    discriminant = dot_product * dot_product + radius * radius - dot2(p, p)
    feasible = discriminant >= 0
    root = discriminant.clamp_min(0.0).sqrt()
    t_left = -dot_product - root
    t_right = -dot_product + root
    if line_no > 0:
        previous_direction = direction[:, :line_no]
        previous_valid = valid[:, :line_no]
        denominator = det2(d.unsqueeze(1), previous_direction)
        numerator = det2(previous_direction, p.unsqueeze(1) - point[:, :line_no])
        parallel = denominator.abs() <= RVO_EPSILON
        feasible = feasible & ~(previous_valid & parallel & (numerator < 0)).any(dim=1)
        t = numerator / torch.where(parallel, torch.ones_like(denominator), denominator)
        bounding = previous_valid & ~parallel
        t_right = torch.minimum(t_right, torch.where(bounding & (denominator >= 0), t, _INF).amin(dim=1))
        t_left = torch.maximum(t_left, torch.where(bounding & (denominator < 0), t, -_INF).amax(dim=1))
        feasible = feasible & (t_left <= t_right)
    if direction_opt:
        t_opt = torch.where(dot2(opt_velocity, d) > 0, t_right, t_left)
    else:
        t_opt = dot2(d, opt_velocity - p)
        t_opt = torch.maximum(torch.minimum(t_opt, t_right), t_left)
    return p + t_opt.unsqueeze(-1) * d, feasible


def linear_program_2(point, direction, valid, radius, opt_velocity, direction_opt):
    """Incremental 2-D linear program over all lines (RVO2 ``linearProgram2``).

    Args:
        point, direction: ``[N, L, 2]``.
        valid: ``[N, L]`` bool.
        radius: ``[N]`` maximum speed.
        opt_velocity: ``[N, 2]``.
        direction_opt: see :func:`linear_program_1`.

    Returns:
        ``(result [N, 2], fail_line [N] long)``: ``fail_line`` is the index of the first line whose
        1-D program was infeasible, ``L`` when all constraints are satisfied.
    """
    n_lines = point.shape[1]
    if direction_opt:
        result = opt_velocity * radius.unsqueeze(-1)
    else:
        speed = opt_velocity.norm(dim=-1)
        result = torch.where(
            (speed > radius).unsqueeze(-1),
            opt_velocity * (radius / speed.clamp_min(1e-12)).unsqueeze(-1),
            opt_velocity,
        )
    fail_line = torch.full(radius.shape, n_lines, dtype=torch.long, device=radius.device)
    for line_no in range(n_lines):
        violated = valid[:, line_no] & (det2(direction[:, line_no], point[:, line_no] - result) > 0)
        violated = violated & (fail_line == n_lines)
        # Only the agents whose current result violates this line re-optimise: usually a few.
        rows = violated.nonzero(as_tuple=True)[0]
        if rows.numel() == 0:
            continue
        candidate, feasible = linear_program_1(
            point[rows, : line_no + 1], direction[rows, : line_no + 1], valid[rows, : line_no + 1],
            line_no, radius[rows], opt_velocity[rows], direction_opt,
        )
        result = result.index_copy(0, rows, torch.where(feasible.unsqueeze(-1), candidate, result[rows]))
        fail_line = fail_line.index_copy(
            0, rows, torch.where(feasible, fail_line[rows], torch.full_like(fail_line[rows], line_no))
        )
    return result, fail_line


def linear_program_3(point, direction, valid, n_obstacle_lines, begin_line, radius, result):
    """RVO2's fallback when the 2-D program is infeasible (``linearProgram3``).

    Minimises the largest violation of the agent lines (from ``begin_line`` on) while the first
    ``n_obstacle_lines`` (walls) stay hard constraints.

    Args:
        point, direction: ``[N, L, 2]``.
        valid: ``[N, L]`` bool.
        n_obstacle_lines: number of wall slots at the front of the line list.
        begin_line: ``[N]`` long, first failing line from :func:`linear_program_2`.
        radius: ``[N]`` maximum speed.
        result: ``[N, 2]`` the 2-D program's result.

    Returns:
        ``[N, 2]`` the new velocity.
    """
    n_lines = point.shape[1]
    distance = torch.zeros_like(radius)
    for i in range(n_lines):
        active = (i >= begin_line) & valid[:, i] & (det2(direction[:, i], point[:, i] - result) > distance)
        rows = active.nonzero(as_tuple=True)[0]
        if rows.numel() == 0:
            continue
        # Only the agents whose result violates line i by more than the current distance re-solve.
        d_i, p_i = direction[rows, i], point[rows, i]
        # Project the agent lines j < i onto line i; obstacle lines are copied unchanged.
        proj_point = [point[rows, :n_obstacle_lines]]
        proj_direction = [direction[rows, :n_obstacle_lines]]
        proj_valid = [valid[rows, :n_obstacle_lines]]
        if i > n_obstacle_lines:
            p_j = point[rows, n_obstacle_lines:i]
            d_j = direction[rows, n_obstacle_lines:i]
            determinant = det2(d_i.unsqueeze(1), d_j)
            parallel = determinant.abs() <= RVO_EPSILON
            same_direction = parallel & (dot2(d_i.unsqueeze(1), d_j) > 0)
            t = det2(d_j, p_i.unsqueeze(1) - p_j) / torch.where(
                parallel, torch.ones_like(determinant), determinant
            )
            crossing = p_i.unsqueeze(1) + t.unsqueeze(-1) * d_i.unsqueeze(1)
            midway = 0.5 * (p_i.unsqueeze(1) + p_j)
            proj_point.append(torch.where(parallel.unsqueeze(-1), midway, crossing))
            proj_direction.append(_normalize(d_j - d_i.unsqueeze(1)))
            proj_valid.append(valid[rows, n_obstacle_lines:i] & ~same_direction)
        proj_point = torch.cat(proj_point, dim=1)
        proj_direction = torch.cat(proj_direction, dim=1)
        proj_valid = torch.cat(proj_valid, dim=1)
        candidate, fail = linear_program_2(
            proj_point, proj_direction, proj_valid, radius[rows], _left_normal(d_i), True
        )
        # A failure here is float rounding only (the result is feasible by construction):
        # RVO2 then keeps the current result.
        accept = fail == proj_point.shape[1]
        updated = torch.where(accept.unsqueeze(-1), candidate, result[rows])
        result = result.index_copy(0, rows, updated)
        distance = distance.index_copy(0, rows, det2(d_i, p_i - updated))
    return result


def solve_orca(point, direction, valid, n_obstacle_lines, max_speed, pref_velocity):
    """ORCA velocity: the 2-D program, then the 3-D fallback for the agents where it failed.

    Args:
        point, direction: ``[N, L, 2]`` lines (walls first).
        valid: ``[N, L]`` bool.
        n_obstacle_lines: number of wall slots at the front.
        max_speed: ``[N]`` m/s.
        pref_velocity: ``[N, 2]`` m/s.

    Returns:
        ``[N, 2]`` new velocity (m/s).
    """
    result, fail_line = linear_program_2(point, direction, valid, max_speed, pref_velocity, False)
    infeasible = fail_line < point.shape[1]
    if bool(infeasible.any()):
        # Only the few infeasible agents run the (cubic) fallback.
        rows = infeasible.nonzero(as_tuple=True)[0]
        fixed = linear_program_3(
            point[rows], direction[rows], valid[rows], n_obstacle_lines,
            fail_line[rows], max_speed[rows], result[rows],
        )
        result = result.index_copy(0, rows, fixed)
    return result


# ----------------------------------------------------------------------------- the model
class ORCA(CrowdModel):
    """Optimal Reciprocal Collision Avoidance for the humans of ``CrowdEnv`` (RVO2's algorithm).

    Each human takes the velocity closest to its preferred velocity (straight to the goal at
    ``v_pref``, slowing down so as not to overshoot it) inside the ORCA half-planes of its
    ``max_neighbors`` nearest active agents within ``neighbor_dist`` (the robot included, as an
    agent that is assumed to take half of the avoidance) and of the walls within
    ``time_horizon_obst · v_pref + radius``. Defaults follow CrowdNav: neighbour distance 10 m,
    10 neighbours, horizons 5 s, radius + 0.01 m, maximum speed ``v_pref``.

    Args:
        neighbor_dist: m, centre-to-centre range of the agents considered.
        max_neighbors: number of nearest agents considered.
        time_horizon: s, agent-agent horizon.
        time_horizon_obst: s, agent-wall horizon.
        safety_space: m added to each human's radius in the half-planes (not in the env).
        kinematics: ``"unicycle"`` or ``"holonomic"`` humans.

    Example:
        >>> from torchrl_crowd.envs import CrowdEnv
        >>> env = CrowdEnv(scenario="circle_cross", num_envs=4, n_humans=5, robot=False)
        >>> rollout = env.rollout(100, policy=ORCA())
    """

    def __init__(
        self,
        neighbor_dist: float = 10.0,
        max_neighbors: int = 10,
        time_horizon: float = 5.0,
        time_horizon_obst: float = 5.0,
        safety_space: float = 0.01,
        kinematics: str = "unicycle",
    ) -> None:
        super().__init__(kinematics=kinematics)
        self.neighbor_dist = check_positive("neighbor_dist", neighbor_dist)
        self.max_neighbors = check_positive_int("max_neighbors", max_neighbors, allow_zero=True)
        self.time_horizon = check_positive("time_horizon", time_horizon)
        self.time_horizon_obst = check_positive("time_horizon_obst", time_horizon_obst)
        self.safety_space = check_positive("safety_space", safety_space, allow_zero=True)

    def agent_parameters(self, world: TensorDictBase, n_humans: int) -> dict:
        """Per-human ORCA parameters, ``[B, H]`` tensors (PT-ORCA overrides this).

        Returns:
            dict with ``neighbor_dist`` (m), ``max_neighbors`` (long), ``time_horizon`` (s),
            ``time_horizon_obst`` (s), ``radius`` (m, ORCA radius) and ``max_speed`` (m/s).
        """
        radius = world.get("radius")[..., :n_humans]
        full = lambda value: torch.full_like(radius, value)  # noqa: E731
        return {
            "neighbor_dist": full(self.neighbor_dist),
            "max_neighbors": torch.full(radius.shape, self.max_neighbors, dtype=torch.long, device=radius.device),
            "time_horizon": full(self.time_horizon),
            "time_horizon_obst": full(self.time_horizon_obst),
            "radius": radius + self.safety_space,
            "max_speed": world.get("v_pref")[..., :n_humans],
        }

    def desired_velocity(self, world: TensorDictBase, n_humans: int) -> torch.Tensor:
        """ORCA velocity of every human ``[B, H, 2]`` (m/s)."""
        position = world.get("position")  # [B, A, 2]
        velocity = world.get("velocity")
        active = world.get("active")
        batch, n_agents = active.shape
        params = self.agent_parameters(world, n_humans)
        own_position = position[:, :n_humans]
        own_velocity = velocity[:, :n_humans]
        dt = world.get("dt").expand(batch, n_humans)
        pref_velocity = goal_velocity(
            own_position, world.get("goal")[:, :n_humans], params["max_speed"], world.get("dt")
        )
        # As in CrowdNav, every agent of the ORCA problem (robot included) is inflated by safety_space.
        other_radius = world.get("radius") + self.safety_space

        # ---- agent neighbours: the max_neighbors nearest active agents within neighbor_dist
        relative_position = position.unsqueeze(1) - own_position.unsqueeze(2)  # [B, H, A, 2]
        dist_sq = dot2(relative_position, relative_position)
        not_self = torch.ones(n_humans, n_agents, dtype=torch.bool, device=active.device)
        not_self[torch.arange(n_humans), torch.arange(n_humans)] = False
        candidate = active.unsqueeze(1) & not_self & (dist_sq < params["neighbor_dist"].unsqueeze(-1) ** 2)
        n_slots = min(int(params["max_neighbors"].max()) if params["max_neighbors"].numel() else 0, n_agents - 1)
        sort_key = torch.where(candidate, dist_sq, torch.full_like(dist_sq, _INF))
        sorted_dist_sq, order = sort_key.sort(dim=-1, stable=True)
        order = order[..., :n_slots]
        slot_rank = torch.arange(n_slots, device=active.device)
        agent_valid = (sorted_dist_sq[..., :n_slots] < _INF) & (slot_rank < params["max_neighbors"].unsqueeze(-1))
        gather2 = order.unsqueeze(-1).expand(*order.shape, 2)
        neighbor_rel_pos = relative_position.gather(2, gather2)
        neighbor_vel = velocity.unsqueeze(1).expand(batch, n_humans, n_agents, 2).gather(2, gather2)
        neighbor_radius = other_radius.unsqueeze(1).expand(batch, n_humans, n_agents).gather(2, order)

        n = batch * n_humans
        flat = lambda x: x.reshape(n, *x.shape[2:])  # noqa: E731
        radius = flat(params["radius"])
        agent_point, agent_direction = agent_half_planes(
            flat(neighbor_rel_pos),
            flat(own_velocity.unsqueeze(2) - neighbor_vel),
            flat(own_velocity),
            flat(neighbor_radius + params["radius"].unsqueeze(-1)),
            flat(params["time_horizon"]),
            flat(dt),
        )

        # ---- walls: the ones in range, nearest first, side facing the agent, "already covered" test
        walls = world.get("walls")  # [B, W, 2, 2]
        n_walls = walls.shape[1]
        if n_walls > 0:
            start = walls[:, None, :, 0].expand(batch, n_humans, n_walls, 2)
            end = walls[:, None, :, 1].expand(batch, n_humans, n_walls, 2)
            pos = own_position.unsqueeze(2)
            # RVO2's leftOf(a, b, c) = det(a − c, b − a): < 0 when c is right of a → b.
            left_of = det2(start - pos, end - start)
            agent_on_right = (left_of < 0).unsqueeze(-1)
            first = torch.where(agent_on_right, start, end)
            second = torch.where(agent_on_right, end, start)
            segment = second - first
            s = (dot2(pos - first, segment) / dot2(segment, segment).clamp_min(1e-12)).clamp(0.0, 1.0)
            foot = first + s.unsqueeze(-1) * segment
            wall_dist_sq = dot2(pos - foot, pos - foot)
            range_sq = (params["time_horizon_obst"] * params["max_speed"] + params["radius"]) ** 2
            in_range = (wall_dist_sq < range_sq.unsqueeze(-1)) & (left_of != 0)
            wall_key = torch.where(in_range, wall_dist_sq, torch.full_like(wall_dist_sq, _INF))
            sorted_wall_key, wall_order = wall_key.sort(dim=-1, stable=True)
            wall_gather = wall_order.unsqueeze(-1).expand(*wall_order.shape, 2)
            first = flat(first.gather(2, wall_gather))
            second = flat(second.gather(2, wall_gather))
            wall_point, wall_direction, created = wall_half_planes(
                first, second, flat(own_position), flat(own_velocity), radius, flat(params["time_horizon_obst"])
            )
            wall_valid = flat(sorted_wall_key < _INF) & created
            inv_horizon = 1.0 / flat(params["time_horizon_obst"])
            scaled_1 = inv_horizon[:, None, None] * (first - flat(own_position).unsqueeze(1))
            scaled_2 = inv_horizon[:, None, None] * (second - flat(own_position).unsqueeze(1))
            margin = inv_horizon * radius
            # Sequential because a wall can be covered only by walls already accepted.
            kept = []
            for k in range(n_walls):
                covered = torch.zeros_like(wall_valid[:, k])
                for j in range(k):
                    inside_1 = det2(scaled_1[:, k] - wall_point[:, j], wall_direction[:, j]) - margin >= -RVO_EPSILON
                    inside_2 = det2(scaled_2[:, k] - wall_point[:, j], wall_direction[:, j]) - margin >= -RVO_EPSILON
                    covered = covered | (kept[j] & inside_1 & inside_2)
                kept.append(wall_valid[:, k] & ~covered)
            wall_valid = torch.stack(kept, dim=1)
            point = torch.cat((wall_point, agent_point), dim=1)
            direction = torch.cat((wall_direction, agent_direction), dim=1)
            valid = torch.cat((wall_valid, flat(agent_valid)), dim=1)
        else:
            point, direction, valid = agent_point, agent_direction, flat(agent_valid)

        new_velocity = solve_orca(
            point, direction, valid, n_walls, flat(params["max_speed"]), flat(pref_velocity)
        )
        # Kept for velocity_to_action, which runs right after in the same forward call.
        self._constraints = (point, direction, valid)
        return new_velocity.reshape(batch, n_humans, 2)

    #: Turn rates tried by unicycle humans, as fractions of ``ω_max`` (plus the exact turn).
    turn_candidates = (-1.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 1.0)

    def velocity_to_action(self, world: TensorDictBase, n_humans: int, velocity: torch.Tensor) -> torch.Tensor:
        """Env action tracking the ORCA velocity; unicycle humans also respect the half-planes.

        A unicycle human moves along its heading after this step's turn, not along the ORCA
        velocity, and the sideways error would leave the permitted region (and break the
        reciprocity the other agents count on). So each human tries a few turns (the exact turn
        towards the ORCA velocity, clipped to ``ω_max·dt``, and :attr:`turn_candidates`); on each
        resulting heading it takes the speed closest to the ORCA velocity's projection inside the
        interval the half-planes leave on that ray (:func:`ray_speed_interval`), and it keeps the
        turn whose velocity is admissible and closest to the ORCA velocity (the least violating
        one if none is admissible). Holonomic humans follow the ORCA velocity exactly.
        """
        if self.kinematics == "holonomic":
            return super().velocity_to_action(world, n_humans, velocity)
        point, direction, valid = self._constraints
        batch = velocity.shape[0]
        n = batch * n_humans
        heading = world.get("heading")[:, :n_humans].reshape(n)
        v_pref = world.get("v_pref")[:, :n_humans].reshape(n)
        max_turn = (world.get("omega_max")[:, :n_humans] * world.get("dt")).reshape(n)
        target = velocity.reshape(n, 2)
        target_speed = target.norm(dim=-1)
        exact = wrap_angle(torch.atan2(target[:, 1], target[:, 0]) - heading)
        exact = torch.where(target_speed < 1e-6, torch.zeros_like(exact), exact)
        exact = torch.maximum(torch.minimum(exact, max_turn), -max_turn)
        speed, admissible, clipped, _ = _track_on_turns(
            exact.unsqueeze(1), heading, target, v_pref, point, direction, valid
        )
        chosen_speed, chosen_turn = speed[:, 0], exact
        # The exact turn is optimal wherever its projected speed is admissible as it is (no turn
        # gets closer to the ORCA velocity); the other turns are tried only where it is not.
        retry = (~admissible[:, 0] | clipped[:, 0]).nonzero(as_tuple=True)[0]
        if retry.numel() > 0:
            fractions = torch.tensor(self.turn_candidates, dtype=target.dtype, device=target.device)
            sub_exact, sub_max = exact[retry], max_turn[retry]
            turns = torch.cat((sub_exact.unsqueeze(1), fractions.unsqueeze(0) * sub_max.unsqueeze(1)), dim=1)
            speed, admissible, _, violation = _track_on_turns(
                turns, heading[retry], target[retry], v_pref[retry], point[retry], direction[retry], valid[retry]
            )
            unit = torch.stack((torch.cos(heading[retry].unsqueeze(1) + turns),
                                torch.sin(heading[retry].unsqueeze(1) + turns)), dim=-1)
            error = (speed.unsqueeze(-1) * unit - target[retry].unsqueeze(1)).norm(dim=-1)
            # Admissible turns first (by tracking error), then the least violating ones; ties
            # (e.g. standing still on several headings) go to the turn closest to the exact one,
            # which keeps mirrored scenes mirrored.
            tie_break = 1e-4 * (turns - sub_exact.unsqueeze(1)).abs() / sub_max.unsqueeze(1).clamp_min(1e-9)
            score = torch.where(admissible, error, 1e3 + violation) + tie_break
            best = score.argmin(dim=1, keepdim=True)
            chosen_speed = chosen_speed.index_copy(0, retry, speed.gather(1, best).squeeze(1))
            chosen_turn = chosen_turn.index_copy(0, retry, turns.gather(1, best).squeeze(1))
        action = torch.stack(
            ((chosen_speed / v_pref).clamp(0.0, 1.0), (chosen_turn / max_turn).clamp(-1.0, 1.0)), dim=-1
        )
        return action.reshape(batch, n_humans, 2)


def _track_on_turns(turns, heading, target, v_pref, point, direction, valid):
    """Speed along each candidate heading closest to the target's projection, within the half-planes.

    Args:
        turns: ``[N, C]`` rad. heading: ``[N]`` rad. target: ``[N, 2]`` ORCA velocity (m/s).
        v_pref: ``[N]`` m/s. point, direction: ``[N, L, 2]``; valid: ``[N, L]``.

    Returns:
        ``(speed [N, C], admissible [N, C], clipped [N, C], violation [N, C])``: ``admissible``
        where some speed in ``[0, v_pref]`` satisfies every line on that ray (else the speed splits
        the violation), ``clipped`` where the admissible interval moved the speed off the
        projection, ``violation`` the width ``low − high`` of the gap when none is admissible.
    """
    new_heading = heading.unsqueeze(1) + turns
    unit = torch.stack((torch.cos(new_heading), torch.sin(new_heading)), dim=-1)  # [N, C, 2]
    low, high = ray_speed_interval(point, direction, valid, unit)
    low = low.clamp_min(0.0)
    high = torch.minimum(high, v_pref.unsqueeze(1))
    admissible = low <= high
    projection = torch.minimum(dot2(unit, target.unsqueeze(1)).clamp_min(0.0), v_pref.unsqueeze(1))
    inside = torch.maximum(torch.minimum(projection, high), low)
    speed = torch.where(admissible, inside, 0.5 * (low + high).clamp(0.0))
    speed = torch.minimum(speed.clamp_min(0.0), v_pref.unsqueeze(1))
    return speed, admissible, inside != projection, low - high


def ray_speed_interval(point, direction, valid, unit_heading):
    """Speeds ``s`` for which ``s·e`` lies in every half-plane: the interval ``[low, high]``.

    Half-plane ``det(d, p − v) ≤ 0`` on ``v = s·e`` reads ``det(d, p) − s·det(d, e) ≤ 0``: a line
    with ``det(d, e) < 0`` bounds ``s`` from above, one with ``det(d, e) > 0`` from below (the human
    must walk at least that fast along ``e``, e.g. to clear the way of an agent coming from the
    side), and a line parallel to the ray is ignored.

    Args:
        point, direction: ``[N, L, 2]`` ORCA lines.
        valid: ``[N, L]`` bool.
        unit_heading: ``[N, C, 2]`` unit directions of motion (``C`` candidates per agent).

    Returns:
        ``(low [N, C], high [N, C])`` m/s; ``−inf`` / ``inf`` where unbounded; ``low > high`` when
        no speed along ``e`` satisfies all lines.
    """
    if point.shape[1] == 0:
        unbounded = torch.full(unit_heading.shape[:2], _INF, dtype=unit_heading.dtype, device=unit_heading.device)
        return -unbounded, unbounded
    along = det2(direction.unsqueeze(1), unit_heading.unsqueeze(2))  # [N, C, L]
    offset = det2(direction, point).unsqueeze(1)  # [N, 1, L]
    usable = valid.unsqueeze(1)
    upper = usable & (along < -RVO_EPSILON)
    lower = usable & (along > RVO_EPSILON)
    bound = offset / torch.where(upper | lower, along, torch.ones_like(along))
    high = torch.where(upper, bound, _INF).amin(dim=2)
    low = torch.where(lower, bound, -_INF).amax(dim=2)
    return low, high
