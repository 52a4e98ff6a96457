"""Pure tensor geometry: ray casting against discs and wall segments, distances, overlaps.

Every function is batched over leading dims and device-agnostic. The swept tests treat a step as
the straight move from the agent's start to its end position (what both kinematic models do
within one step), so contacts are found at any step length, not only where the step ends. The ray cast keeps only
``[chunk, A, R]`` temporaries alive: objects are visited one at a time with a running minimum
(never a ``[B, A, objects, R]`` intermediate), and the env batch is processed in chunks small
enough to stay in cache.
"""
from __future__ import annotations

import math

import torch

__all__ = [
    "ray_offsets",
    "cast_rays",
    "point_segment_distance",
    "disc_segment_overlap",
    "pairwise_surface_distance",
    "disc_overlaps",
    "segment_segment_distance",
    "swept_disc_segment_contact",
    "swept_pairwise_surface_distance",
    "swept_disc_contacts",
    "wrap_angle",
]


def wrap_angle(angle: torch.Tensor) -> torch.Tensor:
    """Wraps angles (rad, any shape) into ``[-π, π)``."""
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


def ray_offsets(n_rays: int, fov: float, device=None, dtype=torch.float32) -> torch.Tensor:
    """Ray directions relative to the heading, evenly over a field of view centred on it.

    Args:
        n_rays: number of rays ``R`` (≥ 1).
        fov: field of view in radians, ``0 < fov ≤ 2π``.

    Returns:
        ``[R]`` angles in radians. For a full circle ray ``i`` is at ``−π + 2π·i/R`` (ray ``R//2``
        looks straight ahead, no duplicate ray at ±π); otherwise ray ``i`` is at
        ``−fov/2 + fov·i/(R−1)`` so the first and last rays lie on the FOV edges.
    """
    if n_rays < 1:
        raise ValueError(f"n_rays must be >= 1, got {n_rays}")
    if not (0 < fov <= 2 * math.pi + 1e-9):
        raise ValueError(f"fov must be in (0, 2π] radians, got {fov}")
    if fov >= 2 * math.pi - 1e-9:
        idx = torch.arange(n_rays, device=device, dtype=dtype)
        return -math.pi + 2 * math.pi * idx / n_rays
    if n_rays == 1:
        return torch.zeros(1, device=device, dtype=dtype)
    return torch.linspace(-fov / 2, fov / 2, n_rays, device=device, dtype=dtype)


def _cast_chunk(
    origins: torch.Tensor,
    headings: torch.Tensor,
    ray_cos: torch.Tensor,
    ray_sin: torch.Tensor,
    disc_centers: torch.Tensor,
    disc_radii: torch.Tensor,
    segments: torch.Tensor,
    max_range: float,
) -> torch.Tensor:
    """Ray cast of one env chunk; see :func:`cast_rays` for shapes. Works in each agent's frame
    so the per-ray work is a dot product with constant ray directions (no per-step trig over rays).
    """
    cos_h = torch.cos(headings).unsqueeze(-1)  # [b, A, 1]
    sin_h = torch.sin(headings).unsqueeze(-1)
    ranges = torch.full(origins.shape[:2] + ray_cos.shape[-1:], max_range, dtype=origins.dtype, device=origins.device)
    n_discs = disc_centers.shape[1]
    for j in range(n_discs):
        rel = disc_centers[:, j : j + 1, :] - origins  # [b, A, 2] world frame
        # rotate into the agent frame (x forward, y left)
        fwd = rel[..., 0:1] * cos_h + rel[..., 1:2] * sin_h  # [b, A, 1]
        left = -rel[..., 0:1] * sin_h + rel[..., 1:2] * cos_h
        radius = disc_radii[:, j].view(-1, 1, 1)  # [b,1,1]; 0 => not present
        dist2 = fwd * fwd + left * left
        along = fwd * ray_cos + left * ray_sin  # [b, A, R] distance along the ray to the foot point
        perp2 = dist2 - along * along
        half_chord2 = radius * radius - perp2
        hit_t = along - torch.sqrt(half_chord2.clamp_min(0.0))
        inside = dist2 < radius * radius  # origin within the disc (overlap): range 0
        hit = (half_chord2 >= 0) & (hit_t >= 0) & (radius > 0)
        hit_t = torch.where(inside & (dist2 > 1e-12), torch.zeros_like(hit_t), hit_t)
        hit = hit | (inside & (dist2 > 1e-12))
        ranges = torch.minimum(ranges, torch.where(hit, hit_t, max_range))
    n_segments = segments.shape[1]
    for k in range(n_segments):
        start = segments[:, k : k + 1, 0, :] - origins  # [b, A, 2] segment start relative to origin
        edge = (segments[:, k, 1, :] - segments[:, k, 0, :]).unsqueeze(1)  # [b, 1, 2]
        sx = start[..., 0:1] * cos_h + start[..., 1:2] * sin_h
        sy = -start[..., 0:1] * sin_h + start[..., 1:2] * cos_h
        ex = edge[..., 0:1] * cos_h + edge[..., 1:2] * sin_h
        ey = -edge[..., 0:1] * sin_h + edge[..., 1:2] * cos_h
        # solve t·d = s + u·e  →  t = (s × e)/(d × e), u = (s × d)/(d × e)
        denom = ray_cos * ey - ray_sin * ex  # [b, A, R]
        t_num = sx * ey - sy * ex  # [b, A, 1]
        u_num = sx * ray_sin - sy * ray_cos  # [b, A, R]
        safe = denom.abs() > 1e-9
        denom = torch.where(safe, denom, 1.0)
        t = t_num / denom
        u = u_num / denom
        hit = safe & (t >= 0) & (u >= 0) & (u <= 1)
        ranges = torch.minimum(ranges, torch.where(hit, t, max_range))
    return ranges


def cast_rays(
    origins: torch.Tensor,
    headings: torch.Tensor,
    ray_angles: torch.Tensor,
    disc_centers: torch.Tensor,
    disc_radii: torch.Tensor,
    segments: torch.Tensor,
    max_range: float,
    chunk_rays: int = 1 << 18,
    kernel=None,
) -> torch.Tensor:
    """Ranges of rays from each agent to the nearest disc or wall segment.

    Args:
        origins: ``[B, A, 2]`` ray origins (agent centres), metres.
        headings: ``[B, A]`` agent headings, rad.
        ray_angles: ``[A, R]`` ray directions relative to each agent's heading, rad (agents may
            have different FOVs but share ``R``).
        disc_centers: ``[B, D, 2]`` disc centres; an agent's own disc is skipped automatically
            (its centre coincides with the ray origin).
        disc_radii: ``[B, D]`` radii in metres; ``0`` marks an absent disc (never hit).
        segments: ``[B, W, 2, 2]`` wall segments ``(start, end)``; ``W`` may be 0.
        max_range: ranges are clipped to this value (metres).
        chunk_rays: the env batch is processed in chunks of about this many rays.
        kernel: optional compiled replacement of the per-chunk function (same signature).

    Returns:
        ``[B, A, R]`` ranges in ``[0, max_range]`` metres. A ray starting inside another disc reads 0.
    """
    batch, n_agents = origins.shape[:2]
    n_rays = ray_angles.shape[-1]
    ray_cos = torch.cos(ray_angles).unsqueeze(0)  # [1, A, R]
    ray_sin = torch.sin(ray_angles).unsqueeze(0)
    fn = kernel or _cast_chunk
    chunk = max(1, chunk_rays // max(1, n_agents * n_rays))
    if chunk >= batch:
        return fn(origins, headings, ray_cos, ray_sin, disc_centers, disc_radii, segments, max_range)
    out = origins.new_empty(batch, n_agents, n_rays)
    for lo in range(0, batch, chunk):  # chunks of envs keep the temporaries cache-sized
        hi = min(batch, lo + chunk)
        out[lo:hi] = fn(origins[lo:hi], headings[lo:hi], ray_cos, ray_sin, disc_centers[lo:hi], disc_radii[lo:hi],
                        segments[lo:hi], max_range)
    return out


def point_segment_distance(points: torch.Tensor, segments: torch.Tensor) -> torch.Tensor:
    """Euclidean distance from points to segments.

    Args:
        points: ``[B, A, 2]``.
        segments: ``[B, W, 2, 2]``.

    Returns:
        ``[B, A, W]`` distances in metres (``W`` may be 0).
    """
    # per coordinate on [B, A, W] planes: ~2x faster on CPU than ops over a trailing dim of 2
    start_x, start_y = segments[:, None, :, 0, 0], segments[:, None, :, 0, 1]  # [B, 1, W]
    edge_x, edge_y = segments[:, None, :, 1, 0] - start_x, segments[:, None, :, 1, 1] - start_y
    x, y = points[:, :, None, 0], points[:, :, None, 1]  # [B, A, 1]
    rel_x, rel_y = x - start_x, y - start_y  # [B, A, W]
    edge_len2 = (edge_x * edge_x + edge_y * edge_y).clamp_min(1e-12)
    u = ((rel_x * edge_x + rel_y * edge_y) / edge_len2).clamp(0.0, 1.0)
    away_x, away_y = x - (start_x + u * edge_x), y - (start_y + u * edge_y)
    return (away_x * away_x + away_y * away_y).sqrt()


def disc_segment_overlap(centers: torch.Tensor, radii: torch.Tensor, segments: torch.Tensor) -> torch.Tensor:
    """Whether each disc touches any wall segment.

    Args:
        centers: ``[B, A, 2]``; radii: ``[B, A]``; segments: ``[B, W, 2, 2]``.

    Returns:
        ``[B, A]`` bool, true when the distance to the nearest segment is below the radius.
    """
    if segments.shape[1] == 0:
        return torch.zeros(centers.shape[:2], dtype=torch.bool, device=centers.device)
    return (point_segment_distance(centers, segments) < radii.unsqueeze(-1)).any(-1)


def pairwise_surface_distance(centers: torch.Tensor, radii: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
    """Surface-to-surface distances between discs.

    Args:
        centers: ``[B, A, 2]``; radii: ``[B, A]``; present: ``[B, A]`` bool.

    Returns:
        ``[B, A, A]`` distances ``|p_i − p_j| − r_i − r_j`` in metres (negative when
        overlapping); ``+inf`` on the diagonal and for pairs with an absent disc.
    """
    x, y = centers[..., 0], centers[..., 1]  # per coordinate, as point_segment_distance
    dx, dy = x[:, :, None] - x[:, None, :], y[:, :, None] - y[:, None, :]
    dist = (dx * dx + dy * dy).sqrt() - (radii[:, :, None] + radii[:, None, :])  # r_i + r_j == r_j + r_i: exactly symmetric
    n = centers.shape[1]
    valid = present[:, :, None] & present[:, None, :]
    valid = valid & ~torch.eye(n, dtype=torch.bool, device=centers.device)
    return torch.where(valid, dist, math.inf)


def disc_overlaps(centers: torch.Tensor, radii: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
    """Whether each present disc overlaps another present disc: ``[B, A]`` bool (symmetric)."""
    return (pairwise_surface_distance(centers, radii, present) < 0).any(-1)


#: slack (m) added to the cheap bounds that select the agents and pairs given the exact swept test
SWEEP_SLACK = 1e-3


# The swept tests below work per coordinate, on (x, y) pairs of tensors over the leading dims, rather
# than on [..., 2] tensors: no op runs over a trailing dim of 2, so both eager torch and a compiled step
# vectorise over the agents and walls (the compiled dense tests 1.6-2.4x faster, docs/benchmarks.md).
def _xy(points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``[..., 2]`` → ``(x [...], y [...])``."""
    return points[..., 0], points[..., 1]


def _point_to_segment_xy(px, py, sx, sy, ex, ey) -> torch.Tensor:
    """Distance from the points ``(px, py)`` to the segments ``start + u·edge, u ∈ [0, 1]`` (all broadcast):
    metres. A zero-length segment is its start point."""
    rx, ry = px - sx, py - sy
    u = ((rx * ex + ry * ey) / (ex * ex + ey * ey).clamp_min(1e-12)).clamp(0.0, 1.0)
    ax, ay = rx - u * ex, ry - u * ey
    return (ax * ax + ay * ay).sqrt()


def _point_to_segment(points: torch.Tensor, start: torch.Tensor, edge: torch.Tensor) -> torch.Tensor:
    """Distance from ``points`` to the segments ``start + u·edge, u ∈ [0, 1]`` (all ``[..., 2]``,
    broadcast): ``[...]`` metres. A zero-length segment is its start point."""
    return _point_to_segment_xy(*_xy(points), *_xy(start), *_xy(edge))


def linear_closest_approach(relative_start: torch.Tensor, relative_end: torch.Tensor) -> torch.Tensor:
    """Smallest norm of a relative position moving in a straight line over a step.

    Args:
        relative_start, relative_end: ``[..., 2]`` the position of one disc relative to another at the
            start and at the end of the step (m), broadcast.

    Returns:
        ``[...]`` metres: the closest centre distance of the two during the step.
    """
    return _point_to_segment(torch.zeros_like(relative_start), relative_start, relative_end - relative_start)


def _segment_segment_distance_xy(sx, sy, ex, ey, ax, ay, bx, by, at_end=None) -> torch.Tensor:
    """:func:`segment_segment_distance` of the moves ``(sx, sy) → (ex, ey)`` to the walls ``(ax, ay) → (bx, by)``,
    per coordinate (broadcast); ``at_end``: the distance of the move's end to the wall as
    :func:`point_segment_distance` gives it (computed here per coordinate when not given)."""
    wx, wy = bx - ax, by - ay
    if at_end is None:
        at_end = _point_to_segment_xy(ex, ey, ax, ay, wx, wy)
    at_start = _point_to_segment_xy(sx, sy, ax, ay, wx, wy)
    mx, my = ex - sx, ey - sy
    from_a = _point_to_segment_xy(ax, ay, sx, sy, mx, my)  # wall endpoints to the move
    from_b = _point_to_segment_xy(bx, by, sx, sy, mx, my)
    # proper crossing: each segment's endpoints strictly on both sides of the other's line
    # (touching and collinear cases already read 0 through the endpoint distances)
    side_a = mx * (ay - sy) - my * (ax - sx)
    side_b = mx * (by - sy) - my * (bx - sx)
    side_start = wx * (sy - ay) - wy * (sx - ax)
    side_end = wx * (ey - ay) - wy * (ex - ax)
    crosses = (side_a * side_b < 0) & (side_start * side_end < 0)
    closest = torch.minimum(torch.minimum(at_end, at_start), torch.minimum(from_a, from_b))
    return torch.where(crosses, torch.zeros_like(closest), closest)


def _walls_xy(segments: torch.Tensor):
    """``[B, W, 2, 2]`` walls → ``(ax, ay, bx, by)``, each ``[B, 1, W]`` (broadcast against ``[B, A, 1]``)."""
    return (segments[:, None, :, 0, 0], segments[:, None, :, 0, 1], segments[:, None, :, 1, 0],
            segments[:, None, :, 1, 1])


def segment_segment_distance(starts: torch.Tensor, ends: torch.Tensor, segments: torch.Tensor) -> torch.Tensor:
    """Distance between each agent's move (the segment ``start → end``) and each wall segment.

    Args:
        starts, ends: ``[B, A, 2]`` positions before and after the step, metres.
        segments: ``[B, W, 2, 2]`` wall segments ``(start, end)``.

    Returns:
        ``[B, A, W]`` metres: 0 where the move crosses the wall, else the smallest of the four
        endpoint-to-segment distances. The distance from ``ends`` is computed exactly as
        :func:`point_segment_distance` does, so the result never exceeds it.
    """
    column = lambda t: t.unsqueeze(-1)  # noqa: E731  [B, A] -> [B, A, 1]
    return _segment_segment_distance_xy(column(starts[..., 0]), column(starts[..., 1]), column(ends[..., 0]),
                                        column(ends[..., 1]), *_walls_xy(segments),
                                        at_end=point_segment_distance(ends, segments))


def _first_wall_contact(
    starts: torch.Tensor, ends: torch.Tensor, radii: torch.Tensor, segments: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Exact swept disc–segment test of every agent against every wall (shapes of
    :func:`swept_disc_segment_contact`): ``(touching [B, A] bool, fraction [B, A])``, the fraction
    ``+inf`` where no wall is touched."""
    radius = radii.unsqueeze(-1)  # [B, A, 1]
    sx, sy, ex, ey = (t.unsqueeze(-1) for t in (starts[..., 0], starts[..., 1], ends[..., 0], ends[..., 1]))
    ax, ay, bx, by = _walls_xy(segments)  # [B, 1, W]
    at_end = point_segment_distance(ends, segments)  # as the end-of-step overlap test computes it
    touching = _segment_segment_distance_xy(sx, sy, ex, ey, ax, ay, bx, by, at_end=at_end) < radius  # [B, A, W]
    mx, my = ex - sx, ey - sy  # the move
    wx, wy = bx - ax, by - ay  # the wall's edge
    length = (wx * wx + wy * wy).sqrt()
    safe_length = length.clamp_min(1e-12)
    tx, ty = wx / safe_length, wy / safe_length  # the wall's tangent
    rx, ry = sx - ax, sy - ay
    # the flat sides of the capsule around the wall: |h(t)| = r with the foot point on the wall
    h0, h_rate = tx * ry - ty * rx, tx * my - ty * mx
    along0, along_rate = rx * tx + ry * ty, mx * tx + my * ty
    closing = -torch.where(h0 >= 0, 1.0, -1.0) * h_rate  # > 0 when moving towards the wall's line
    t_side = (h0.abs() - radius) / torch.where(closing > 0, closing, 1.0)
    foot = along0 + t_side * along_rate
    on_wall = (foot >= 0) & (foot <= length) & (length > 1e-9)
    t_first = torch.where((closing > 0) & (h0.abs() >= radius) & on_wall & (t_side <= 1), t_side, math.inf)
    already = (h0.abs() < radius) & (along0 >= 0) & (along0 <= length) & (length > 1e-9)
    t_first = torch.where(already, torch.zeros_like(t_first), t_first)
    # the round caps: |start + t·move − endpoint| = r, the smaller root
    speed2 = mx * mx + my * my
    for px, py in ((ax, ay), (bx, by)):
        ox, oy = sx - px, sy - py
        half_b = ox * mx + oy * my
        c = (ox * ox + oy * oy) - radius * radius
        disc = half_b * half_b - speed2 * c
        root = c / (torch.sqrt(disc.clamp_min(0.0)) - half_b).clamp_min(1e-30)  # = (−b − √disc)/a, stable
        t_cap = torch.where((c > 0) & (half_b < 0) & (disc >= 0) & (root <= 1), root, math.inf)
        t_first = torch.minimum(t_first, torch.where(c <= 0, torch.zeros_like(t_cap), t_cap))
    # a wall passed closer than r for which rounding found no root is grazed, not crossed: keep the end
    t_first = torch.where(touching, torch.where(torch.isfinite(t_first), t_first, 1.0), math.inf)
    return touching.any(-1), t_first.amin(-1)


def swept_disc_segment_contact(
    starts: torch.Tensor, ends: torch.Tensor, radii: torch.Tensor, segments: torch.Tensor,
    at_end: torch.Tensor | None = None, dense: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Continuous wall test: does a disc moving in a straight line touch a wall, and when first?

    Args:
        starts, ends: ``[B, A, 2]`` disc centres before and after the step, metres.
        radii: ``[B, A]`` metres.
        segments: ``[B, W, 2, 2]`` wall segments; ``W`` may be 0.
        at_end: ``[B, A, W]`` :func:`point_segment_distance` of ``ends`` when the caller has it
            (e.g. from a compiled kernel); computed here otherwise.

    Returns:
        ``(contact [B, A] bool, fraction [B, A] float)``. ``contact`` is true when the disc comes
        closer than its radius to some wall anywhere along the move (always where
        :func:`disc_segment_overlap` is true at ``ends``). ``fraction`` ``∈ [0, 1]`` is the part of
        the move done at the first touch (distance = radius), so ``starts + fraction·(ends − starts)``
        is the contact point, on the agent's side of every wall; 1 where there is no contact.

    Only a moving disc whose end lies within radius + move length (+ :data:`SWEEP_SLACK`) of a
    wall can touch one during the move; the exact test runs on those alone (gathered with
    ``nonzero``), or, with ``dense=True``, on every disc with the others' results discarded: the same
    numbers without a data-dependent shape, for a compiled step.
    """
    batch, n_agents = starts.shape[:2]
    contact = torch.zeros(batch, n_agents, dtype=torch.bool, device=starts.device)
    fraction = torch.ones(batch, n_agents, dtype=starts.dtype, device=starts.device)
    if segments.shape[1] == 0:
        return contact, fraction
    if at_end is None:
        at_end = point_segment_distance(ends, segments)  # [B, A, W]
    reach = torch.linalg.vector_norm(ends - starts, dim=-1)  # [B, A] metres moved
    radius = radii.unsqueeze(-1)
    contact = (at_end < radius).any(-1)  # the end-of-step overlap, as disc_segment_overlap
    # a disc that does not move is tested by its end overlap alone
    near = (at_end < radius + reach.unsqueeze(-1) + SWEEP_SLACK).any(-1) & (reach > 0)
    if dense:
        touching, first = _first_wall_contact(starts, ends, radii, segments)
        contact = contact | (near & touching)
        first = torch.where(torch.isfinite(first), first, 1.0).clamp(0.0, 1.0)
        fraction = torch.where(near, first, fraction)
        return contact, torch.where(contact, fraction, torch.ones_like(fraction))
    env_index, agent = near.nonzero(as_tuple=True)
    if env_index.numel():
        touching, first = _first_wall_contact(starts[env_index, agent].unsqueeze(1), ends[env_index, agent].unsqueeze(1),
                                              radii[env_index, agent].unsqueeze(1), segments[env_index])
        contact[env_index, agent] = contact[env_index, agent] | touching[:, 0]
        fraction[env_index, agent] = torch.where(torch.isfinite(first[:, 0]), first[:, 0], 1.0).clamp(0.0, 1.0)
    return contact, torch.where(contact, fraction, torch.ones_like(fraction))


def _closest_approach(start_i, end_i, stop_i, start_j, end_j, stop_j) -> torch.Tensor:
    """Smallest centre distance of two discs over a step (broadcast shapes, points ``[..., 2]``,
    stop fractions ``[...]``): each moves straight from ``start`` to ``end`` during the part
    ``stop`` of the step, then stays. The relative position is linear between the knots
    ``0, min(stop), max(stop), 1``, so the minimum is a point-to-segment distance per piece."""
    early, late = torch.minimum(stop_i, stop_j), torch.maximum(stop_i, stop_j)
    (six, siy), (eix, eiy), (sjx, sjy), (ejx, ejy) = (_xy(p) for p in (start_i, end_i, start_j, end_j))

    def position(time, sx, sy, ex, ey, stop):
        at_end = time >= stop  # stop = 0 reads ``end``
        fraction = time / stop
        return torch.where(at_end, ex, sx + fraction * (ex - sx)), torch.where(at_end, ey, sy + fraction * (ey - sy))

    def relative(time):
        (xi, yi), (xj, yj) = position(time, six, siy, eix, eiy, stop_i), position(time, sjx, sjy, ejx, ejy, stop_j)
        return xi - xj, yi - yj

    knots = [(six - sjx, siy - sjy), relative(early), relative(late), (eix - ejx, eiy - ejy)]
    closest = (knots[0][0] * knots[0][0] + knots[0][1] * knots[0][1]).sqrt()
    zero = torch.zeros_like(closest)
    for (bx, by), (ax, ay) in zip(knots[:-1], knots[1:]):
        closest = torch.minimum(closest, _point_to_segment_xy(zero, zero, bx, by, ax - bx, ay - by))
    return closest


def swept_pairwise_surface_distance(
    starts: torch.Tensor,
    ends: torch.Tensor,
    radii: torch.Tensor,
    present: torch.Tensor,
    stop_fraction: torch.Tensor | None = None,
) -> torch.Tensor:
    """Smallest surface-to-surface distance of every pair of discs during a step (closest approach).

    Disc ``i`` moves in a straight line from ``starts[i]`` and reaches ``ends[i]`` at the part
    ``stop_fraction[i]`` of the step, then stays there (a disc stopped by a wall).

    Args:
        starts, ends: ``[B, A, 2]`` metres; radii: ``[B, A]``; present: ``[B, A]`` bool.
        stop_fraction: ``[B, A]`` in ``[0, 1]`` (default 1: every disc moves the whole step).

    Returns:
        ``[B, A, A]`` metres, symmetric, ``+inf`` on the diagonal and for pairs with an absent disc;
        never above :func:`pairwise_surface_distance` at ``ends``. A pair that touches or passes
        through each other during the step reads negative. Every pair is evaluated;
        :func:`swept_disc_contacts` gives the same contacts at the cost of the close pairs only.
    """
    if stop_fraction is None:
        stop_fraction = torch.ones_like(radii)
    centre = _closest_approach(starts[:, :, None], ends[:, :, None], stop_fraction[:, :, None],
                               starts[:, None], ends[:, None], stop_fraction[:, None])
    swept = centre - radii[:, :, None] - radii[:, None, :]
    swept = torch.minimum(swept, swept.transpose(1, 2))  # exact symmetry whatever the rounding
    at_end = pairwise_surface_distance(ends, radii, present)  # +inf marks the pairs that do not count
    return torch.where(torch.isinf(at_end), at_end, torch.minimum(at_end, swept))


def swept_disc_contacts(
    starts: torch.Tensor,
    ends: torch.Tensor,
    radii: torch.Tensor,
    present: torch.Tensor,
    stop_fraction: torch.Tensor | None = None,
    surface: torch.Tensor | None = None,
    dense: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Which pairs of discs touch during a step, and their surface distances at its end.

    Same arguments as :func:`swept_pairwise_surface_distance`, and ``surface`` ``[B, A, A]``, the
    :func:`pairwise_surface_distance` at ``ends`` when the caller has it (computed here otherwise).
    A pair can only touch during the
    step if its end distance is below the sum of the two move lengths (+ :data:`SWEEP_SLACK`);
    the closest approach is computed for those pairs alone (pairs at rest keep the end test), or, with
    ``dense=True``, for every pair with the others' results discarded (no data-dependent shape).

    Returns:
        ``(contact [B, A, A] bool, surface [B, A, A] metres)``: ``contact`` is symmetric, false on
        the diagonal and for absent discs, true wherever ``surface < 0`` and wherever
        :func:`swept_pairwise_surface_distance` is negative; ``surface`` is
        :func:`pairwise_surface_distance` at ``ends``.
    """
    if stop_fraction is None:
        stop_fraction = torch.ones_like(radii)
    if surface is None:
        surface = pairwise_surface_distance(ends, radii, present)
    contact = surface < 0
    reach = torch.linalg.vector_norm(ends - starts, dim=-1)  # [B, A]
    n = starts.shape[1]
    upper = torch.ones(n, n, dtype=torch.bool, device=starts.device).triu(1)  # each pair once
    both = reach[:, :, None] + reach[:, None, :]
    close = (surface < both + SWEEP_SLACK) & (both > 0) & ~contact & upper  # +inf is never close
    if dense:
        centre = _closest_approach(starts[:, :, None], ends[:, :, None], stop_fraction[:, :, None],
                                   starts[:, None], ends[:, None], stop_fraction[:, None])
        contact = contact | (close & (centre - radii[:, :, None] - radii[:, None, :] < 0))
        return contact | contact.transpose(1, 2), surface
    env_index, i, j = close.nonzero(as_tuple=True)
    if env_index.numel():
        centre = _closest_approach(starts[env_index, i], ends[env_index, i], stop_fraction[env_index, i],
                                   starts[env_index, j], ends[env_index, j], stop_fraction[env_index, j])
        touched = centre - radii[env_index, i] - radii[env_index, j] < 0
        contact[env_index[touched], i[touched], j[touched]] = True
    return contact | contact.transpose(1, 2), surface
