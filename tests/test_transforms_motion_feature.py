"""MotionFeature: the onlooker's per-step view of each walk (route frame, neighbour), and its use by q(z|s)."""
import math

import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_crowd.envs import CrowdEnv
from torchrl_crowd.modules import Discriminator
from torchrl_crowd.transforms import MOTION_FEATURES, DiscriminatorReward, LatentCode, MotionFeature, motion_features


def make_env(num_envs=3, n_humans=3):
    base = CrowdEnv(scenario="open_room", num_envs=num_envs, n_humans=n_humans, robot=False, device="cpu", seed=0,
                    n_rays=16, compile_raycast=False)
    return TransformedEnv(base, MotionFeature(group="humans"))


def test_specs_and_values_at_reset():
    env = make_env()
    check_env_specs(env)
    td = env.reset()
    motion = td["humans", "motion"]
    assert motion.shape == (3, 3, len(MOTION_FEATURES))
    assert torch.allclose(td["humans", "motion_origin"], td["humans", "info", "position"])
    assert torch.allclose(motion[..., 0], torch.zeros(3, 3))          # on the route line
    assert torch.allclose(motion[..., 1], torch.zeros(3, 3))          # no progress yet
    assert torch.all((motion[..., 6] >= 0) & (motion[..., 6] <= 1))


def test_origin_is_kept_within_an_episode_and_renewed_on_partial_reset():
    env = make_env(num_envs=2)
    td = env.reset()
    origin = td["humans", "motion_origin"].clone()
    rollout = env.rollout(4, break_when_any_done=False, tensordict=td, auto_reset=False)
    assert torch.equal(rollout["next", "humans", "motion_origin"][:, -1], origin)
    step = rollout[:, -1]["next"].clone()
    step["_reset"] = torch.tensor([[True], [False]])
    fresh = env.reset(step)
    assert torch.equal(fresh["humans", "motion_origin"][1], origin[1])
    assert torch.allclose(fresh["humans", "motion_origin"][0], fresh["humans", "info", "position"][0])


def test_route_frame_signs_and_neighbour_placement():
    # agent 0 walks from (0, 0) to (4, 0); it stands at (1, 0.5) moving at (1, 0); agent 1 at (2, -0.5)
    position = torch.tensor([[[1.0, 0.5], [2.0, -0.5]]])
    velocity = torch.tensor([[[1.0, 0.0], [0.0, 0.0]]])
    origin = torch.tensor([[[0.0, 0.0], [2.0, -2.0]]])
    goal = torch.tensor([[[4.0, 0.0], [2.0, 2.0]]])
    v_pref = torch.tensor([[2.0, 1.0]])
    radius = torch.tensor([[0.3, 0.3]])
    valid = ~torch.eye(2, dtype=torch.bool).unsqueeze(0)
    out = motion_features(position, velocity, origin, goal, v_pref, position, radius, valid, radius, 3.0)[0, 0]
    names = dict(zip(MOTION_FEATURES, out.tolist()))
    assert names["lateral_offset_m"] == pytest.approx(0.5)            # left of its route
    assert names["progress"] == pytest.approx(0.25)
    assert names["speed_along"] == pytest.approx(0.5) and names["speed_lateral"] == pytest.approx(0.0)
    assert names["neighbour_forward"] == pytest.approx(1.0 / 3.0)
    assert names["neighbour_left"] == pytest.approx(-1.0 / 3.0)       # to its right
    assert names["neighbour_clearance"] == pytest.approx((math.sqrt(2.0) - 0.6) / 3.0)
    assert names["neighbour_present"] == 1.0
    # mirrored world: the neighbour on the left, the agent right of its route
    mirror = torch.tensor([1.0, -1.0])
    out = motion_features(position * mirror, velocity * mirror, origin * mirror, goal * mirror, v_pref,
                          position * mirror, radius, valid, radius, 3.0)[0, 0]
    assert out[0] == pytest.approx(-0.5) and out[5] == pytest.approx(1.0 / 3.0)
    # out of range: no neighbour
    out = motion_features(position, velocity, origin, goal, v_pref, position, radius, valid, radius, 1.0)[0, 0]
    assert out[7] == 0.0 and out[6] == 1.0 and out[4] == 0.0


def test_motion_discriminator_reward_reads_the_next_state():
    env = make_env(num_envs=2, n_humans=2)
    env.append_transform(LatentCode(3, generator=torch.Generator().manual_seed(0)))
    rollout = env.rollout(3, break_when_any_done=False)
    disc = Discriminator(feature_dim=len(MOTION_FEATURES), n_codes=3, hidden=(8,), input="motion")
    reward = DiscriminatorReward(disc, 3).recompute(rollout.clone())
    expected = math.log(3) + disc.log_prob(rollout["next", "humans", "motion"], rollout["humans", "observation", "latent_index"])
    assert torch.allclose(reward["next", "humans", "reward_aux"], expected)
    with pytest.raises(ValueError, match="input must be one of"):
        Discriminator(feature_dim=8, n_codes=3, input="positions")
    without = rollout.clone()
    del without["next", "humans", "motion"]
    with pytest.raises(KeyError, match="MotionFeature"):
        DiscriminatorReward(disc, 3).recompute(without)


def test_bad_arguments():
    with pytest.raises(ValueError, match="neighbour_range"):
        MotionFeature(neighbour_range=0.0)
    with pytest.raises(ValueError, match="offset"):
        MotionFeature(offset=-1)
