import math

import pytest
import torch

from torchrl_crowd.sim import (
    cast_rays,
    disc_overlaps,
    disc_segment_overlap,
    pairwise_surface_distance,
    point_segment_distance,
    ray_offsets,
    segment_segment_distance,
    swept_disc_contacts,
    swept_disc_segment_contact,
    swept_pairwise_surface_distance,
    wrap_angle,
)

NO_DISCS = (torch.zeros(1, 0, 2), torch.zeros(1, 0))
NO_WALLS = torch.zeros(1, 0, 2, 2)


def _robot_rays(n=720):
    return ray_offsets(n, 2 * math.pi).unsqueeze(0)


def test_full_circle_offsets_have_a_forward_ray_and_no_duplicate():
    offsets = ray_offsets(720, 2 * math.pi)
    assert offsets.shape == (720,)
    assert offsets[360] == pytest.approx(0.0, abs=1e-6)
    assert offsets[0] == pytest.approx(-math.pi)
    assert offsets[-1] < math.pi - 1e-4


def test_narrow_fov_offsets_span_the_fov_symmetrically():
    offsets = ray_offsets(720, math.radians(110))
    assert offsets[0] == pytest.approx(-math.radians(55), abs=1e-6)
    assert offsets[-1] == pytest.approx(math.radians(55), abs=1e-6)
    assert torch.allclose(offsets, -offsets.flip(0), atol=1e-6)


def test_forward_ray_hits_disc_at_surface_distance():
    ranges = cast_rays(torch.zeros(1, 1, 2), torch.zeros(1, 1), _robot_rays(), torch.tensor([[[2.0, 0.0]]]),
                       torch.tensor([[0.3]]), NO_WALLS, 6.0)
    assert ranges.shape == (1, 1, 720)
    assert ranges[0, 0, 360].item() == pytest.approx(1.7, abs=1e-5)
    # the ray pointing backwards sees nothing
    assert ranges[0, 0, 0].item() == pytest.approx(6.0)


def test_rotated_agent_sees_the_disc_on_its_side_ray():
    # heading +90°: the disc straight ahead in the world (+x) is on the agent's right (offset −90°)
    ranges = cast_rays(torch.zeros(1, 1, 2), torch.full((1, 1), math.pi / 2), _robot_rays(), torch.tensor([[[2.0, 0.0]]]),
                       torch.tensor([[0.3]]), NO_WALLS, 6.0)
    assert ranges[0, 0, 180].item() == pytest.approx(1.7, abs=1e-5)  # −π + 2π·180/720 = −π/2


def test_wall_three_metres_ahead_reads_three():
    wall = torch.tensor([[[[3.0, -5.0], [3.0, 5.0]]]])
    ranges = cast_rays(torch.zeros(1, 1, 2), torch.zeros(1, 1), _robot_rays(), *NO_DISCS, wall, 6.0)
    assert ranges[0, 0, 360].item() == pytest.approx(3.0, abs=1e-5)
    # a ray at 45° meets the wall at 3·√2
    assert ranges[0, 0, 360 + 90].item() == pytest.approx(3 * math.sqrt(2), abs=1e-4)


def test_nothing_behind_a_human_fov_is_seen():
    human_rays = ray_offsets(720, math.radians(110)).unsqueeze(0)
    behind = torch.tensor([[[-2.0, 0.0]]])
    ranges = cast_rays(torch.zeros(1, 1, 2), torch.zeros(1, 1), human_rays, behind, torch.tensor([[0.3]]), NO_WALLS, 6.0)
    assert torch.all(ranges == 6.0)
    ahead = cast_rays(torch.zeros(1, 1, 2), torch.zeros(1, 1), human_rays, -behind, torch.tensor([[0.3]]), NO_WALLS, 6.0)
    assert ahead.min().item() == pytest.approx(1.7, abs=2e-3)


def test_ranges_are_finite_clipped_and_skip_own_and_absent_discs():
    gen = torch.Generator().manual_seed(0)
    pos = torch.rand(8, 6, 2, generator=gen) * 6 - 3
    radii = torch.full((8, 6), 0.3)
    radii[:, 3] = 0.0  # absent
    walls = torch.tensor([[[-4.0, -4.0], [4.0, -4.0]], [[4.0, -4.0], [4.0, 4.0]], [[4.0, 4.0], [-4.0, 4.0]],
                          [[-4.0, 4.0], [-4.0, -4.0]]]).expand(8, 4, 2, 2)
    angles = ray_offsets(64, 2 * math.pi).expand(6, 64)
    heading = torch.rand(8, 6, generator=gen) * 6.28
    ranges = cast_rays(pos, heading, angles, pos, radii, walls, 6.0)
    assert torch.isfinite(ranges).all() and (ranges >= 0).all() and (ranges <= 6.0).all()
    chunked = cast_rays(pos, heading, angles, pos, radii, walls, 6.0, chunk_rays=64 * 6 * 3)
    assert torch.allclose(ranges, chunked)


def test_ray_starting_inside_another_disc_reads_zero():
    ranges = cast_rays(torch.zeros(1, 1, 2), torch.zeros(1, 1), _robot_rays(16), torch.tensor([[[0.2, 0.0]]]),
                       torch.tensor([[0.3]]), NO_WALLS, 6.0)
    assert torch.all(ranges == 0)


def test_point_segment_distance_hand_cases():
    seg = torch.tensor([[[[0.0, 0.0], [2.0, 0.0]]]])
    pts = torch.tensor([[[1.0, 1.0], [3.0, 0.0], [-1.0, -1.0]]])
    dist = point_segment_distance(pts, seg)
    assert dist.shape == (1, 3, 1)
    assert torch.allclose(dist.squeeze(), torch.tensor([1.0, 1.0, math.sqrt(2)]))


def test_disc_segment_overlap_and_disc_disc_overlap_are_symmetric():
    seg = torch.tensor([[[[0.0, -1.0], [0.0, 1.0]]]])
    centres = torch.tensor([[[0.25, 0.0], [-0.25, 0.0], [0.35, 0.0]]])
    radii = torch.full((1, 3), 0.3)
    assert disc_segment_overlap(centres, radii, seg).tolist() == [[True, True, False]]
    present = torch.ones(1, 3, dtype=torch.bool)
    pairs = torch.tensor([[[0.0, 0.0], [0.59, 0.0], [5.0, 0.0]]])
    overl = disc_overlaps(pairs, radii, present)
    assert overl.tolist() == [[True, True, False]]
    surface = pairwise_surface_distance(pairs, radii, present)
    assert torch.allclose(surface, surface.transpose(-1, -2))
    assert surface[0, 0, 1].item() == pytest.approx(-0.01, abs=1e-6)
    absent = present.clone()
    absent[0, 1] = False
    assert not disc_overlaps(pairs, radii, absent).any()


def test_wrap_angle_range():
    angles = torch.linspace(-20, 20, 101)
    wrapped = wrap_angle(angles)
    assert (wrapped >= -math.pi).all() and (wrapped < math.pi).all()
    assert torch.allclose(torch.sin(wrapped), torch.sin(angles), atol=1e-5)


def test_bad_fov_or_ray_count_raises():
    with pytest.raises(ValueError, match="n_rays"):
        ray_offsets(0, 1.0)
    with pytest.raises(ValueError, match="fov"):
        ray_offsets(10, 7.0)


# ----------------------------------------------------------------------------- swept (continuous) tests
WALL_X0 = torch.tensor([[[[0.0, -1.0], [0.0, 1.0]]]])  # a wall on x = 0, y in [-1, 1]


def _points(*xy):
    return torch.tensor([[list(p) for p in xy]], dtype=torch.float32)


def test_segment_segment_distance_crossing_parallel_and_end_to_end():
    starts = _points((-1.0, 0.0), (-1.0, 2.0), (-1.0, 3.0))
    ends = _points((1.0, 0.0), (1.0, 2.0), (-0.5, 3.0))
    dist = segment_segment_distance(starts, ends, WALL_X0)[0, :, 0]
    assert dist[0].item() == 0.0  # crosses the wall
    assert dist[1].item() == pytest.approx(1.0, abs=1e-6)  # passes 1 m above the wall's end (0, 1)
    assert dist[2].item() == pytest.approx(math.hypot(0.5, 2.0), abs=1e-6)  # end (-0.5, 3) to (0, 1)


def test_swept_wall_contact_stops_at_the_first_touch_on_the_agent_side():
    # a 0.3 m disc jumps from x = -1 to x = +1 through the wall: first touch at x = -0.3 (fraction 0.35)
    contact, fraction = swept_disc_segment_contact(_points((-1.0, 0.0)), _points((1.0, 0.0)), torch.full((1, 1), 0.3),
                                                   WALL_X0)
    assert contact.tolist() == [[True]]
    assert fraction.item() == pytest.approx(0.35, abs=1e-6)
    # the same jump ending 0.3 m before the wall does not touch it (distance = radius is no contact)
    contact, fraction = swept_disc_segment_contact(_points((-1.0, 0.0)), _points((-0.31, 0.0)),
                                                   torch.full((1, 1), 0.3), WALL_X0)
    assert contact.tolist() == [[False]] and fraction.item() == 1.0


def test_swept_wall_contact_on_the_round_end_of_a_wall():
    # moving along y = 1.2 past the wall's end (0, 1): distance 0.2 < r = 0.3, first touch where
    # |(x, 1.2) - (0, 1)| = 0.3, i.e. x = -sqrt(0.3^2 - 0.2^2)
    contact, fraction = swept_disc_segment_contact(_points((-1.0, 1.2)), _points((1.0, 1.2)), torch.full((1, 1), 0.3),
                                                   WALL_X0)
    x_touch = -math.sqrt(0.3**2 - 0.2**2)
    assert contact.item() and fraction.item() == pytest.approx((x_touch + 1.0) / 2.0, abs=1e-6)
    # 0.31 m above the end: no contact
    contact, _ = swept_disc_segment_contact(_points((-1.0, 1.31)), _points((1.0, 1.31)), torch.full((1, 1), 0.3),
                                            WALL_X0)
    assert not contact.item()


def test_swept_wall_contact_includes_end_overlap_and_start_contact_and_no_walls():
    radii = torch.full((1, 3), 0.3)
    starts = _points((-1.0, 0.0), (-0.2, 0.0), (-2.0, 0.0))
    ends = _points((-0.1, 0.0), (-1.0, 0.0), (-2.0, 0.0))
    contact, fraction = swept_disc_segment_contact(starts, ends, radii, WALL_X0)
    assert contact.tolist() == [[True, True, False]]
    assert contact[0].tolist() == (disc_segment_overlap(ends, radii, WALL_X0) | contact)[0].tolist()
    assert fraction[0, 0].item() == pytest.approx(0.7 / 0.9, abs=1e-6)
    assert fraction[0, 1].item() == 0.0  # touching at the start: stays there
    contact, fraction = swept_disc_segment_contact(starts, ends, radii, torch.zeros(1, 0, 2, 2))
    assert not contact.any() and (fraction == 1).all()


def test_swept_pairs_flag_head_on_pass_through():
    # two 0.3 m discs swap places 2 m apart in one step: they never overlap at either end
    starts, ends = _points((-1.0, 0.0), (1.0, 0.0)), _points((1.0, 0.0), (-1.0, 0.0))
    radii, present = torch.full((1, 2), 0.3), torch.ones(1, 2, dtype=torch.bool)
    assert not disc_overlaps(ends, radii, present).any()
    swept = swept_pairwise_surface_distance(starts, ends, radii, present)
    assert swept[0, 0, 1].item() == pytest.approx(-0.6, abs=1e-6) and swept[0, 1, 0] == swept[0, 0, 1]
    assert math.isinf(swept[0, 0, 0].item())
    contact, surface = swept_disc_contacts(starts, ends, radii, present)
    assert contact.tolist() == [[[False, True], [True, False]]]
    assert torch.equal(surface, pairwise_surface_distance(ends, radii, present))
    absent = torch.tensor([[True, False]])
    assert not swept_disc_contacts(starts, ends, radii, absent)[0].any()


def test_swept_pairs_respect_a_wall_stop():
    # disc 0 would cross disc 1's path late in the step but stops at 10 % of it; disc 1 passes ahead
    starts, ends_free = _points((-2.0, 0.0), (0.0, -2.0)), _points((2.0, 0.0), (0.0, 2.0))
    radii, present = torch.full((1, 2), 0.3), torch.ones(1, 2, dtype=torch.bool)
    assert swept_disc_contacts(starts, ends_free, radii, present)[0].any()  # both walk through (0, 0) at t = 0.5
    stop = torch.tensor([[0.1, 1.0]])
    ends = torch.stack([starts[0, 0] + 0.1 * (ends_free[0, 0] - starts[0, 0]), ends_free[0, 1]]).unsqueeze(0)
    assert not swept_disc_contacts(starts, ends, radii, present, stop)[0].any()
    distance = swept_pairwise_surface_distance(starts, ends, radii, present, stop)[0, 0, 1].item()
    assert distance == pytest.approx(1.6 - 0.6, abs=1e-5)  # disc 1 passes (0, 0) 1.6 m from the stopped (-1.6, 0)
