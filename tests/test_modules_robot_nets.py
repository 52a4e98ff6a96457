import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_crowd.modules import (
    DMCAActor,
    DMCACritic,
    DRLVOActor,
    DRLVOCritic,
    RobotInputs,
    make_robot_actor,
    pool_scan_history,
    robot_input_layout,
)
from torchrl_crowd.objectives import HAPPOLoss

# a DRL-VO trunk small enough for unit tests (the layout and the code paths are the narrow one's)
TINY = {"variant": "narrow", "width": 1 / 16}


def observations(lead, n_stack=3, n_rays=720, kinematic_map=False, seed=0):
    gen = torch.Generator().manual_seed(seed)
    obs = {
        "scan_stack": torch.rand(*lead, n_stack, n_rays, generator=gen) * 6,
        "state": torch.rand(*lead, 6, generator=gen),
    }
    if kinematic_map:
        obs["kinematic_map"] = torch.randn(*lead, 2, 80, 80, generator=gen)
    return TensorDict({"robot": TensorDict({"observation": obs}, batch_size=lead)}, batch_size=lead[:-1])


def gaussian_loss(loc, scale):
    action = torch.zeros_like(loc) + 0.3
    return -torch.distributions.Normal(loc, scale).log_prob(action).sum()


def assert_every_parameter_has_a_gradient(net):
    for name, p in net.named_parameters():
        assert p.grad is not None, name
        assert p.grad.abs().sum() > 0, name


# ---------------------------------------------------------------- shapes and bounds
@pytest.mark.parametrize("lead", [(5, 1), (3, 4, 1)])
def test_dmca_shapes_and_bounds(lead):
    torch.manual_seed(0)
    actor, critic = DMCAActor(), DMCACritic()
    feature = RobotInputs("dmca")(observations(lead))["robot", "feature"]
    assert feature.shape == (*lead, 3 * 720 + 4) == (*lead, actor.input_dim)
    loc, scale = actor(feature)
    assert loc.shape == scale.shape == (*lead, 2)
    assert ((loc[..., 0] > 0) & (loc[..., 0] < 1)).all() and (loc[..., 1].abs() < 1).all()
    assert torch.allclose(scale, torch.full_like(scale, math.exp(-0.5)))
    value, aux = critic(feature)
    assert value.shape == aux.shape == (*lead, 1) and torch.equal(aux, torch.zeros_like(aux))


@pytest.mark.parametrize("lead", [(2, 1), (2, 3, 1)])
def test_drl_vo_shapes_and_bounds(lead):
    torch.manual_seed(0)
    actor, critic = DRLVOActor(**TINY), DRLVOCritic(**TINY)
    feature = RobotInputs("drl_vo")(observations(lead, n_stack=10, kinematic_map=True))["robot", "feature"]
    assert feature.shape == (*lead, 2 * 80 * 80 + 20 * 80 + 2) == (*lead, actor.input_dim)
    loc, scale = actor(feature)
    assert loc.shape == scale.shape == (*lead, 2)
    assert ((loc[..., 0] > 0) & (loc[..., 0] < 1)).all() and (loc[..., 1].abs() < 1).all()
    value, aux = critic(feature)
    assert value.shape == aux.shape == (*lead, 1) and not aux.any()


def test_drl_vo_original_and_narrow_build_and_run():
    torch.manual_seed(0)
    original, narrow = DRLVOActor(variant="original"), DRLVOActor(variant="narrow")
    with torch.no_grad():
        loc, _ = original(torch.rand(1, 1, original.input_dim))
    assert loc.shape == (1, 1, 2)
    assert original.tower.goal_fc.in_features == 512 + 2  # the reference trunk's 512 pooled channels
    assert original.multiply_adds() > 50 * narrow.multiply_adds()


def test_means_stay_in_the_action_box_when_the_head_saturates():
    torch.manual_seed(0)
    actor = DMCAActor(n_rays=90)
    with torch.no_grad():
        actor.mean_head.weight.mul_(1e4)
        loc, _ = actor(torch.randn(64, actor.input_dim) * 10)
    assert ((loc[:, 0] >= 0) & (loc[:, 0] <= 1)).all() and (loc[:, 1].abs() <= 1).all()
    assert loc[:, 0].max() > 0.99 and loc[:, 1].abs().max() > 0.99


# ---------------------------------------------------------------- gradients
@pytest.mark.parametrize(
    "actor_cls, critic_cls, kwargs",
    [(DMCAActor, DMCACritic, {"n_rays": 90}), (DRLVOActor, DRLVOCritic, {**TINY, "zero_init_residual": False})],
)
def test_gradients_reach_every_parameter(actor_cls, critic_cls, kwargs):
    torch.manual_seed(0)
    actor, critic = actor_cls(**kwargs), critic_cls(**kwargs)
    feature = torch.rand(6, 1, actor.input_dim) * 3
    gaussian_loss(*actor(feature)).backward()
    value, _ = critic(feature)
    value.square().sum().backward()
    assert_every_parameter_has_a_gradient(actor)
    assert_every_parameter_has_a_gradient(critic)


def test_zero_initialised_residual_blocks_train_after_one_step():
    torch.manual_seed(0)
    actor = DRLVOActor(**TINY)  # zero_init_residual=True: the bottlenecks start as identities
    feature = torch.rand(6, 1, actor.input_dim) * 3
    optimizer = torch.optim.SGD(actor.parameters(), lr=0.1)
    gaussian_loss(*actor(feature)).backward()
    assert actor.tower.stage1[0].norm3.weight.grad.abs().sum() > 0
    optimizer.step()
    optimizer.zero_grad()
    gaussian_loss(*actor(feature)).backward()
    assert_every_parameter_has_a_gradient(actor)


# ---------------------------------------------------------------- input layout
def test_dmca_layout_round_trip():
    td = observations((2, 1), n_stack=3, n_rays=90)
    inputs = RobotInputs("dmca", n_stack=3, n_rays=90)
    feature = inputs(td)["robot", "feature"]
    scan, state = td["robot", "observation", "scan_stack"], td["robot", "observation", "state"]
    assert inputs.input_dim == DMCAActor(n_rays=90).input_dim == 3 * 90 + 4
    assert torch.equal(feature[..., :270], scan.flatten(-2))
    assert torch.equal(feature[..., 270:272], state[..., 0:2])  # (d_g, h_g)
    assert torch.equal(feature[..., 272:274], state[..., 2:4])  # (vx, vy)
    assert list(inputs.layout) == ["scan_stack", "goal", "velocity"] == list(robot_input_layout("dmca", 3, 90))
    assert inputs.in_keys == [("robot", "observation", "scan_stack"), ("robot", "observation", "state")]
    assert inputs.out_keys == [("robot", "feature")] and inputs.recurrent is False


def test_drl_vo_layout_pooling_and_subgoal():
    td = observations((2, 1), n_stack=10, kinematic_map=True)
    scan = torch.full((2, 1, 10, 720), 6.0)
    scan[0, 0, 0, 0:9] = torch.arange(9.0)  # sector 0 of the oldest scan: min 0, mean 4
    scan[0, 0, 9, 711:720] = 1.0  # last sector of the newest scan: min = mean = 1
    td["robot", "observation", "scan_stack"] = scan
    td["robot", "observation", "state"] = torch.tensor([[[5.0, math.pi / 2, 0, 0, 1, 0.3]],
                                                        [[1.0, 0.0, 0, 0, 1, 0.3]]])
    inputs = RobotInputs("drl_vo")
    feature = inputs(td)["robot", "feature"]
    assert inputs.input_dim == DRLVOActor(**TINY).input_dim == 14402
    assert torch.equal(feature[..., :12800], td["robot", "observation", "kinematic_map"].flatten(-3))
    pooled = feature[..., 12800:14400].reshape(2, 1, 20, 80)
    assert pooled[0, 0, 0, 0] == 0.0 and pooled[0, 0, 1, 0] == 4.0  # rows 0/1: min/mean of scan 0
    assert pooled[0, 0, 18, 79] == 1.0 and pooled[0, 0, 19, 79] == 1.0  # rows 18/19: scan 9
    assert torch.equal(pooled[1], torch.full((1, 20, 80), 6.0))
    assert torch.equal(pooled, pool_scan_history(scan))
    # sub-goal: d·(cos h, sin h), its norm clipped to 2 m
    torch.testing.assert_close(feature[..., 14400:], torch.tensor([[[0.0, 2.0]], [[1.0, 0.0]]]), atol=1e-6, rtol=0)


def test_drl_vo_tower_tiles_the_pooled_history_into_the_image():
    actor = DRLVOActor(**TINY, max_range=6.0)
    inputs = RobotInputs("drl_vo")
    feature = inputs(observations((3, 1), n_stack=10, kinematic_map=True))["robot", "feature"]
    image, goal = actor.tower.image(feature.reshape(3, -1))
    assert image.shape == (3, 3, 80, 80) and goal.shape == (3, 2)
    rows = image[:, 0]
    pooled = feature[:, 0, 12800:14400].reshape(3, 20, 80)
    for tile in range(4):
        torch.testing.assert_close(rows[:, 20 * tile : 20 * (tile + 1)], pooled / 3.0 - 1.0)
    torch.testing.assert_close(image[:, 1:], feature[:, 0, :12800].reshape(3, 2, 80, 80) / 2.0)


# ---------------------------------------------------------------- errors
@pytest.mark.parametrize(
    "key, bad, match",
    [("scan_stack", torch.rand(2, 1, 2, 720), r"scan_stack.*\[\.\.\., 3, 720\].*\(2, 1, 2, 720\)"),
     ("state", torch.rand(2, 1, 5), r"state.*\[\.\.\., 6\].*\(2, 1, 5\)"),
     ("kinematic_map", torch.rand(2, 1, 2, 40, 40), r"kinematic_map.*\[\.\.\., 2, 80, 80\]")],
)
def test_wrong_input_shapes_name_key_expected_and_got(key, bad, match):
    network = "drl_vo" if key == "kinematic_map" else "dmca"
    td = observations((2, 1), n_stack=3 if network == "dmca" else 10, kinematic_map=network == "drl_vo")
    td["robot", "observation", key] = bad
    with pytest.raises(ValueError, match=match):
        RobotInputs(network, n_stack=3 if network == "dmca" else 10)(td)


def test_missing_key_and_mismatched_leading_dims():
    td = observations((2, 1), n_stack=10)
    with pytest.raises(KeyError, match="KinematicMap"):
        RobotInputs("drl_vo")(td)
    obs = {"scan_stack": torch.rand(2, 1, 3, 720), "state": torch.rand(2, 3, 6)}
    td = TensorDict({"robot": {"observation": obs}}, batch_size=[2])
    with pytest.raises(ValueError, match="leading dims"):
        RobotInputs("dmca")(td)


@pytest.mark.parametrize(
    "build, match",
    [(lambda: RobotInputs("drl_vo", n_rays=700), "multiple of 80.*640 or 720"),
     (lambda: RobotInputs("rnn"), "unknown network"),
     (lambda: RobotInputs("dmca", n_stack=0), "n_stack"),
     (lambda: RobotInputs("dmca", max_range=0.0), "max_range"),
     (lambda: DMCAActor(n_stack=0), "n_stack"),
     (lambda: DMCAActor(n_rays=4), "kernel 5"),
     (lambda: DMCACritic(n_rays=8, kernels=(5, 5)), "kernel 5 needs at least 5 inputs, but gets 2"),
     (lambda: DMCAActor(channels=(32,)), "one entry per convolution"),
     (lambda: DMCAActor(init_log_std=float("nan")), "init_log_std"),
     (lambda: DMCAActor(init_log_std=(-1.0, -2.0, -3.0)), r"init_log_std.*\(speed, turn\) pair"),
     (lambda: DRLVOActor(variant="narrow", init_log_std=(-1.0, float("inf"))), "init_log_std"),
     (lambda: DRLVOActor(n_stack=41), "n_stack must be <= 40"),
     (lambda: DRLVOCritic(variant="wide"), "unknown variant"),
     (lambda: DRLVOActor(norm="batch"), "norm"),
     (lambda: DRLVOActor(blocks=(1, 1)), "3 stages"),
     (lambda: DMCAActor(n_rays=64, goal_steer=-1.0), "goal_steer must be a finite gain >= 0"),
     (lambda: DMCAActor(n_rays=64, goal_steer=float("nan")), "goal_steer"),
     (lambda: DRLVOActor(variant="narrow", goal_steer=True), "goal_steer"),
     (lambda: DMCAActor(n_rays=64, init_speed=1.0), r"init_speed must be a normalized speed in \(0, 1\)"),
     (lambda: DMCAActor(n_rays=64, init_speed=0.0), "init_speed")],
)
def test_bad_parameters_raise(build, match):
    with pytest.raises(ValueError, match=match):
        build()


def test_a_speed_and_turn_pair_of_log_stds_sets_each_action_dims_noise():
    pair = DMCAActor(n_rays=64, init_log_std=(-1.0, -2.0))
    _, scale = pair(torch.rand(3, 1, pair.input_dim))
    assert torch.allclose(scale[..., 0], torch.full((3, 1), math.exp(-1.0)))
    assert torch.allclose(scale[..., 1], torch.full((3, 1), math.exp(-2.0)))
    one = DMCAActor(n_rays=64, init_log_std=-2.0)
    assert torch.equal(one.log_std.detach(), torch.tensor([-2.0, -2.0]))
    # the recipe's robot.init_speed_log_std sets the speed's alone; unset, init_log_std sets both
    from pathlib import Path

    from torchrl_crowd.recipes import load_recipe
    from torchrl_crowd.robots.networks import RobotNetworks

    recipe = Path(__file__).resolve().parent.parent / "recipes" / "robot" / "dmca_sfm_c.yaml"
    wide_speed = RobotNetworks.from_recipe(load_recipe(recipe, ["env.n_rays=64", "robot.init_speed_log_std=-1.0"]))
    assert torch.equal(wide_speed.actor_net.log_std.detach(), torch.tensor([-1.0, -2.0]))
    plain = RobotNetworks.from_recipe(load_recipe(recipe, ["env.n_rays=64"]))
    assert torch.equal(plain.actor_net.log_std.detach(), torch.tensor([-2.0, -2.0]))


def _learned_term_at_zero(actor):
    torch.nn.init.zeros_(actor.mean_head.weight)
    return actor


def test_the_steering_prior_turns_towards_the_goal_bearing_and_is_off_by_default():
    heading = torch.linspace(-3.0, 3.0, 7)
    state = torch.stack((torch.full_like(heading, 4.0), heading, *torch.zeros(4, 7)), dim=-1)[:, None]  # [7, 1, 6]
    scans = torch.rand(7, 1, 3, 80) * 6
    for network, build in (("dmca", lambda k: DMCAActor(n_rays=80, goal_steer=k)),
                           ("drl_vo", lambda k: DRLVOActor(n_stack=3, goal_steer=k, **TINY))):
        inputs = RobotInputs(network, n_stack=3, n_rays=80)
        kmap = torch.randn(7, 1, 2, 80, 80) if network == "drl_vo" else None
        flat = inputs.pack(scans, state, kmap)
        steered = _learned_term_at_zero(build(1.5))
        loc, _ = steered(flat)
        # the prior alone: tanh(k·h_g) for the turn (+ = towards a goal on the left), the speed untouched
        assert torch.allclose(loc[..., 1], torch.tanh(1.5 * heading)[:, None], atol=1e-6), network
        assert torch.allclose(loc[..., 0], torch.full((7, 1), 0.5)), network
        plain = _learned_term_at_zero(build(0.0))
        assert torch.equal(plain(flat)[0][..., 1], torch.zeros(7, 1)), network
    # the recipe field reaches the actor; recipes without it keep the papers' head
    from pathlib import Path

    from torchrl_crowd.recipes import load_recipe
    from torchrl_crowd.robots.networks import RobotNetworks

    recipes = Path(__file__).resolve().parent.parent / "recipes" / "robot"
    assert RobotNetworks.from_recipe(load_recipe(recipes / "dmca_sfm_c_steer.yaml", ["env.n_rays=64"])).actor_net.goal_steer == 1.0
    assert RobotNetworks.from_recipe(load_recipe(recipes / "dmca_sfm_c.yaml", ["env.n_rays=64"])).actor_net.goal_steer == 0.0


def test_init_speed_sets_the_untrained_actors_speed_whatever_the_input():
    flat = torch.rand(32, 1, DMCAActor(n_rays=80).input_dim) * 6
    fast, _ = DMCAActor(n_rays=80, init_speed=0.8)(flat)
    assert torch.allclose(fast[..., 0], torch.full((32, 1), 0.8), atol=0.02)
    default, _ = DMCAActor(n_rays=80)(flat)
    assert torch.allclose(default[..., 0], torch.full((32, 1), 0.5), atol=0.02)
    from pathlib import Path

    from torchrl_crowd.recipes import load_recipe
    from torchrl_crowd.robots.networks import RobotNetworks

    recipe = Path(__file__).resolve().parent.parent / "recipes" / "robot" / "dmca_sfm_c.yaml"
    nets = RobotNetworks.from_recipe(load_recipe(recipe, ["env.n_rays=64", "robot.init_speed=0.8"]))
    assert nets.actor_net.mean_head.bias[0].item() == pytest.approx(math.log(0.8 / 0.2))


def test_wrong_flat_input_size_raises():
    with pytest.raises(ValueError, match=r"\[\.\.\., 274\].*RobotInputs"):
        DMCAActor(n_rays=90)(torch.rand(2, 1, 275))


# ---------------------------------------------------------------- TorchRL actor
def test_probabilistic_actor_samples_around_loc_and_is_deterministic_on_request():
    torch.manual_seed(0)
    net = DMCAActor(n_rays=90)
    policy = TensorDictSequential(RobotInputs("dmca", n_rays=90), make_robot_actor(net))
    td = observations((16, 1), n_rays=90)
    with set_exploration_type(ExplorationType.RANDOM):
        sampled = policy(td.clone())
    action, loc = sampled["robot", "action"], sampled["robot", "loc"]
    assert action.shape == (16, 1, 2) and not torch.allclose(action, loc)
    assert sampled["robot", "action_log_prob"].shape == (16, 1)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        greedy = policy(td.clone())
    assert torch.equal(greedy["robot", "action"], greedy["robot", "loc"])


def test_happo_trains_the_robot_from_observations():
    torch.manual_seed(0)
    inputs = RobotInputs("dmca", n_rays=90)
    actor = make_robot_actor(DMCAActor(n_rays=90))
    critic = TensorDictModule(DMCACritic(n_rays=90), in_keys=[("robot", "feature")],
                              out_keys=[("robot", "state_value_main"), ("robot", "state_value_aux")])
    batch = observations((3, 4, 1), n_rays=90)
    with torch.no_grad():
        TensorDictSequential(inputs, actor)(batch)
    nxt = observations((3, 4, 1), n_rays=90, seed=1)
    nxt["robot", "reward"] = torch.randn(3, 4, 1, 1)
    nxt["done"] = torch.zeros(3, 4, 1, dtype=torch.bool)
    nxt["terminated"] = torch.zeros(3, 4, 1, dtype=torch.bool)
    batch["next"] = nxt
    loss = HAPPOLoss(actor, critic, group="robot", encoder=inputs)
    loss.compute_advantages(batch)
    assert not batch["robot", "advantage_aux"].any()
    before = [p.detach().clone() for p in actor.parameters()]
    optimizers = (torch.optim.Adam(loss.actor_parameters(), 1e-3), torch.optim.Adam(loss.critic_parameters(), 1e-3))
    stats = loss.update(batch, *optimizers, ppo_epochs=1)
    assert math.isfinite(stats["loss_objective"])
    assert any(not torch.equal(a, b) for a, b in zip(before, actor.parameters()))


# ---------------------------------------------------------------- export
@pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::torch.jit.TracerWarning")
@pytest.mark.parametrize("build", [lambda: DMCAActor(n_rays=90), lambda: DRLVOActor(**TINY)])
def test_actor_net_traces(build):
    torch.manual_seed(0)
    net = build().eval()
    traced = torch.jit.trace(net, torch.rand(4, 1, net.input_dim))
    other = torch.rand(7, 1, net.input_dim)  # another batch size, same number of leading dims
    for got, expected in zip(traced(other), net(other)):
        torch.testing.assert_close(got, expected)


def test_multiply_adds_of_dmca_match_the_layer_sizes():
    net = DMCAActor()  # 720 rays: 358 then 178 positions after the convolutions
    expected = 358 * 32 * 3 * 5 + 178 * 32 * 32 * 3 + 32 * 178 * 256 + (256 + 4) * 128 + 128 * 2
    assert net.multiply_adds() == expected
