"""Trajectory metrics on hand-made walks with known answers."""
from __future__ import annotations

import math

import pytest
import torch

from torchrl_crowd.eval import (
    goal_heading_error,
    walking_speed,
    ade_fde_k,
    count_collisions,
    displacement_errors,
    histogram_intersection,
    min_separation,
    pairwise_winding_angles,
    wasserstein_1d,
    winding_angle,
)


def _walk(start, velocity, steps: int, dt: float = 1.0) -> torch.Tensor:
    """``[steps, 2]`` straight walk."""
    t = torch.arange(steps, dtype=torch.float64).unsqueeze(-1) * dt
    return torch.tensor(start, dtype=torch.float64) + t * torch.tensor(velocity, dtype=torch.float64)


def test_ade_fde_pick_the_best_sample_per_agent():
    real = torch.stack([_walk((0, 0), (1, 0), 5), _walk((0, 5), (1, 0), 5)], dim=1)  # [T=5, A=2, 2]
    offset_y = torch.tensor([0.0, 1.0], dtype=torch.float64)
    ramp = torch.arange(5, dtype=torch.float64).view(5, 1, 1) * 0.5 * offset_y  # drifts 0, 0.5, ..., 2 m in y
    sample_a = real + torch.tensor([0.0, 0.3], dtype=torch.float64)  # constant 0.3 m error
    sample_b = real + ramp  # error 0, 0.5, 1.0, 1.5, 2.0 -> ADE 1.0, FDE 2.0
    pred = torch.stack([sample_a, sample_b])  # [K=2, T, A, 2]
    ade, fde = ade_fde_k(pred, real)
    assert ade.tolist() == pytest.approx([0.3, 0.3])
    per_sample_ade, per_sample_fde = displacement_errors(pred, real)
    assert per_sample_ade[1].tolist() == pytest.approx([1.0, 1.0])
    assert per_sample_fde[1].tolist() == pytest.approx([2.0, 2.0])
    # ADE and FDE minima may come from different samples
    steady = real + torch.tensor([0.0, 0.9], dtype=torch.float64)  # ADE 0.9, FDE 0.9
    closing = real + torch.linspace(2.0, 0.0, 5, dtype=torch.float64).view(5, 1, 1) * torch.tensor([0.0, 1.0], dtype=torch.float64)
    ade_m, fde_m = ade_fde_k(torch.stack([steady, closing]), real)  # closing: ADE 1.0, FDE 0
    assert ade_m.tolist() == pytest.approx([0.9, 0.9])
    assert fde_m.tolist() == pytest.approx([0.0, 0.0])


def test_valid_mask_sets_the_final_step_and_padding_is_nan():
    real = torch.stack([_walk((0, 0), (1, 0), 4), _walk((0, 0), (0, 1), 4)], dim=1)
    pred = real.clone().unsqueeze(0)
    pred[0, 2:, 0, 0] += 10.0  # agent 0 is wrong only after its last valid step (t = 1)
    valid = torch.tensor([[True, False], [True, False], [False, False], [False, False]])
    ade, fde = ade_fde_k(pred, real, valid)
    assert ade[0].item() == pytest.approx(0.0) and fde[0].item() == pytest.approx(0.0)
    assert math.isnan(ade[1].item()) and math.isnan(fde[1].item())
    # leading batch dims (episodes) are kept
    ade_b, _ = ade_fde_k(pred.unsqueeze(0).expand(3, -1, -1, -1, -1), real.expand(3, -1, -1, -1), valid)
    assert ade_b.shape == (3, 2)


def test_ade_rejects_bad_input():
    real = torch.zeros(4, 2, 2)
    with pytest.raises(ValueError, match="sample dim"):
        ade_fde_k(torch.zeros(2, 4, 3, 2), real)
    bad = torch.zeros(1, 4, 2, 2)
    bad[0, 1, 0, 0] = math.nan
    with pytest.raises(ValueError, match="NaN"):
        ade_fde_k(bad, real)
    with pytest.raises(ValueError, match="bool"):
        ade_fde_k(torch.zeros(1, 4, 2, 2), real, torch.ones(4, 2))


def test_collisions_count_contact_onsets_between_valid_agents():
    # two discs of radius 0.3 pass through each other once along x
    a, b = _walk((-3, 0), (1, 0), 7), _walk((3, 0), (-1, 0), 7)
    positions = torch.stack([a, b], dim=1)
    radii = torch.tensor([0.3, 0.3], dtype=torch.float64)
    assert count_collisions(positions, radii).item() == 1
    # a separate second contact counts again: they meet, part, meet
    back_and_forth = torch.stack([torch.tensor([[0.0, 0], [0.0, 0], [0.0, 0], [0.0, 0]]),
                                  torch.tensor([[0.5, 0], [2.0, 0], [0.4, 0], [0.3, 0]])], dim=1).double()
    assert count_collisions(back_and_forth, radii).item() == 2
    valid = torch.ones(4, 2, dtype=torch.bool)
    valid[2:, 1] = False
    assert count_collisions(back_and_forth, radii, valid).item() == 1
    batched = torch.stack([positions, positions + torch.tensor([0.0, 0.0]).double()])
    assert count_collisions(batched, radii.expand(2, 2)).tolist() == [1, 1]
    with pytest.raises(ValueError, match="radii"):
        count_collisions(positions, torch.tensor([0.3]))


def test_swept_collisions_catch_a_pass_between_two_samples():
    # two discs of radius 0.3 swap places between two samples 1.6 m apart: no sample shows an overlap
    positions = torch.tensor([[[-0.8, 0.0], [0.8, 0.0]], [[0.8, 0.0], [-0.8, 0.0]], [[2.4, 0.0], [-2.4, 0.0]]]).double()
    radii = torch.tensor([0.3, 0.3], dtype=torch.float64)
    assert count_collisions(positions, radii).item() == 0
    assert count_collisions(positions, radii, swept=True).item() == 1
    # passing 0.7 m apart laterally (more than 2 × 0.3) is no contact, swept or not
    apart = positions.clone()
    apart[:, 1, 1] = 0.7
    assert count_collisions(apart, radii, swept=True).item() == 0
    # the interval counts only when both agents are valid at both of its ends
    valid = torch.ones(3, 2, dtype=torch.bool)
    valid[0, 1] = False
    assert count_collisions(positions, radii, valid, swept=True).item() == 0
    # an overlap at the samples is counted once, swept or not
    meet = torch.tensor([[[-1.0, 0.0], [1.0, 0.0]], [[-0.2, 0.0], [0.2, 0.0]], [[-0.1, 0.0], [0.1, 0.0]]]).double()
    assert count_collisions(meet, radii).item() == count_collisions(meet, radii, swept=True).item() == 1


def test_min_separation_per_agent():
    a = _walk((-2, 0.0), (1, 0), 5)
    b = _walk((2, 1.0), (-1, 0), 5)  # closest at t = 2: both at x = 0, 1 m apart
    c = _walk((10, 10), (0, 0), 5)
    positions = torch.stack([a, b, c], dim=1)
    separation = min_separation(positions)
    assert separation[:2].tolist() == pytest.approx([1.0, 1.0])
    assert separation[2].item() == pytest.approx(math.hypot(8, 9))  # b at its start (2, 1)
    radii = torch.tensor([0.3, 0.2, 0.3], dtype=torch.float64)
    assert min_separation(positions, radii=radii)[0].item() == pytest.approx(0.5)
    valid = torch.ones(5, 3, dtype=torch.bool)
    valid[:, 2] = False
    assert math.isnan(min_separation(positions, valid)[2].item())


def _head_on_pass(keep_right: bool, length: float = 50.0) -> tuple[torch.Tensor, torch.Tensor]:
    """i walks +x, j walks -x; each keeps to its right (i at y < 0, j at y > 0) or to its left."""
    lateral = -0.3 if keep_right else 0.3
    steps = 201
    traj_i = _walk((-length, lateral), (2 * length / (steps - 1), 0), steps)
    traj_j = _walk((length, -lateral), (-2 * length / (steps - 1), 0), steps)
    return traj_i, traj_j


def test_winding_angle_of_a_complete_pass_and_its_sign():
    right_i, right_j = _head_on_pass(keep_right=True)
    left_i, left_j = _head_on_pass(keep_right=False)
    right = winding_angle(right_i, right_j).item()
    left = winding_angle(left_i, left_j).item()
    assert right == pytest.approx(math.pi, abs=0.03)  # documented: > 0 when both keep right
    assert left == pytest.approx(-math.pi, abs=0.03)
    assert winding_angle(right_j, right_i).item() == pytest.approx(right)  # λ_ij = λ_ji
    # walking side by side in parallel: no winding
    assert winding_angle(_walk((0, 0), (1, 0), 10), _walk((0, 1), (1, 0), 10)).item() == pytest.approx(0.0, abs=1e-9)


def test_winding_angle_batched_masked_and_pairwise():
    right_i, right_j = _head_on_pass(keep_right=True)
    left_i, left_j = _head_on_pass(keep_right=False)
    batched = winding_angle(torch.stack([right_i, left_i]), torch.stack([right_j, left_j]))
    assert batched.tolist() == pytest.approx([math.pi, -math.pi], abs=0.03)
    half = torch.arange(201) <= 100  # only up to the moment they are side by side: a quarter turn
    assert winding_angle(right_i, right_j, half).item() == pytest.approx(math.pi / 2, abs=0.03)
    assert math.isnan(winding_angle(right_i, right_j, torch.zeros(201, dtype=torch.bool)).item())
    positions = torch.stack([right_i, right_j, _walk((0, 40), (0, 0), 201)], dim=1)
    pairwise = pairwise_winding_angles(positions)
    assert pairwise[0, 1].item() == pytest.approx(math.pi, abs=0.03)
    assert pairwise[1, 0].item() == pytest.approx(pairwise[0, 1].item())
    assert math.isnan(pairwise[0, 0].item())
    assert pairwise[0, 2].item() == pytest.approx(winding_angle(right_i, positions[:, 2]).item())


def test_distribution_distances():
    a = torch.tensor([0.0, 1.0, 2.0, 3.0])
    assert wasserstein_1d(a, a) == pytest.approx(0.0)
    assert wasserstein_1d(a, a + 0.7) == pytest.approx(0.7)
    assert wasserstein_1d(torch.tensor([0.0, 1.0]), torch.tensor([0.0, 2.0])) == pytest.approx(0.5)
    assert wasserstein_1d(torch.tensor([0.0, math.nan]), torch.tensor([1.0])) == pytest.approx(1.0)  # NaN dropped
    assert histogram_intersection(a, a, bins=4) == pytest.approx(1.0)
    assert histogram_intersection(torch.zeros(5), torch.ones(5), bins=2, value_range=(0.0, 1.0)) == pytest.approx(0.0)
    assert histogram_intersection(torch.tensor([0.1, 0.9]), torch.tensor([0.1, 0.2]), bins=2,
                                  value_range=(0.0, 1.0)) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="no"):
        wasserstein_1d(torch.tensor([math.nan]), a)
    with pytest.raises(ValueError, match="bins"):
        histogram_intersection(a, a, bins=0)


def test_walking_speed_over_valid_step_pairs():
    # agent 0 walks 0.4 m per 0.4 s step, agent 1 stands, agent 2 is valid at one step only
    t = torch.arange(4, dtype=torch.float32)
    positions = torch.zeros(4, 3, 2)
    positions[:, 0, 0] = 0.4 * t
    positions[:, 2] = float("nan")
    positions[1, 2] = 1.0
    valid = torch.ones(4, 3, dtype=torch.bool)
    valid[:, 2] = False
    valid[1, 2] = True
    valid[3, 0] = False
    positions[3, 0] = float("nan")  # invalid steps may hold NaN
    speed = walking_speed(positions, 0.4, valid)
    torch.testing.assert_close(speed[:2], torch.tensor([1.0, 0.0]))
    assert torch.isnan(speed[2])
    batched = walking_speed(positions.expand(5, 2, 4, 3, 2), 0.4, valid.expand(5, 2, 4, 3))
    assert batched.shape == (5, 2, 3)
    with pytest.raises(ValueError, match="dt"):
        walking_speed(positions, 0.0, valid)


def test_goal_heading_error_is_zero_straight_at_the_goal_and_the_deviation_otherwise():
    # agent 0 walks straight at its goal; agent 1 walks at 45 degrees to the line to its goal (a
    # goal far along x, steps along (1, 1)), then the same to the other side; agent 2 stands still
    t = torch.arange(4, dtype=torch.float32)
    positions = torch.zeros(4, 3, 2)
    positions[:, 0, 0] = 0.4 * t
    positions[:, 1, 0] = 0.3 * t
    positions[:, 1, 1] = 0.3 * torch.tensor([0.0, 1.0, 0.0, 1.0])
    goals = torch.tensor([[5.0, 0.0], [1e6, 0.0], [3.0, 3.0]])
    error = goal_heading_error(positions, goals)
    torch.testing.assert_close(error[:2], torch.tensor([0.0, math.pi / 4]), atol=1e-4, rtol=0)
    assert torch.isnan(error[2])  # no step long enough to have a direction
    # invalid steps are not counted, batch dimensions pass through
    valid = torch.ones(4, 3, dtype=torch.bool)
    valid[2:, 1] = False
    torch.testing.assert_close(goal_heading_error(positions, goals, valid)[1], torch.tensor(math.pi / 4), atol=1e-4, rtol=0)
    assert goal_heading_error(positions.expand(2, 5, 4, 3, 2), goals.expand(2, 5, 3, 2)).shape == (2, 5, 3)
    with pytest.raises(ValueError, match="goals must be"):
        goal_heading_error(positions, goals[:2])
    with pytest.raises(ValueError, match="min_step"):
        goal_heading_error(positions, goals, min_step=-1.0)
