import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.envs import Compose, InitTracker, TransformedEnv
from torchrl.modules import IndependentNormal, ProbabilisticActor, set_recurrent_mode
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value.functional import generalized_advantage_estimate

from torchrl_crowd.modules import CentralCritic, LatentActor, ScanEncoder, TrajectoryEncoder
from torchrl_crowd.objectives import HAPPOLoss

F_DIM = 6


def hand_made_batch(actor, n_envs=4, steps=6, n_agents=3, seed=0):
    """A [B, T] batch with features as data, actions sampled from ``actor``."""
    gen = torch.Generator().manual_seed(seed)
    feature = torch.randn(n_envs, steps, n_agents, F_DIM, generator=gen)
    group = TensorDict({"feature": feature}, batch_size=[n_envs, steps, n_agents])
    td = TensorDict({"humans": group}, batch_size=[n_envs, steps])
    with torch.no_grad():
        actor(td)
    done = torch.zeros(n_envs, steps, 1, dtype=torch.bool)
    done[0, 2] = True
    next_group = TensorDict(
        {
            "feature": torch.randn(n_envs, steps, n_agents, F_DIM, generator=gen),
            "reward": torch.randn(n_envs, steps, n_agents, 1, generator=gen),
            "reward_aux": torch.randn(n_envs, steps, n_agents, 1, generator=gen),
        },
        batch_size=[n_envs, steps, n_agents],
    )
    td["next"] = TensorDict({"humans": next_group, "done": done, "terminated": done.clone()}, batch_size=[n_envs, steps])
    td["done"] = torch.zeros(n_envs, steps, 1, dtype=torch.bool)
    return td


def make_actor(seed=0, n_codes=0):
    torch.manual_seed(seed)
    return LatentActor(feature_dim=F_DIM, n_codes=n_codes, hidden=(8,)).make_actor()


def params_of(module):
    return [p.detach().clone() for p in module.parameters()]


# ---------------------------------------------------------------- advantages
def test_advantages_match_torchrl_gae_per_head_and_lambda_combination():
    actor = make_actor()
    critic = CentralCritic(feature_dim=F_DIM, n_agents=3, hidden=(8,))
    batch = hand_made_batch(actor)
    loss = HAPPOLoss(actor, critic, gamma=0.9, gae_lambda=0.8)
    loss.compute_advantages(batch, lagrange_lambda=2.5)
    with torch.no_grad():
        v_main, v_aux = critic.values(batch["humans", "feature"])
        nv_main, nv_aux = critic.values(batch["next", "humans", "feature"])
    done = batch["next", "done"].unsqueeze(-2).expand(4, 6, 3, 1)
    for head, v, nv, r in (
        ("main", v_main, nv_main, batch["next", "humans", "reward"]),
        ("aux", v_aux, nv_aux, batch["next", "humans", "reward_aux"]),
    ):
        for agent in range(3):
            adv, target = generalized_advantage_estimate(
                0.9, 0.8, v[:, :, agent], nv[:, :, agent], r[:, :, agent], done[:, :, agent], done[:, :, agent]
            )
            assert torch.allclose(batch["humans", f"advantage_{head}"][:, :, agent], adv, atol=1e-5)
            assert torch.allclose(batch["humans", f"value_target_{head}"][:, :, agent], target, atol=1e-5)
    combined = 2.5 * batch["humans", "advantage_main"] + batch["humans", "advantage_aux"]
    assert torch.allclose(batch["humans", "advantage"], combined)


def test_advantages_of_finished_agents_are_zero():
    actor = make_actor()
    batch = hand_made_batch(actor)
    done = torch.zeros(4, 6, 3, 1, dtype=torch.bool)
    done[:, 3:, 1] = True  # agent 1 finished at t = 3 while the envs go on
    batch["humans", "done"] = done
    loss = HAPPOLoss(actor, CentralCritic(feature_dim=F_DIM, n_agents=3, hidden=(8,)))
    loss.compute_advantages(batch)
    assert torch.all(batch["humans", "advantage"][:, 3:, 1] == 0)
    assert torch.all(batch["humans", "advantage"][:, :3, 1] != 0)


# ---------------------------------------------------------------- the factor M
def test_factor_is_the_product_of_previous_agents_ratios():
    actors = [make_actor(seed=s) for s in range(3)]
    critic = CentralCritic(feature_dim=F_DIM, n_agents=3, hidden=(8,))
    batch = hand_made_batch(_stack_actor(actors))
    loss = HAPPOLoss(actors, critic, shared_actor=False, entropy_coef=0.0, normalize_advantage=False, max_grad_norm=None)
    loss.compute_advantages(batch)
    opt_a = torch.optim.SGD(loss.actor_parameters(), lr=0.5)
    opt_c = torch.optim.SGD(loss.critic_parameters(), lr=0.1)
    captured = []
    original = loss._agent_view

    def spy(*args):
        view = original(*args)
        captured.append(view["humans", "advantage"].detach().clone())
        return view

    loss._agent_view = spy
    loss.update(batch, opt_a, opt_c, ppo_epochs=1, num_minibatches=1, generator=torch.Generator().manual_seed(3))
    order = loss.last_permutation
    # each actor was updated once, so its final log-prob is the "after" of its turn; "before" is behaviour
    with torch.no_grad():
        ratios = []
        for agent in order:
            group = batch["humans"][..., agent : agent + 1]
            view = TensorDict({"humans": group}, batch_size=batch.batch_size)
            new = actors[agent].get_dist(view).log_prob(group["action"])
            ratios.append((new - group["action_log_prob"]).exp().unsqueeze(-1))
    advantage = batch["humans", "advantage"]
    expected_m = torch.ones_like(ratios[0])
    for position, agent in enumerate(order):
        a_i = advantage[..., agent : agent + 1, :]
        assert torch.allclose(captured[position], expected_m * a_i, atol=1e-5), position
        expected_m = expected_m * ratios[position]
    assert not torch.allclose(expected_m, torch.ones_like(expected_m))  # the updates did move the policies


def _stack_actor(actors):
    """A collection policy that applies actor i to agent i (for building the hand-made batch)."""

    class PerAgent(nn.Module):
        def forward(self, td):
            outs = []
            for i, actor in enumerate(actors):
                view = TensorDict({"humans": td["humans"][..., i : i + 1].clone(False)}, batch_size=td.batch_size)
                outs.append(actor(view)["humans"])
            td.set("humans", torch.cat(outs, dim=-1))
            return td

    return PerAgent()


def test_permutation_changes_across_iterations():
    actor = make_actor()
    loss = HAPPOLoss(actor, CentralCritic(feature_dim=F_DIM, n_agents=3, hidden=(8,)))
    batch = hand_made_batch(actor)
    loss.compute_advantages(batch)
    opt_a = torch.optim.Adam(loss.actor_parameters(), lr=1e-3)
    opt_c = torch.optim.Adam(loss.critic_parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(0)
    orders = []
    for _ in range(6):
        loss.update(batch, opt_a, opt_c, ppo_epochs=1, num_minibatches=2, generator=gen)
        orders.append(tuple(loss.last_permutation))
        assert sorted(orders[-1]) == [0, 1, 2]
    assert len(set(orders)) > 1


# ---------------------------------------------------------------- one agent = clipped PPO
def _ppo_keys(ppo):
    ppo.set_keys(
        advantage=("humans", "advantage"),
        value_target=("humans", "value_target_main"),
        value=("humans", "state_value_main"),
        sample_log_prob=("humans", "action_log_prob"),
        action=("humans", "action"),
    )
    return ppo


def _perturb(module, scale=0.3, seed=1):
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(torch.randn(p.shape, generator=gen) * scale)


def test_one_agent_equals_clip_ppo_objective_critic_and_gradients():
    actor = make_actor()
    critic = CentralCritic(feature_dim=F_DIM, n_agents=1, hidden=(8,))
    batch = hand_made_batch(actor, n_envs=5, steps=8, n_agents=1)
    happo = HAPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coef=0.0, value_clip=0.2, huber_delta=1.0)
    happo.compute_advantages(batch)
    _perturb(actor)  # the current policy differs from the behaviour one, so some ratios clip
    _perturb(critic, seed=2)
    ppo = _ppo_keys(
        ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_bonus=False, critic_coeff=1.0, loss_critic_type="smooth_l1",
                    clip_value=0.2, normalize_advantage=False, functional=False)
    )
    ours, theirs = happo(batch.clone(False)), ppo(batch.clone(False))
    assert float(theirs["clip_fraction"]) > 0
    assert torch.allclose(ours["loss_objective"], theirs["loss_objective"], atol=1e-6)
    assert torch.allclose(ours["loss_critic_main"], theirs["loss_critic"], atol=1e-6)
    params = list(actor.parameters())
    g_ours = torch.autograd.grad(happo(batch.clone(False))["loss_objective"], params)
    g_theirs = torch.autograd.grad(ppo(batch.clone(False))["loss_objective"], params)
    for a, b in zip(g_ours, g_theirs):
        assert torch.allclose(a, b, atol=1e-6)
    c_params = list(critic.parameters())
    g_ours = torch.autograd.grad(happo(batch.clone(False))["loss_critic_main"], c_params, allow_unused=True)
    g_theirs = torch.autograd.grad(ppo(batch.clone(False))["loss_critic"], c_params, allow_unused=True)
    for a, b in zip(g_ours, g_theirs):
        assert (a is None and b is None) or torch.allclose(a, b, atol=1e-6)


def test_one_agent_entropy_bonus_equals_clip_ppo_with_analytic_entropy():
    torch.manual_seed(0)
    net = TensorDictModule(
        nn.Sequential(nn.Linear(F_DIM, 4)), in_keys=[("humans", "feature")], out_keys=[("humans", "params")]
    )
    split = TensorDictModule(
        lambda x: (x[..., :2], nn.functional.softplus(x[..., 2:]) + 0.1),
        in_keys=[("humans", "params")],
        out_keys=[("humans", "loc"), ("humans", "scale")],
    )
    actor = ProbabilisticActor(
        TensorDictSequential(net, split),
        in_keys={"loc": ("humans", "loc"), "scale": ("humans", "scale")},
        out_keys=[("humans", "action")],
        distribution_class=IndependentNormal,
        return_log_prob=True,
    )
    critic = CentralCritic(feature_dim=F_DIM, n_agents=1, hidden=(8,))
    batch = hand_made_batch(actor, n_envs=3, steps=5, n_agents=1)
    happo = HAPPOLoss(actor, critic, entropy_coef=0.05, huber_delta=1.0)
    happo.compute_advantages(batch)
    _perturb(actor)
    ppo = _ppo_keys(
        ClipPPOLoss(actor, critic, entropy_bonus=True, entropy_coeff=0.05, loss_critic_type="smooth_l1",
                    clip_value=0.2, normalize_advantage=False, functional=False)
    )
    ours, theirs = happo(batch.clone(False)), ppo(batch.clone(False))
    for key in ("loss_objective", "loss_entropy"):
        assert torch.allclose(ours[key], theirs[key], atol=1e-6), key


def test_one_agent_update_equals_clip_ppo_steps():
    """A full update with one agent makes the same optimizer steps as ClipPPOLoss."""
    batch_actor = make_actor()
    batch = hand_made_batch(batch_actor, n_envs=4, steps=5, n_agents=1)
    results = []
    for use_ppo in (False, True):
        actor = make_actor()
        torch.manual_seed(5)
        critic = CentralCritic(feature_dim=F_DIM, n_agents=1, hidden=(8,))
        happo = HAPPOLoss(actor, critic, entropy_coef=0.0, normalize_advantage=False, max_grad_norm=None, huber_delta=1.0)
        data = batch.clone()
        happo.compute_advantages(data)
        opt = torch.optim.SGD(actor.parameters(), lr=0.3)
        if use_ppo:
            ppo = _ppo_keys(ClipPPOLoss(actor, None, entropy_bonus=False, normalize_advantage=False, functional=False))
            flat = data.reshape(-1)
            for _ in range(3):
                opt.zero_grad()
                ppo(flat)["loss_objective"].backward()
                opt.step()
        else:
            copt = torch.optim.SGD(critic.parameters(), lr=0.0)
            happo.update(data, opt, copt, ppo_epochs=3, num_minibatches=1)
        results.append(params_of(actor))
    for a, b in zip(*results):
        assert torch.allclose(a, b, atol=1e-5)


# ---------------------------------------------------------------- the full iteration
def test_update_runs_shared_and_separate_and_changes_parameters():
    for shared in (True, False):
        actors = make_actor() if shared else [make_actor(seed=s) for s in range(3)]
        critic = CentralCritic(feature_dim=F_DIM, n_agents=3, hidden=(8,))
        collect = actors if shared else _stack_actor(actors)
        batch = hand_made_batch(collect)
        loss = HAPPOLoss(actors, critic, shared_actor=shared)
        loss.compute_advantages(batch, 1.0)
        before_a, before_c = params_of(nn.ModuleList(loss.actors)), params_of(critic)
        opt_a = torch.optim.Adam(loss.actor_parameters(), lr=1e-2)
        opt_c = torch.optim.Adam(loss.critic_parameters(), lr=1e-2)
        stats = loss.update(batch, opt_a, opt_c, ppo_epochs=2, num_minibatches=2)
        assert all(math.isfinite(v) for v in stats.values())
        assert any(not torch.equal(a, b) for a, b in zip(before_a, params_of(nn.ModuleList(loss.actors))))
        assert any(not torch.equal(a, b) for a, b in zip(before_c, params_of(critic)))


def test_bad_inputs_raise():
    actor = make_actor()
    critic = CentralCritic(feature_dim=F_DIM, n_agents=3, hidden=(8,))
    with pytest.raises(ValueError, match="clip_epsilon"):
        HAPPOLoss(actor, critic, clip_epsilon=1.5)
    with pytest.raises(TypeError):
        HAPPOLoss([actor], critic, shared_actor=True)
    loss = HAPPOLoss(actor, critic)
    batch = hand_made_batch(actor)
    with pytest.raises(ValueError, match=r"\[B, T\]"):
        loss.compute_advantages(batch.reshape(-1))
    with pytest.raises(KeyError, match="compute_advantages"):
        loss.update(batch, torch.optim.SGD(loss.actor_parameters(), lr=0.1), torch.optim.SGD(critic.parameters(), lr=0.1))
    with pytest.raises(ValueError, match="lagrange_lambda"):
        loss.compute_advantages(batch, lagrange_lambda=-1.0)


# ---------------------------------------------------------------- with f_β on CrowdEnv
def test_crowd_env_integration_with_recurrent_encoder():
    from torchrl_crowd.envs import CrowdEnv
    from torchrl_crowd.modules import Discriminator
    from torchrl_crowd.objectives import DiscriminatorLoss
    from torchrl_crowd.transforms import DiscriminatorReward, LatentCode

    torch.manual_seed(0)
    n_codes, hidden = 3, 16
    encoder = TrajectoryEncoder(ScanEncoder(n_rays=720, out_dim=32), hidden_size=hidden)
    actor = LatentActor(feature_dim=hidden, n_codes=n_codes, hidden=(16,)).make_actor()
    critic = CentralCritic(feature_dim=hidden, n_agents=2, hidden=(16,))
    disc = Discriminator(feature_dim=hidden, n_codes=n_codes)
    base = CrowdEnv(scenario="open_room", num_envs=2, n_humans=2, robot=False, device="cpu", seed=0, time_limit=0.6)
    env = TransformedEnv(
        base, Compose(InitTracker(), LatentCode(n_codes), encoder.make_tensordict_primer(2), DiscriminatorReward(disc, n_codes))
    )
    policy = TensorDictSequential(encoder, actor)
    with torch.no_grad():
        batch = env.rollout(10, policy, break_when_any_done=False)  # crosses a time-limit reset
    assert bool(batch["next", "truncated"].any())
    loss = HAPPOLoss(actor, critic, encoder=encoder, discriminator_loss=DiscriminatorLoss(disc), chunk_length=5)
    loss.compute_advantages(batch, 1.0)
    # V(s_{t+1}) must equal the critic on f_β of the true next observation, also across the reset
    with torch.no_grad():
        step = batch["next"].clone(False).reshape(-1)
        step["is_init"] = torch.zeros(step.shape[0], 1, dtype=torch.bool)
        next_feature = encoder(step)["humans", "feature"].reshape(2, 10, 2, hidden)
        assert torch.allclose(loss._next_features(batch, batch["humans", "feature"]), next_feature, atol=1e-5)
    with torch.no_grad():  # chunks restart from the stored state: same features while θ is unchanged
        chunked = loss.features(loss._chunk(batch)).reshape(2, 10, 2, hidden)
        assert torch.allclose(chunked, batch["humans", "feature"], atol=1e-5)
    with pytest.raises(ValueError, match="chunk_length"):
        HAPPOLoss(actor, critic, encoder=encoder, chunk_length=4)._chunk(batch)
    with torch.no_grad():  # pooling the batch once leaves f_β unchanged
        pooled = loss.prepool(batch)
        assert pooled["humans", "observation", "scan_pooled"].shape[-1] == 80
        assert ("humans", "observation", "scan") not in pooled.keys(True)
        assert torch.allclose(loss.features(pooled), loss.features(batch), atol=1e-6)
    opt_a = torch.optim.Adam(loss.actor_parameters(), lr=1e-3)
    opt_c = torch.optim.Adam(loss.critic_parameters(), lr=1e-3)
    enc_before = params_of(encoder)
    stats = loss.update(batch, opt_a, opt_c, ppo_epochs=2, num_minibatches=2)
    assert {"loss_objective", "loss_critic", "loss_discriminator", "discriminator_accuracy"} <= set(stats)
    assert all(math.isfinite(v) for v in stats.values())
    assert any(not torch.equal(a, b) for a, b in zip(enc_before, params_of(encoder)))  # f_β is trained


def test_truncated_agents_bootstrap_and_terminated_do_not():
    actor = make_actor()
    critic = CentralCritic(feature_dim=F_DIM, n_agents=3, hidden=(8,))
    batch = hand_made_batch(actor)
    batch["next", "done"] = torch.zeros(4, 6, 1, dtype=torch.bool)
    batch["next", "terminated"] = torch.zeros(4, 6, 1, dtype=torch.bool)
    done = torch.zeros(4, 6, 3, 1, dtype=torch.bool)
    done[:, 5] = True  # every agent's episode ends at the last step ...
    terminated = done.clone()
    terminated[:, 5, 0] = False  # ... agent 0 by the time limit (truncated)
    batch["next", "humans", "done"], batch["next", "humans", "terminated"] = done, terminated
    loss = HAPPOLoss(actor, critic, gamma=0.9, gae_lambda=0.8)
    loss.compute_advantages(batch)
    with torch.no_grad():
        v = critic.values(batch["humans", "feature"])[0][:, 5]
        next_mask = ~terminated[:, 5]
        nv = critic.values(batch["next", "humans", "feature"][:, 5], next_mask)[0]
    r = batch["next", "humans", "reward"][:, 5]
    adv = batch["humans", "advantage_main"][:, 5]
    assert torch.allclose(adv[:, 0], r[:, 0] + 0.9 * nv[:, 0] - v[:, 0], atol=1e-5)
    assert torch.all(nv[:, 0] != 0)
    assert torch.allclose(adv[:, 1:], r[:, 1:] - v[:, 1:], atol=1e-5)


def test_separate_actors_with_a_shared_recurrent_encoder():
    torch.manual_seed(0)
    hidden = 8
    encoder = TrajectoryEncoder(ScanEncoder(n_rays=40, pool_bins=20, out_dim=8), hidden_size=hidden)
    actors = [LatentActor(feature_dim=hidden, n_codes=0, hidden=(8,)).make_actor() for _ in range(2)]
    critic = CentralCritic(feature_dim=hidden, n_agents=2, hidden=(8,))
    n_envs, steps = 4, 6
    group = TensorDict(
        {"observation": {"scan": torch.rand(n_envs, steps, 2, 40) * 6, "state": torch.randn(n_envs, steps, 2, 6)}},
        batch_size=[n_envs, steps, 2],
    )
    is_init = torch.zeros(n_envs, steps, 1, dtype=torch.bool)
    is_init[:, 0] = True
    is_init[1, 3] = True
    batch = TensorDict({"humans": group, "is_init": is_init}, batch_size=[n_envs, steps])
    with torch.no_grad(), set_recurrent_mode(True):
        encoder(batch)
        batch.set("humans", _stack_actor(actors)(batch)["humans"])
    done = torch.zeros(n_envs, steps, 1, dtype=torch.bool)
    done[1, 2] = True
    next_group = TensorDict(
        {"observation": {"scan": torch.rand(n_envs, steps, 2, 40) * 6, "state": torch.randn(n_envs, steps, 2, 6)},
         "rnn_hidden": batch["next", "humans", "rnn_hidden"], "reward": torch.randn(n_envs, steps, 2, 1)},
        batch_size=[n_envs, steps, 2],
    )
    batch["next"] = TensorDict({"humans": next_group, "done": done, "terminated": done.clone()}, [n_envs, steps])
    loss = HAPPOLoss(actors, critic, shared_actor=False, encoder=encoder, chunk_length=3)
    loss.compute_advantages(batch)
    before = [params_of(a) for a in actors]
    opt_a = torch.optim.Adam(loss.actor_parameters(), lr=1e-2)
    opt_c = torch.optim.Adam(loss.critic_parameters(), lr=1e-2)
    stats = loss.update(batch, opt_a, opt_c, ppo_epochs=1, num_minibatches=2)
    assert math.isfinite(stats["loss_objective"]) and stats["factor_min"] > 0
    for actor, old in zip(actors, before):  # each agent's own actor was trained
        assert any(not torch.equal(a, b) for a, b in zip(old, params_of(actor)))


# ---------------------------------------------------------------- the clip anchor (decoupled PPO)
def _updated(anchor, batch, seed=0, **kwargs):
    actor = make_actor(seed=seed)
    critic = CentralCritic(feature_dim=F_DIM, n_agents=3, hidden=(8,))
    loss = HAPPOLoss(actor, critic, clip_anchor=anchor, **kwargs)
    batch = batch.clone()
    loss.compute_advantages(batch, 1.0)
    opt_a = torch.optim.SGD(loss.actor_parameters(), lr=0.05)
    opt_c = torch.optim.SGD(loss.critic_parameters(), lr=0.05)
    stats = loss.update(batch, opt_a, opt_c, ppo_epochs=2, num_minibatches=2, generator=torch.Generator().manual_seed(3))
    return params_of(actor), stats


def test_proximal_anchor_without_lag_is_the_behaviour_update():
    """Collected by the policy being updated, the proximal anchor is standard HAPPO (weights 1)."""
    batch = hand_made_batch(make_actor(seed=0))
    behaviour, _ = _updated("behaviour", batch)
    proximal, stats = _updated("proximal", batch)
    assert all(torch.allclose(a, b, atol=1e-6) for a, b in zip(behaviour, proximal))
    assert stats["behaviour_weight_mean"] == pytest.approx(1.0, abs=1e-5)
    assert stats["behaviour_weight_truncated"] == 0.0


def test_proximal_anchor_clips_around_the_current_policy_and_weights_the_lag():
    """A batch from an older policy: the behaviour anchor starts with clipped samples, the proximal one
    starts unclipped and carries π_prox/π_behaviour as a weight, truncated at max_behaviour_weight."""
    old = make_actor(seed=0)
    batch = hand_made_batch(old)
    current = make_actor(seed=0)
    _perturb(current, scale=0.5, seed=4)  # the learner moved on since the batch was collected
    critic = CentralCritic(feature_dim=F_DIM, n_agents=3, hidden=(8,))
    view = batch.clone()
    view.set(("humans", "mask"), torch.ones(4, 6, 3, 1, dtype=torch.bool))
    view.get(("humans", "mask"))[0, 0, 0] = False  # one padding agent-step
    loss = HAPPOLoss(current, critic, clip_anchor="proximal", max_behaviour_weight=1.2)
    with torch.no_grad():  # the stored actions under the current policy
        proximal = current.get_dist(view.clone()).log_prob(view.get(("humans", "action")))
    behaviour = view.get(("humans", "action_log_prob")).clone()
    stats = loss.anchor_to_proximal(view)
    weight = view.get(("humans", "behaviour_weight"))
    expected = (proximal - behaviour).exp().clamp(max=1.2)
    expected[0, 0, 0] = 1.0
    assert torch.allclose(weight, expected, atol=1e-5)
    assert torch.allclose(view.get(("humans", "action_log_prob")), proximal, atol=1e-6)
    assert 0.0 < stats["behaviour_weight_truncated"] < 1.0 and stats["behaviour_weight_max"] == pytest.approx(1.2)
    # the first minibatch of an update: nothing clipped around π_prox, much clipped around π_behaviour
    lagged = batch.clone()
    lagged.set(("humans", "advantage"), torch.randn(4, 6, 3, 1, generator=torch.Generator().manual_seed(0)))
    anchored = lagged.clone()
    HAPPOLoss(current, critic, clip_anchor="proximal").anchor_to_proximal(anchored)
    clip_behaviour = HAPPOLoss(current, critic).actor_loss(lagged)[0]["clip_fraction"]
    clip_proximal = HAPPOLoss(current, critic).actor_loss(anchored)[0]["clip_fraction"]
    assert clip_behaviour > 0.2 and float(clip_proximal) == 0.0


def test_clip_anchor_is_checked():
    actor = make_actor()
    critic = CentralCritic(feature_dim=F_DIM, n_agents=3, hidden=(8,))
    with pytest.raises(ValueError, match="clip_anchor='newest' must be one of"):
        HAPPOLoss(actor, critic, clip_anchor="newest")
    with pytest.raises(ValueError, match="max_behaviour_weight"):
        HAPPOLoss(actor, critic, clip_anchor="proximal", max_behaviour_weight=0.5)
