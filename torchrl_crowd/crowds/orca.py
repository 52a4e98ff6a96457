"""ORCA (van den Berg, Guy, Lin & Manocha, ISRR 2011), batched over ``[B, H]``.

A port of the algorithm of the RVO2 library, step for step: agent half-planes with the time
horizon (cut-off circle, legs, and the one-step cut-off when already overlapping), wall half-planes
with the obstacle time horizon (vertex and segment collisions, legs, "foreign" legs, cut-off line,
and RVO2's "already covered" test), the incremental 2-D linear program (``linear_program_1/2``)
and the 3-D fallback (``linear_program_3``) that minimises the largest penetration of the agent
half-planes while keeping the wall half-planes hard.

**Formulation.** Every quantity is a tensor over the deciding humans (``[B, H]``, or ``[N]`` rows)
and every 2-D vector is a pair ``(x, y)`` of such tensors; the Python loops run over the fixed
number of constraint slots ``L = W + K`` (walls, then up to ``max_neighbors`` nearest agents) and
are unrolled. So every operation is element-wise over the humans, every agent runs every branch
and a ``torch.where`` keeps the one RVO2 takes: no per-slot ``nonzero``, no data-dependent shape,
and ``torch.compile`` fuses a whole call into one vectorised loop over the humans
(``compile_solver``). Only the 3-D fallback, needed by a few humans per step, runs on the rows
that need it.

Walls ``[B, W, 2, 2]`` are independent segments: each one is an RVO2 two-vertex obstacle (both
vertices convex), of which only the side facing the agent is used, as in RVO2's obstacle query.

Constraint slots that RVO2 would not create (out of range, inactive agent, covered wall, foreign
leg) are kept but flagged invalid; every step skips invalid slots, so the result equals the
sequential algorithm on the valid constraints in the same (distance-sorted) order.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from torchrl_crowd.crowds.base import CrowdModel, check_positive, check_positive_int, wrap_angle
from torchrl_crowd.sim.compile import MaybeCompiled, check_compile_choice

#: RVO2's ``RVO_EPSILON``.
RVO_EPSILON = 1e-5
_INF = float("inf")

#: ``compile_solver="auto"`` compiles once one call decides for at least this many humans (``B·H``);
#: the crossover is measured in ``docs/benchmarks.md`` ("Crowd models against their peers").
AUTO_COMPILE_MIN_HUMANS = 4096
# Fallback rows are padded to a multiple of this, so the compiled fallback sees few shapes.
_FALLBACK_ROWS_MULTIPLE = 16

# A line is ``(px, py, dx, dy, valid)``: velocities left of the direction ``(dx, dy)`` through the
# point ``(px, py)`` are permitted (m/s); ``valid`` is false where RVO2 builds no such line.


def _det(ax, ay, bx, by):
    return ax * by - ay * bx


def _dot(ax, ay, bx, by):
    return ax * bx + ay * by


def _unit(x, y):
    """Unit vector of ``(x, y)``; a zero vector stays zero instead of becoming NaN."""
    length = (x * x + y * y).sqrt().clamp_min(1e-12)
    return x / length, y / length


def _select(condition, a, b):
    """``torch.where`` on both components of the vectors ``a`` and ``b``."""
    return torch.where(condition, a[0], b[0]), torch.where(condition, a[1], b[1])


def _leg_directions(x, y, dist_sq, radius, leg):
    """Left and right tangent directions from the agent to a disc centred at ``(x, y)`` (RVO2's legs)."""
    left = ((x * leg - y * radius) / dist_sq, (x * radius + y * leg) / dist_sq)
    right = ((x * leg + y * radius) / dist_sq, (-x * radius + y * leg) / dist_sq)
    return left, right


# ------------------------------------------------------------------------------ half-planes
def agent_half_planes(relative_position, relative_velocity, velocity, combined_radius, time_horizon, time_step):
    """ORCA half-planes induced by neighbouring agents (RVO2 ``Agent::computeNewVelocity``).

    All tensors share one shape ``S`` (e.g. ``[K, B, H]``); vectors are ``(x, y)`` pairs.

    Args:
        relative_position: neighbour position minus own position (m).
        relative_velocity: own velocity minus neighbour velocity (m/s).
        velocity: own current velocity (m/s).
        combined_radius: sum of radii (m).
        time_horizon: s.
        time_step: s, horizon used when the discs already overlap.

    Returns:
        ``(px, py, dx, dy)``: velocities left of ``(dx, dy)`` through ``(px, py)`` are permitted.
    """
    rx, ry = relative_position
    vx, vy = relative_velocity
    inv_horizon = 1.0 / time_horizon
    inv_step = 1.0 / time_step
    dist_sq = rx * rx + ry * ry
    radius_sq = combined_radius * combined_radius
    overlapping = dist_sq <= radius_sq

    # Not overlapping: project on the cut-off circle or on the nearest leg of the truncated cone.
    wx, wy = vx - inv_horizon * rx, vy - inv_horizon * ry
    w_length_sq = wx * wx + wy * wy
    dot_product_1 = wx * rx + wy * ry
    on_cutoff = (dot_product_1 < 0) & (dot_product_1 * dot_product_1 > radius_sq * w_length_sq)
    w_length = w_length_sq.sqrt()
    ux, uy = wx / w_length.clamp_min(1e-12), wy / w_length.clamp_min(1e-12)
    cutoff_direction = (uy, -ux)
    cutoff_scale = combined_radius * inv_horizon - w_length
    cutoff_u = (cutoff_scale * ux, cutoff_scale * uy)

    leg = (dist_sq - radius_sq).clamp_min(0.0).sqrt()
    safe_dist_sq = torch.where(overlapping, torch.ones_like(dist_sq), dist_sq)
    left_leg, right_leg = _leg_directions(rx, ry, safe_dist_sq, combined_radius, leg)
    on_left_leg = _det(rx, ry, wx, wy) > 0
    leg_direction = _select(on_left_leg, left_leg, (-right_leg[0], -right_leg[1]))
    along = _dot(vx, vy, *leg_direction)
    leg_u = (along * leg_direction[0] - vx, along * leg_direction[1] - vy)

    # Overlapping: resolve the overlap within one time step.
    sx, sy = vx - inv_step * rx, vy - inv_step * ry
    step_length = (sx * sx + sy * sy).sqrt()
    usx, usy = sx / step_length.clamp_min(1e-12), sy / step_length.clamp_min(1e-12)
    step_direction = (usy, -usx)
    step_scale = combined_radius * inv_step - step_length
    step_u = (step_scale * usx, step_scale * usy)

    dx, dy = _select(overlapping, step_direction, _select(on_cutoff, cutoff_direction, leg_direction))
    u = _select(overlapping, step_u, _select(on_cutoff, cutoff_u, leg_u))
    # Reciprocity: each agent takes half of the responsibility.
    return velocity[0] + 0.5 * u[0], velocity[1] + 0.5 * u[1], dx, dy


def wall_half_planes(first_point, second_point, position, velocity, radius, time_horizon_obst):
    """ORCA half-planes of wall segments seen from the side where the agent is (two-vertex obstacles).

    The segment is oriented ``first_point → second_point`` with the agent on its right, like the
    obstacle edges RVO2 lets an agent see. Both vertices are convex. The "already covered" test
    is applied by the caller, since it depends on the previously built lines. All tensors share
    one shape (e.g. ``[W, B, H]``); vectors are ``(x, y)`` pairs.

    Args:
        first_point: RVO2's ``obstacle1`` (m).
        second_point: ``obstacle2`` (m).
        position: agent position (m).
        velocity: agent velocity (m/s).
        radius: agent radius (m).
        time_horizon_obst: s.

    Returns:
        ``(px, py, dx, dy, created)``; ``created`` is false where RVO2 adds no line (collision
        with a vertex seen from behind, projection on a foreign leg).
    """
    inv_horizon = 1.0 / time_horizon_obst
    r = radius
    (ax, ay), (bx, by) = first_point, second_point
    posx, posy = position
    velx, vely = velocity
    ex, ey = bx - ax, by - ay  # obstacle vector
    unit_x, unit_y = _unit(ex, ey)  # obstacle1.unitDir; obstacle2.unitDir = −unit_dir
    rel_1 = (ax - posx, ay - posy)
    rel_2 = (bx - posx, by - posy)
    dist_sq_1 = _dot(*rel_1, *rel_1)
    dist_sq_2 = _dot(*rel_2, *rel_2)
    radius_sq = r * r
    s = _dot(-rel_1[0], -rel_1[1], ex, ey) / _dot(ex, ey, ex, ey).clamp_min(1e-12)
    closest = (-rel_1[0] - s * ex, -rel_1[1] - s * ey)
    dist_sq_line = _dot(*closest, *closest)

    # Collisions (the agent's disc already touches the wall).
    hit_left_vertex = (s < 0) & (dist_sq_1 <= radius_sq)
    hit_right_vertex = (s > 1) & (dist_sq_2 <= radius_sq) & ~hit_left_vertex
    hit_segment = (s >= 0) & (s < 1) & (dist_sq_line <= radius_sq) & ~hit_left_vertex & ~hit_right_vertex
    # Right vertex hit: RVO2 adds a line only if the vertex is convex and seen from its outside.
    right_vertex_visible = _det(*rel_2, -unit_x, -unit_y) >= 0
    collision_direction = _select(
        hit_left_vertex, _unit(-rel_1[1], rel_1[0]),
        _select(hit_right_vertex, _unit(-rel_2[1], rel_2[0]), (-unit_x, -unit_y)),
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
        return _leg_directions(rel[0], rel[1], safe, r, leg)

    left_from_1, right_from_1 = legs(rel_1, dist_sq_1)
    left_from_2, right_from_2 = legs(rel_2, dist_sq_2)
    left_leg = _select(only_right_vertex, left_from_2, left_from_1)
    right_leg = _select(only_left_vertex, right_from_1, right_from_2)

    # obstacle1 / obstacle2 after RVO2's reassignment for single-vertex cases.
    vertex_1 = _select(only_right_vertex, (bx, by), (ax, ay))
    vertex_2 = _select(only_left_vertex, (ax, ay), (bx, by))
    # Unit direction of obstacle1 (its edge to the next vertex) and of obstacle2, and the
    # opposite of obstacle1's previous edge — all ±unit_dir for a two-vertex obstacle.
    vertex_1_dir = _select(only_right_vertex, (-unit_x, -unit_y), (unit_x, unit_y))
    vertex_2_dir = _select(only_left_vertex, (unit_x, unit_y), (-unit_x, -unit_y))
    left_neighbor_reverse_dir = vertex_1_dir

    # A leg pointing into the neighbouring edge is replaced by that edge ("foreign" leg).
    left_foreign = _det(*left_leg, *left_neighbor_reverse_dir) >= 0
    left_leg = _select(left_foreign, left_neighbor_reverse_dir, left_leg)
    right_foreign = _det(*right_leg, *vertex_2_dir) <= 0
    right_leg = _select(right_foreign, vertex_2_dir, right_leg)

    left_cutoff = (inv_horizon * (vertex_1[0] - posx), inv_horizon * (vertex_1[1] - posy))
    right_cutoff = (inv_horizon * (vertex_2[0] - posx), inv_horizon * (vertex_2[1] - posy))
    cutoff_vector = (right_cutoff[0] - left_cutoff[0], right_cutoff[1] - left_cutoff[1])
    from_left = (velx - left_cutoff[0], vely - left_cutoff[1])
    from_right = (velx - right_cutoff[0], vely - right_cutoff[1])
    t = torch.where(
        single_vertex,
        torch.full_like(s, 0.5),
        _dot(*from_left, *cutoff_vector) / _dot(*cutoff_vector, *cutoff_vector).clamp_min(1e-12),
    )
    t_left = _dot(*from_left, *left_leg)
    t_right = _dot(*from_right, *right_leg)

    on_left_circle = ((t < 0) & (t_left < 0)) | (single_vertex & (t_left < 0) & (t_right < 0))
    on_right_circle = (t > 1) & (t_right < 0) & ~on_left_circle
    circle_unit = _select(on_right_circle, _unit(*from_right), _unit(*from_left))
    circle_centre = _select(on_right_circle, right_cutoff, left_cutoff)
    circle_direction = (circle_unit[1], -circle_unit[0])
    offset = r * inv_horizon
    circle_point = (circle_centre[0] + offset * circle_unit[0], circle_centre[1] + offset * circle_unit[1])

    inf = torch.full_like(s, _INF)

    def dist_sq_to(foot):
        return _dot(velx - foot[0], vely - foot[1], velx - foot[0], vely - foot[1])

    on_cutoff_segment = (t >= 0) & (t <= 1) & usual
    cutoff_foot = (left_cutoff[0] + t * cutoff_vector[0], left_cutoff[1] + t * cutoff_vector[1])
    dist_sq_cutoff = torch.where(on_cutoff_segment, dist_sq_to(cutoff_foot), inf)
    left_foot = (left_cutoff[0] + t_left * left_leg[0], left_cutoff[1] + t_left * left_leg[1])
    dist_sq_left = torch.where(t_left < 0, inf, dist_sq_to(left_foot))
    right_foot = (right_cutoff[0] + t_right * right_leg[0], right_cutoff[1] + t_right * right_leg[1])
    dist_sq_right = torch.where(t_right < 0, inf, dist_sq_to(right_foot))

    choose_cutoff = (dist_sq_cutoff <= dist_sq_left) & (dist_sq_cutoff <= dist_sq_right)
    choose_left = ~choose_cutoff & (dist_sq_left <= dist_sq_right)
    choose_right = ~choose_cutoff & ~choose_left
    projected_direction = _select(
        choose_cutoff, (-vertex_1_dir[0], -vertex_1_dir[1]),
        _select(choose_left, left_leg, (-right_leg[0], -right_leg[1])),
    )
    projected_centre = _select(choose_right, right_cutoff, left_cutoff)
    projected_point = (projected_centre[0] - offset * projected_direction[1],
                       projected_centre[1] + offset * projected_direction[0])
    projected_created = choose_cutoff | (choose_left & ~left_foreign) | (choose_right & ~right_foreign)

    on_circle = on_left_circle | on_right_circle
    free_point = _select(on_circle, circle_point, projected_point)
    free_direction = _select(on_circle, circle_direction, projected_direction)
    free_created = on_circle | projected_created

    zero = torch.zeros_like(s)
    px, py = _select(colliding, (zero, zero), free_point)
    dx, dy = _select(colliding, collision_direction, free_direction)
    created = torch.where(colliding, collision_created, free_created)
    return px, py, dx, dy, created


# -------------------------------------------------------------------------- linear programs
# ``lines`` is a list of ``(px, py, dx, dy, valid)``, every tensor of one shape ``S`` (independent
# problems); the loops over lines are unrolled, each step is element-wise over ``S``.
def _linear_program_1(lines, line_no, radius, opt, direction_opt):
    """Optimum on line ``line_no`` subject to lines ``0 … line_no−1`` and the speed circle.

    Args:
        lines: the lines (only the first ``line_no + 1`` are read).
        line_no: index of the line to optimise on.
        radius: ``S`` maximum speed.
        opt: ``(x, y)`` optimisation velocity (a unit direction if ``direction_opt``).
        direction_opt: optimise the direction ``opt`` instead of the distance to it.

    Returns:
        ``(x, y, feasible)``.
    """
    px, py, dx, dy, _ = lines[line_no]
    dot_product = _dot(px, py, dx, dy)
    discriminant = dot_product * dot_product + radius * radius - _dot(px, py, px, py)
    feasible = discriminant >= 0
    root = discriminant.clamp_min(0.0).sqrt()
    t_left = -dot_product - root
    t_right = -dot_product + root
    for qx, qy, ex, ey, valid in lines[:line_no]:
        denominator = _det(dx, dy, ex, ey)
        numerator = _det(ex, ey, px - qx, py - qy)
        parallel = denominator.abs() <= RVO_EPSILON
        feasible = feasible & ~(valid & parallel & (numerator < 0))
        t = numerator / torch.where(parallel, torch.ones_like(denominator), denominator)
        bounding = valid & ~parallel
        t_right = torch.where(bounding & (denominator >= 0), torch.minimum(t_right, t), t_right)
        t_left = torch.where(bounding & (denominator < 0), torch.maximum(t_left, t), t_left)
    feasible = feasible & (t_left <= t_right)
    if direction_opt:
        t_opt = torch.where(_dot(*opt, dx, dy) > 0, t_right, t_left)
    else:
        t_opt = _dot(dx, dy, opt[0] - px, opt[1] - py)
        t_opt = torch.maximum(torch.minimum(t_opt, t_right), t_left)
    return px + t_opt * dx, py + t_opt * dy, feasible


def _linear_program_2(lines, radius, opt, direction_opt):
    """Incremental 2-D linear program over all lines (RVO2 ``linearProgram2``).

    Line by line, an agent whose current result violates the line re-optimises on it; the first
    infeasible line stops the agent's program there (its result stays as it was).

    Returns:
        ``(x, y, fail_line)``: ``fail_line`` (long) is the index of the first line whose 1-D
        program was infeasible, ``len(lines)`` when all constraints are satisfied.
    """
    n_lines = len(lines)
    if direction_opt:
        x, y = opt[0] * radius, opt[1] * radius
    else:
        speed = (opt[0] * opt[0] + opt[1] * opt[1]).sqrt()
        scale = torch.where(speed > radius, radius / speed.clamp_min(1e-12), torch.ones_like(speed))
        x, y = opt[0] * scale, opt[1] * scale
    fail_line = torch.full(radius.shape, n_lines, dtype=torch.long, device=radius.device)
    for line_no, (px, py, dx, dy, valid) in enumerate(lines):
        violated = valid & (_det(dx, dy, px - x, py - y) > 0) & (fail_line == n_lines)
        cx, cy, feasible = _linear_program_1(lines, line_no, radius, opt, direction_opt)
        take = violated & feasible
        x, y = torch.where(take, cx, x), torch.where(take, cy, y)
        fail_line = torch.where(violated & ~feasible, line_no, fail_line)
    return x, y, fail_line


def _linear_program_3(lines, n_obstacle_lines, begin_line, radius, result):
    """RVO2's fallback when the 2-D program is infeasible (``linearProgram3``).

    Minimises the largest violation of the agent lines (from ``begin_line`` on) while the first
    ``n_obstacle_lines`` (walls) stay hard constraints. RVO2 walks the lines ``i`` in order and,
    where the current result violates line ``i`` by more than the current distance, solves a 2-D
    program on line ``i``'s projection of the agent lines before it. That program does not depend
    on the current result, so the ``L`` projected programs are solved side by side (a new leading
    dimension ``i`` of size ``L``) and only the cheap acceptance walk over ``i`` is sequential.

    Args:
        lines: list of ``L`` lines of shape ``S``.
        n_obstacle_lines: number of wall lines at the front of the list.
        begin_line: ``S`` long, first failing line of the 2-D program.
        radius: ``S`` maximum speed.
        result: ``(x, y)`` the 2-D program's result.

    Returns:
        ``(x, y)`` the new velocity.
    """
    n_lines = len(lines)
    if n_lines == 0:
        return result
    pix, piy, dix, diy, _ = (torch.stack(column) for column in zip(*lines))  # [L_i, *S]
    i_index = torch.arange(n_lines, device=radius.device).reshape(n_lines, *([1] * radius.dim()))
    projected = []
    for j, (pjx, pjy, djx, djy, valid_j) in enumerate(lines):
        if j < n_obstacle_lines:  # obstacle lines are copied unchanged
            projected.append((pjx.expand_as(pix), pjy.expand_as(pix), djx.expand_as(pix), djy.expand_as(pix),
                              valid_j.expand_as(pix)))
            continue
        # Agent line j < i: replaced by the bisector of lines i and j; absent for j >= i.
        determinant = _det(dix, diy, djx, djy)
        parallel = determinant.abs() <= RVO_EPSILON
        same_direction = parallel & (_dot(dix, diy, djx, djy) > 0)
        t = _det(djx, djy, pix - pjx, piy - pjy) / torch.where(parallel, torch.ones_like(determinant), determinant)
        point = _select(parallel, (0.5 * (pix + pjx), 0.5 * (piy + pjy)), (pix + t * dix, piy + t * diy))
        direction = _unit(djx - dix, djy - diy)
        projected.append((*point, *direction, valid_j & (j < i_index) & ~same_direction))
    cx, cy, fail = _linear_program_2(projected, radius.expand_as(pix), (-diy, dix), True)
    # A failure here is float rounding only (the result is feasible by construction):
    # RVO2 then keeps the current result.
    accept = fail == n_lines
    x, y = result
    distance = torch.zeros_like(radius)
    for i, (px, py, dx, dy, valid) in enumerate(lines):
        active = (i >= begin_line) & valid & (_det(dx, dy, px - x, py - y) > distance)
        ux, uy = torch.where(accept[i], cx[i], x), torch.where(accept[i], cy[i], y)
        x, y = torch.where(active, ux, x), torch.where(active, uy, y)
        distance = torch.where(active, _det(dx, dy, px - ux, py - uy), distance)
    return x, y


def _unbind_lines(point, direction, valid):
    """``[N, L, 2]`` / ``[N, L]`` tensors → list of ``L`` lines of shape ``[N]``."""
    return list(zip(point[..., 0].unbind(-1), point[..., 1].unbind(-1), direction[..., 0].unbind(-1),
                    direction[..., 1].unbind(-1), valid.unbind(-1)))


def linear_program_2(point, direction, valid, radius, opt_velocity, direction_opt):
    """Incremental 2-D linear program (RVO2 ``linearProgram2``) on ``[N, L, 2]`` lines.

    Args:
        point, direction: ``[N, L, 2]``.
        valid: ``[N, L]`` bool.
        radius: ``[N]`` maximum speed.
        opt_velocity: ``[N, 2]``.
        direction_opt: optimise the direction ``opt_velocity`` instead of the distance to it.

    Returns:
        ``(result [N, 2], fail_line [N] long)``: ``fail_line`` is the index of the first line whose
        1-D program was infeasible, ``L`` when all constraints are satisfied.
    """
    x, y, fail = _linear_program_2(_unbind_lines(point, direction, valid), radius,
                                   opt_velocity.unbind(-1), direction_opt)
    return torch.stack((x, y), -1), fail


def linear_program_3(point, direction, valid, n_obstacle_lines, begin_line, radius, result):
    """RVO2's fallback (``linearProgram3``) on ``[N, L, 2]`` lines; see :func:`_linear_program_3`.

    Args:
        point, direction: ``[N, L, 2]``; valid: ``[N, L]`` bool.
        n_obstacle_lines: number of wall slots at the front of the line list.
        begin_line: ``[N]`` long, first failing line from :func:`linear_program_2`.
        radius: ``[N]`` maximum speed.
        result: ``[N, 2]`` the 2-D program's result.

    Returns:
        ``[N, 2]`` the new velocity.
    """
    x, y = _linear_program_3(_unbind_lines(point, direction, valid), n_obstacle_lines, begin_line, radius,
                             result.unbind(-1))
    return torch.stack((x, y), -1)


# ------------------------------------------------------------------------- the ORCA lines
def _rank_select(keys, values, n_slots):
    """The ``n_slots`` entries of smallest key, in increasing key order (ties by index).

    Args:
        keys: ``[M, *S]`` (``inf`` for entries that must not be selected).
        values: tensors ``[M, *S]`` carried along with the keys.
        n_slots: number of slots (``≤ M``).

    Returns:
        ``(sorted_keys [n_slots, *S], [selected value [n_slots, *S] for each value])``.
    """
    count = keys.shape[0]
    index = torch.arange(count, device=keys.device).reshape(count, *([1] * (keys.dim() - 1)))
    # rank of entry m = entries strictly before it in (key, index) order
    before = (keys.unsqueeze(0) < keys.unsqueeze(1)) | (
        (keys.unsqueeze(0) == keys.unsqueeze(1)) & (index.unsqueeze(0) < index.unsqueeze(1)))
    rank = before.sum(dim=1)  # [M, *S]
    slot = torch.arange(n_slots, device=keys.device).reshape(n_slots, 1, *([1] * (keys.dim() - 1)))
    chosen = rank.unsqueeze(0) == slot  # [n_slots, M, *S], one true entry per slot
    pick = lambda tensor: torch.where(chosen, tensor.unsqueeze(0), torch.zeros_like(tensor)).sum(dim=1)  # noqa: E731
    return pick(keys), [pick(value) for value in values]


def solver_inputs(world, params, n_humans, safety_space):
    """The ``"world"`` state rearranged for :func:`orca_lines`: contiguous rows over the ``N = B·H`` humans.

    Every later operation is then one contiguous, vectorisable pass over the humans (a ``[B, H]``
    layout leaves ``H``, a handful, as the innermost dimension, and strided reads of ``[B, A, 2]``
    keep the compiler from vectorising).

    Args:
        world: the ``"world"`` entries, batch ``[B]``.
        params: :meth:`ORCA.agent_parameters`, ``[B, H]`` tensors.
        n_humans: ``H``.
        safety_space: m added to the radius of every other agent (as in CrowdNav).

    Returns:
        dict of ``own`` ``[12, N]`` (x, y, vx, vy, goal x, goal y, heading, v_pref, ω_max·dt, dt,
        and the ORCA ``radius`` and ``max_speed``), ``limits`` ``[4, N]`` (neighbor_dist,
        max_neighbors, time_horizon, time_horizon_obst), ``others`` ``[5, A, N]`` (x, y, vx, vy,
        radius + safety_space of every agent), ``active`` ``[A, N]`` bool and ``walls``
        ``[4, W, N]`` (start x, y, end x, y).
    """
    position, velocity = world.get("position"), world.get("velocity")
    batch, n_agents = world.get("active").shape
    dt = world.get("dt").expand(batch, n_humans)

    def rows(*columns):  # [B, H] each -> [len, N]
        return torch.stack([c.expand(batch, n_humans) for c in columns]).reshape(len(columns), batch * n_humans)

    def seen_by_each(tensor):  # [B, M, F] -> [F, M, N]: every agent / wall, for each human
        expanded = tensor.unsqueeze(1).expand(batch, n_humans, *tensor.shape[1:])
        return expanded.permute(3, 2, 0, 1).reshape(tensor.shape[2], tensor.shape[1], batch * n_humans)

    own = rows(position[:, :n_humans, 0], position[:, :n_humans, 1], velocity[:, :n_humans, 0],
               velocity[:, :n_humans, 1], world.get("goal")[:, :n_humans, 0], world.get("goal")[:, :n_humans, 1],
               world.get("heading")[:, :n_humans], world.get("v_pref")[:, :n_humans],
               world.get("omega_max")[:, :n_humans] * dt, dt, params["radius"], params["max_speed"])
    limits = rows(params["neighbor_dist"], params["max_neighbors"].to(position.dtype), params["time_horizon"],
                  params["time_horizon_obst"])
    others = seen_by_each(torch.cat((position, velocity, (world.get("radius") + safety_space).unsqueeze(-1)), -1))
    walls = world.get("walls")
    return {
        "own": own.contiguous(), "limits": limits.contiguous(), "others": others.contiguous(),
        "active": seen_by_each(world.get("active").unsqueeze(-1))[0].contiguous(),
        "walls": seen_by_each(walls.reshape(batch, walls.shape[1], 4)).contiguous(),
        "own_index": torch.arange(n_humans, device=position.device).repeat(batch),
    }


def orca_lines(inputs, n_slots):
    """All ORCA half-planes of the ``N = B·H`` humans: walls first (nearest first), then agents.

    Args:
        inputs: :func:`solver_inputs`.
        n_slots: agent slots per human, ``min(max(max_neighbors), A − 1)``.

    Returns:
        list of ``L = W + n_slots`` lines ``(px, py, dx, dy, valid)``, each tensor ``[N]``.
    """
    hx, hy, hvx, hvy = inputs["own"][:4]
    step, orca_radius, max_speed = inputs["own"][9], inputs["own"][10], inputs["own"][11]
    neighbor_dist, max_neighbors, time_horizon, horizon = inputs["limits"]
    ox, oy, ovx, ovy, other_radius = inputs["others"]  # [A, N]
    n_agents = ox.shape[0]

    # ---- agent neighbours: the n_slots nearest active agents within neighbor_dist, nearest first
    rel_x, rel_y = ox - hx, oy - hy  # [A, N]
    dist_sq = rel_x * rel_x + rel_y * rel_y
    agent_index = torch.arange(n_agents, device=ox.device).unsqueeze(1)
    candidate = inputs["active"] & (agent_index != inputs["own_index"]) & (dist_sq < neighbor_dist ** 2)
    sort_key = torch.where(candidate, dist_sq, torch.full_like(dist_sq, _INF))
    key, (nx, ny, nvx, nvy, n_radius) = _rank_select(sort_key, (rel_x, rel_y, ovx, ovy, other_radius), n_slots)
    agent_lines = []
    for k in range(n_slots):
        line = agent_half_planes((nx[k], ny[k]), (hvx - nvx[k], hvy - nvy[k]), (hvx, hvy),
                                 n_radius[k] + orca_radius, time_horizon, step)
        agent_lines.append((*line, (key[k] < _INF) & (k < max_neighbors)))
    n_walls = inputs["walls"].shape[1]
    if n_walls == 0:
        return agent_lines

    # ---- walls: the ones in range, nearest first, side facing the agent, "already covered" test
    sx, sy, ex, ey = inputs["walls"]  # [W, N]
    # RVO2's leftOf(a, b, c) = det(a − c, b − a): < 0 when c is right of a → b.
    left_of = _det(sx - hx, sy - hy, ex - sx, ey - sy)
    agent_on_right = left_of < 0
    ax, ay = torch.where(agent_on_right, sx, ex), torch.where(agent_on_right, sy, ey)
    bx, by = torch.where(agent_on_right, ex, sx), torch.where(agent_on_right, ey, sy)
    gx, gy = bx - ax, by - ay
    s = (_dot(hx - ax, hy - ay, gx, gy) / _dot(gx, gy, gx, gy).clamp_min(1e-12)).clamp(0.0, 1.0)
    fx, fy = hx - (ax + s * gx), hy - (ay + s * gy)
    wall_dist_sq = fx * fx + fy * fy
    range_sq = (horizon * max_speed + orca_radius) ** 2
    in_range = (wall_dist_sq < range_sq) & (left_of != 0)
    wall_key = torch.where(in_range, wall_dist_sq, torch.full_like(wall_dist_sq, _INF))
    wall_key, (ax, ay, bx, by) = _rank_select(wall_key, (ax, ay, bx, by), n_walls)
    inv_horizon = 1.0 / horizon
    margin = inv_horizon * orca_radius
    wall_lines = []
    for k in range(n_walls):
        wpx, wpy, wdx, wdy, created = wall_half_planes(
            (ax[k], ay[k]), (bx[k], by[k]), (hx, hy), (hvx, hvy), orca_radius, horizon)
        # Sequential because a wall can be covered only by walls already accepted.
        scaled_1 = (inv_horizon * (ax[k] - hx), inv_horizon * (ay[k] - hy))
        scaled_2 = (inv_horizon * (bx[k] - hx), inv_horizon * (by[k] - hy))
        covered = torch.zeros_like(created)
        for px, py, dx, dy, kept in wall_lines:
            inside_1 = _det(scaled_1[0] - px, scaled_1[1] - py, dx, dy) - margin >= -RVO_EPSILON
            inside_2 = _det(scaled_2[0] - px, scaled_2[1] - py, dx, dy) - margin >= -RVO_EPSILON
            covered = covered | (kept & inside_1 & inside_2)
        wall_lines.append((wpx, wpy, wdx, wdy, (wall_key[k] < _INF) & created & ~covered))
    return wall_lines + agent_lines


# ------------------------------------------------------------- tracking with a unicycle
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
    lines = [tuple(c.unsqueeze(-1) for c in line) for line in _unbind_lines(point, direction, valid)]
    return _ray_speed_interval(lines, unit_heading[..., 0], unit_heading[..., 1])


def _ray_speed_interval(lines, ux, uy):
    """:func:`ray_speed_interval` on a list of lines; ``(ux, uy)`` broadcast against them."""
    high = torch.full_like(ux, _INF)
    low = torch.full_like(ux, -_INF)
    for px, py, dx, dy, valid in lines:
        along = _det(dx, dy, ux, uy)
        upper = valid & (along < -RVO_EPSILON)
        lower = valid & (along > RVO_EPSILON)
        bound = _det(dx, dy, px, py) / torch.where(upper | lower, along, torch.ones_like(along))
        high = torch.where(upper, torch.minimum(high, bound), high)
        low = torch.where(lower, torch.maximum(low, bound), low)
    return low, high


def track_velocity(target, heading, v_pref, max_turn, lines, turn_fractions):
    """Unicycle action tracking the ORCA velocity while respecting the half-planes.

    Each human tries the exact turn towards ``target`` (clipped to ``±max_turn``) and the turns
    ``turn_fractions · max_turn``; along each resulting heading it takes the speed closest to the
    target's projection inside the interval the half-planes leave (:func:`ray_speed_interval`).
    Where the exact turn's projected speed is admissible as it is, nothing gets closer to the
    target and it is kept; elsewhere the admissible turn closest to the target wins (the least
    violating one if none is admissible).

    Args:
        target: ``(x, y)`` ORCA velocity (m/s), tensors of shape ``S``.
        heading: ``S`` rad. v_pref: ``S`` m/s. max_turn: ``S`` rad, ``ω_max·dt``.
        lines: the ORCA lines, tensors of shape ``S``.
        turn_fractions: the tried turns as fractions of ``max_turn`` (Python floats).

    Returns:
        ``(speed_fraction, turn_fraction)``: the normalised action ``(v / v_pref ∈ [0, 1],
        ω / ω_max ∈ [−1, 1])``, tensors of shape ``S``.
    """
    tx, ty = target
    target_speed = (tx * tx + ty * ty).sqrt()
    exact = wrap_angle(torch.atan2(ty, tx) - heading)
    exact = torch.where(target_speed < 1e-6, torch.zeros_like(exact), exact)
    exact = torch.maximum(torch.minimum(exact, max_turn), -max_turn)
    safe_max_turn = max_turn.clamp_min(1e-9)
    best_score = best_speed = best_turn = exact_kept = exact_speed = None
    for turn in [exact] + [fraction * max_turn for fraction in turn_fractions]:  # the exact turn first
        ux, uy = torch.cos(heading + turn), torch.sin(heading + turn)
        low, high = _ray_speed_interval(lines, ux, uy)
        low = low.clamp_min(0.0)
        high = torch.minimum(high, v_pref)
        admissible = low <= high
        projection = torch.minimum(_dot(ux, uy, tx, ty).clamp_min(0.0), v_pref)
        inside = torch.maximum(torch.minimum(projection, high), low)
        speed = torch.where(admissible, inside, 0.5 * (low + high).clamp(0.0))
        speed = torch.minimum(speed.clamp_min(0.0), v_pref)
        error = ((speed * ux - tx) ** 2 + (speed * uy - ty) ** 2).sqrt()
        # Admissible turns first (by tracking error), then the least violating ones; ties (e.g.
        # standing still on several headings) go to the turn closest to the exact one, which
        # keeps mirrored scenes mirrored; equal scores keep the earlier turn.
        score = torch.where(admissible, error, 1e3 + (low - high)) + 1e-4 * (turn - exact).abs() / safe_max_turn
        if best_score is None:
            best_score, best_speed, best_turn = score, speed, turn
            exact_kept, exact_speed = admissible & (inside == projection), speed
            continue
        better = score < best_score
        best_score = torch.where(better, score, best_score)
        best_speed = torch.where(better, speed, best_speed)
        best_turn = torch.where(better, turn, best_turn)
    chosen_speed = torch.where(exact_kept, exact_speed, best_speed)
    chosen_turn = torch.where(exact_kept, exact, best_turn)
    # The clamps only absorb float rounding of ratios that are within bounds by construction.
    return (chosen_speed / v_pref).clamp(0.0, 1.0), (chosen_turn / max_turn).clamp(-1.0, 1.0)


# --------------------------------------------------------------- the two batched kernels
def _orca_main(inputs, n_slots, turn_fractions):
    """Lines, 2-D program and (unicycle: ``turn_fractions`` not None) tracking of the ``N = B·H`` humans.

    Args:
        inputs: :func:`solver_inputs`.
        n_slots: agent slots per human.
        turn_fractions: :attr:`ORCA.turn_candidates`, or ``None`` for holonomic humans.

    Returns:
        ``(lines, x, y, fail_line, action)``, tensors ``[N]``; ``action`` is ``None`` or ``[N, 2]``.
    """
    lines = orca_lines(inputs, n_slots)
    hx, hy, _, _, goal_x, goal_y, heading, v_pref, max_turn, step, _, max_speed = inputs["own"]
    to_goal_x, to_goal_y = goal_x - hx, goal_y - hy
    distance = (to_goal_x * to_goal_x + to_goal_y * to_goal_y).sqrt()
    # straight to the goal at max_speed, slowing so as not to overshoot it (as goal_velocity)
    scale = torch.minimum(max_speed, distance / step) / distance.clamp_min(1e-9)
    x, y, fail_line = _linear_program_2(lines, max_speed, (to_goal_x * scale, to_goal_y * scale), False)
    action = None
    if turn_fractions is not None:
        action = torch.stack(track_velocity((x, y), heading, v_pref, max_turn, lines, turn_fractions), -1)
    return lines, x, y, fail_line, action


def _orca_fallback(lines, n_walls, fail_line, max_speed, result, heading, v_pref, max_turn, turn_fractions):
    """3-D program and tracking of the rows ``[R]`` where the 2-D program failed."""
    x, y = _linear_program_3(lines, n_walls, fail_line, max_speed, result)
    action = None
    if turn_fractions is not None:
        action = torch.stack(track_velocity((x, y), heading, v_pref, max_turn, lines, turn_fractions), -1)
    return x, y, action


# ----------------------------------------------------------------------------- the model
class ORCA(CrowdModel):
    """Optimal Reciprocal Collision Avoidance for the humans of ``CrowdEnv`` (RVO2's algorithm).

    Each human takes the velocity closest to its preferred velocity (straight to the goal at
    ``v_pref``, slowing down so as not to overshoot it) inside the ORCA half-planes of its
    ``max_neighbors`` nearest active agents within ``neighbor_dist`` (the robot included, as an
    agent that is assumed to take half of the avoidance) and of the walls within
    ``time_horizon_obst · v_pref + radius``. Defaults follow CrowdNav: neighbour distance 10 m,
    10 neighbours, horizons 5 s, radius + 0.01 m, maximum speed ``v_pref``.

    Unicycle humans then track that velocity on a heading they can reach in one step while
    staying inside the half-planes (:func:`track_velocity`).

    Args:
        neighbor_dist: m, centre-to-centre range of the agents considered.
        max_neighbors: number of nearest agents considered.
        time_horizon: s, agent-agent horizon.
        time_horizon_obst: s, agent-wall horizon.
        safety_space: m added to each human's radius in the half-planes (not in the env).
        kinematics: ``"unicycle"`` or ``"holonomic"`` humans.
        compile_solver: ``torch.compile`` the batched solver: ``"auto"`` (default) once one call
            decides for at least :data:`AUTO_COMPILE_MIN_HUMANS` humans (``B·H``), ``True``
            always, ``False`` never. Compiling takes seconds to a minute per input shape (a
            one-line :class:`~torchrl_crowd.sim.compile.CompileNotice` says so); a failed
            compilation falls back to the eager solver with a warning. Both compute the same.

    Example:
        >>> from torchrl_crowd.envs import CrowdEnv
        >>> env = CrowdEnv(scenario="circle_cross", num_envs=4, n_humans=5, robot=False)
        >>> rollout = env.rollout(100, policy=ORCA())
    """

    #: Turn rates tried by unicycle humans, as fractions of ``ω_max`` (plus the exact turn).
    turn_candidates = (-1.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 1.0)

    def __init__(
        self,
        neighbor_dist: float = 10.0,
        max_neighbors: int = 10,
        time_horizon: float = 5.0,
        time_horizon_obst: float = 5.0,
        safety_space: float = 0.01,
        kinematics: str = "unicycle",
        compile_solver: bool | str = "auto",
    ) -> None:
        super().__init__(kinematics=kinematics)
        self.neighbor_dist = check_positive("neighbor_dist", neighbor_dist)
        self.max_neighbors = check_positive_int("max_neighbors", max_neighbors, allow_zero=True)
        self.time_horizon = check_positive("time_horizon", time_horizon)
        self.time_horizon_obst = check_positive("time_horizon_obst", time_horizon_obst)
        self.safety_space = check_positive("safety_space", safety_space, allow_zero=True)
        self.compile_solver = check_compile_choice("compile_solver", compile_solver)
        self._main = MaybeCompiled(_orca_main, "the ORCA solver", compile_solver, AUTO_COMPILE_MIN_HUMANS)
        self._fallback = MaybeCompiled(_orca_fallback, "the ORCA fallback program", compile_solver,
                                       AUTO_COMPILE_MIN_HUMANS, dynamic=True)
        self._tracked = None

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
        """ORCA velocity of every human ``[B, H, 2]`` (m/s).

        Unicycle humans get their tracking action computed in the same pass over the half-planes;
        :meth:`velocity_to_action`, which runs right after in the same forward call, returns it.
        """
        active = world.get("active")
        batch, n_agents = active.shape
        size = batch * n_humans
        params = self.agent_parameters(world, n_humans)
        max_neighbors = params["max_neighbors"]
        n_slots = min(int(max_neighbors.max()) if max_neighbors.numel() else 0, n_agents - 1)
        fractions = tuple(self.turn_candidates) if self.kinematics == "unicycle" else None
        inputs = solver_inputs(world, params, n_humans, self.safety_space)
        lines, x, y, fail_line, action = self._main(size, inputs, n_slots, fractions)
        velocity = torch.stack((x, y), -1)  # [N, 2]
        rows = (fail_line < len(lines)).nonzero(as_tuple=True)[0]
        if rows.numel() > 0:
            # Only the infeasible humans run the (cubic) fallback; padding the rows (with copies
            # of the first) keeps the number of shapes the compiled fallback sees small.
            count = rows.numel()
            padded = -(-count // _FALLBACK_ROWS_MULTIPLE) * _FALLBACK_ROWS_MULTIPLE
            take = torch.cat((rows, rows[:1].expand(padded - count)))
            own = inputs["own"][:, take]
            fx, fy, fixed_action = self._fallback(
                size, [tuple(c[take] for c in line) for line in lines], world.get("walls").shape[1], fail_line[take],
                own[11], (x[take], y[take]), own[6], own[7], own[8], fractions,
            )
            velocity = velocity.index_copy(0, rows, torch.stack((fx, fy), -1)[:count])
            if action is not None:
                action = action.index_copy(0, rows, fixed_action[:count])
        velocity = velocity.reshape(batch, n_humans, 2)
        if action is not None:
            action = action.reshape(batch, n_humans, 2)
        self._tracked = (velocity, action, lines)
        return velocity

    def velocity_to_action(self, world: TensorDictBase, n_humans: int, velocity: torch.Tensor) -> torch.Tensor:
        """Env action tracking the ORCA velocity; unicycle humans also respect the half-planes.

        A unicycle human moves along its heading after this step's turn, not along the ORCA
        velocity, and the sideways error would leave the permitted region (and break the
        reciprocity the other agents count on). So each human tries a few turns and keeps the
        admissible one closest to the ORCA velocity (:func:`track_velocity`). Holonomic humans
        follow the ORCA velocity exactly.
        """
        if self.kinematics == "holonomic":
            return super().velocity_to_action(world, n_humans, velocity)
        tracked_velocity, tracked_action, lines = self._tracked
        if velocity is tracked_velocity:
            return tracked_action
        # A velocity other than the one desired_velocity just returned: track it on the same lines.
        batch = velocity.shape[0]
        flat = lambda tensor: tensor.reshape(batch * n_humans)  # noqa: E731
        max_turn = world.get("omega_max")[:, :n_humans] * world.get("dt")
        speed, turn = track_velocity((flat(velocity[..., 0]), flat(velocity[..., 1])),
                                     flat(world.get("heading")[:, :n_humans]), flat(world.get("v_pref")[:, :n_humans]),
                                     flat(max_turn), lines, tuple(self.turn_candidates))
        return torch.stack((speed, turn), -1).reshape(batch, n_humans, 2)
