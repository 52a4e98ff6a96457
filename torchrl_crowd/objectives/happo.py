"""HAPPO (Zhong et al., JMLR 2024) with two value heads and the Lagrangian-weighted advantage."""

from __future__ import annotations

import math
from typing import Iterator, Sequence

import torch
import torch.nn.functional as F
from torch.profiler import record_function
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.modules import set_recurrent_mode

from torchrl_crowd.modules.agent_mask import agent_mask
from torchrl_crowd.objectives.discriminator_loss import DiscriminatorLoss
from torchrl_crowd.objectives.gae import multiagent_gae

__all__ = ["HAPPOLoss", "TrainingDiverged"]


class TrainingDiverged(FloatingPointError):
    """A loss term or a gradient of the update is NaN or infinite; raised before the optimizer step.

    The message names the term (``loss_entropy``, ``grad_norm_actor`` ...); the training loop adds
    the iteration. Typical cause: learning rates too large for the reward scale.
    """


def _masked_mean(value: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Mean of ``value`` over the entries where ``weight`` (0/1, broadcastable) is 1."""
    weight = weight.to(value.dtype).expand_as(value)
    return (value * weight).sum() / weight.sum().clamp_min(1.0)


#: values of ``HAPPOLoss(clip_anchor=...)`` (recipe ``loss.clip_anchor``)
CLIP_ANCHORS = ("behaviour", "proximal")


class HAPPOLoss(nn.Module):
    """Heterogeneous-Agent PPO for one agent group, with main and auxiliary value heads.

    One call of :meth:`update` is one HAPPO iteration (HARL's ``OnPolicyHARunner.train``):

    1. draw a random permutation ``i_1 … i_n`` of the agents (``self.last_permutation``);
    2. for ``m = 1 … n``: train the actor of agent ``i_m`` for ``ppo_epochs`` × ``num_minibatches``
       steps on its own samples with the clipped surrogate on ``M · A``, where ``M`` is the
       per-sample product of the probability ratios ``π_new/π_old`` of the agents ``i_1 … i_{m−1}``
       updated before it (measured right before and right after each of their updates, never
       clipped). Because ``M > 0``, ``−M·min(rA, clip(r)A) = −min(r·MA, clip(r)·MA)``: the
       surrogate is exactly clipped PPO with advantage ``M·A``;
    3. train the critic (both heads) with the clipped Huber loss on the post-update features.

    With ``shared_actor=True`` (homogeneous humans, the default) all agents use one actor and the
    sequential updates are applied to that one network in turn (HARL's behaviour with shared
    parameters); with ``shared_actor=False`` ``actor`` is a sequence of ``n`` actors. With one
    agent the update is exactly clipped PPO (:class:`torchrl.objectives.ClipPPOLoss`).

    The advantage is ``A = λ·A_main + A_aux`` (paper's Lagrangian weighting of advantages), each
    from its own GAE over the per-agent done flags (:meth:`compute_advantages`).

    Trajectory features: if ``encoder`` (f_β, e.g. a
    :class:`~torchrl_crowd.modules.TrajectoryEncoder`) is given, the loss runs it once per actor
    minibatch (with gradients: f_β is trained by the actor loss and, if ``discriminator_loss`` is
    given, by L_ce on the same features — eq. 6) and the critic reads the features detached (eq. 7–8
    train only the value weights ξ). Without an encoder, ``(G, "feature")`` must be in the batch.

    Args:
        actor: a TorchRL probabilistic actor reading ``(G, "feature")`` (see
            :meth:`LatentActor.make_actor <torchrl_crowd.modules.LatentActor.make_actor>`), or a
            sequence of ``n`` of them when ``shared_actor=False``.
        critic: a TensorDict module writing ``(G, "state_value_main")`` and
            ``(G, "state_value_aux")`` from ``(G, "feature")`` and ``(G, "mask")`` (e.g.
            :class:`~torchrl_crowd.modules.CentralCritic`).
        clip_epsilon: PPO ratio clip ε.
        entropy_coef: entropy bonus weight.
        value_clip: clip radius of the value update around the collection-time value (None: off).
        huber_delta: δ of the Huber value loss.
        gamma: discount.
        gae_lambda: GAE λ.
        group: agent group.
        shared_actor: one actor for all agents (True) or one per agent (False).
        encoder: optional f_β module writing ``(G, "feature")``; attribute ``recurrent = True``
            makes the loss train it on sequences (chunks of ``chunk_length`` steps, see below).
        discriminator_loss: optional :class:`DiscriminatorLoss` whose L_ce is added to every actor
            minibatch loss (its parameters must then be in the actor optimizer).
        normalize_advantage: standardize ``A`` over the live agent-steps once per iteration
            (before ``M`` multiplies it; HARL's FP setting).
        max_grad_norm: gradient-norm clip of every optimizer step (None: off).
        critic_coef: weight of the value loss.
        aux_value_coef: weight of the auxiliary head inside the value loss.
        samples_mc_entropy: samples for the entropy estimate when the distribution has no
            closed form (TanhNormal), as in TorchRL's PPO losses.
        clip_anchor: what the ratio clip is centred on. ``"behaviour"`` (default): the policy that
            collected the batch, i.e. the stored ``action_log_prob`` (standard PPO / HAPPO).
            ``"proximal"``: the policy at the start of this update (decoupled PPO, Hilton et al.,
            *Batch size-invariance for policy optimization*, 2022): the clipped surrogate is taken
            on ``π/π_prox`` and weighted by ``w = π_prox/π_behaviour`` (detached), so a batch
            collected by an older policy (``collector.overlap``) still gets a full trust region
            around the current one. With no lag, ``π_prox = π_behaviour`` and both anchors give the
            same update (up to float rounding; ``"proximal"`` costs one extra forward pass).
        max_behaviour_weight: upper bound of ``w`` with ``clip_anchor="proximal"`` (truncated
            importance weight, as V-trace's ρ̄; ``None``: not truncated).
        chunk_length: with a recurrent encoder, the actor is trained on chunks of this many
            steps, each starting from the recurrent state stored at collection (HARL's
            ``data_chunk_length``; truncated back-propagation through time). Short chunks give
            the GRU many rows per step instead of a few long sequences, which is what makes it
            fast on a CPU (16 is a good value). ``T`` must be a multiple of it; ``None`` (default)
            trains on whole ``T``-step sequences. Advantages and critic features always use whole
            sequences.

    Keys (G = group): reads ``(G, "action")``, ``(G, "action_log_prob")``, ``("next", G,
    "reward")``, ``("next", G, "reward_aux")`` (optional), per-agent or root done flags; writes
    ``(G, "advantage_main" | "advantage_aux" | "advantage")``, ``(G, "value_target_main" |
    "value_target_aux")`` and ``(G, "state_value_main" | "state_value_aux")``.
    """

    def __init__(
        self,
        actor: TensorDictModuleBase | Sequence[TensorDictModuleBase],
        critic: TensorDictModuleBase,
        clip_epsilon: float = 0.2,
        entropy_coef: float = 0.01,
        value_clip: float | None = 0.2,
        huber_delta: float = 10.0,
        gamma: float = 0.99,
        gae_lambda: float = 0.95,
        group: str = "humans",
        shared_actor: bool = True,
        *,
        encoder: TensorDictModuleBase | None = None,
        discriminator_loss: DiscriminatorLoss | None = None,
        normalize_advantage: bool = True,
        max_grad_norm: float | None = 10.0,
        critic_coef: float = 1.0,
        aux_value_coef: float = 1.0,
        samples_mc_entropy: int = 1,
        chunk_length: int | None = None,
        clip_anchor: str = "behaviour",
        max_behaviour_weight: float | None = 2.0,
    ) -> None:
        super().__init__()
        checks = {
            "clip_epsilon": (clip_epsilon, 0.0 < clip_epsilon < 1.0, "in (0, 1)"),
            "entropy_coef": (entropy_coef, entropy_coef >= 0.0, ">= 0"),
            "huber_delta": (huber_delta, huber_delta > 0.0, "> 0"),
            "gamma": (gamma, 0.0 <= gamma <= 1.0, "in [0, 1]"),
            "gae_lambda": (gae_lambda, 0.0 <= gae_lambda <= 1.0, "in [0, 1]"),
            "critic_coef": (critic_coef, critic_coef >= 0.0, ">= 0"),
            "aux_value_coef": (aux_value_coef, aux_value_coef >= 0.0, ">= 0"),
            "samples_mc_entropy": (samples_mc_entropy, samples_mc_entropy >= 1, ">= 1"),
        }
        if value_clip is not None:
            checks["value_clip"] = (value_clip, value_clip > 0.0, "> 0 or None")
        if chunk_length is not None:
            checks["chunk_length"] = (chunk_length, isinstance(chunk_length, int) and chunk_length >= 1, "an int >= 1 or None")
        if max_grad_norm is not None:
            checks["max_grad_norm"] = (max_grad_norm, max_grad_norm > 0.0, "> 0 or None")
        if max_behaviour_weight is not None:
            checks["max_behaviour_weight"] = (max_behaviour_weight, max_behaviour_weight >= 1.0, ">= 1 or None")
        if clip_anchor not in CLIP_ANCHORS:
            raise ValueError(f"HAPPOLoss: clip_anchor={clip_anchor!r} must be one of {CLIP_ANCHORS}.")
        for name, (value, ok, rule) in checks.items():
            if not ok or (isinstance(value, float) and math.isnan(value)):
                raise ValueError(f"HAPPOLoss: {name}={value!r} must be {rule}.")
        self.shared_actor = bool(shared_actor)
        if self.shared_actor:
            if isinstance(actor, (list, tuple, nn.ModuleList)):
                raise TypeError("HAPPOLoss: shared_actor=True expects one actor; pass shared_actor=False for a list.")
            self.actors = nn.ModuleList([actor])
        else:
            if not isinstance(actor, (list, tuple, nn.ModuleList)) or len(actor) < 1:
                raise TypeError("HAPPOLoss: shared_actor=False expects a sequence with one actor per agent.")
            self.actors = nn.ModuleList(actor)
        self.critic = critic
        self.encoder = encoder
        self.discriminator_loss = discriminator_loss
        self.group = group
        self.clip_epsilon = float(clip_epsilon)
        self.entropy_coef = float(entropy_coef)
        self.value_clip = None if value_clip is None else float(value_clip)
        self.huber_delta = float(huber_delta)
        self.gamma = float(gamma)
        self.gae_lambda = float(gae_lambda)
        self.normalize_advantage = bool(normalize_advantage)
        self.max_grad_norm = None if max_grad_norm is None else float(max_grad_norm)
        self.critic_coef = float(critic_coef)
        self.aux_value_coef = float(aux_value_coef)
        self.samples_mc_entropy = int(samples_mc_entropy)
        self.chunk_length = chunk_length
        self.clip_anchor = clip_anchor
        self.max_behaviour_weight = None if max_behaviour_weight is None else float(max_behaviour_weight)
        self.last_permutation: list[int] | None = None
        g = group
        self.keys = {
            "feature": (g, "feature"),
            "action": (g, "action"),
            "log_prob": (g, "action_log_prob"),
            "advantage": (g, "advantage"),
            "advantage_main": (g, "advantage_main"),
            "advantage_aux": (g, "advantage_aux"),
            "value_main": (g, "state_value_main"),
            "value_aux": (g, "state_value_aux"),
            "target_main": (g, "value_target_main"),
            "target_aux": (g, "value_target_aux"),
            "mask": (g, "mask"),
            "behaviour_weight": (g, "behaviour_weight"),
        }

    # ------------------------------------------------------------------ parameters
    def actor_parameters(self) -> list[nn.Parameter]:
        """Parameters the actor optimizer must hold: actors, f_β and the attached discriminator."""
        modules: list[nn.Module] = list(self.actors)
        if self.encoder is not None:
            modules.append(self.encoder)
        if self.discriminator_loss is not None:
            modules.append(self.discriminator_loss.discriminator)
        return _unique_parameters(modules)

    def critic_parameters(self) -> list[nn.Parameter]:
        """Parameters the critic optimizer must hold (the value heads ξ)."""
        actor_ids = {id(p) for p in self.actor_parameters()}
        return [p for p in _unique_parameters([self.critic]) if id(p) not in actor_ids]

    # ------------------------------------------------------------------ building blocks
    def _actor(self, agent: int) -> TensorDictModuleBase:
        return self.actors[0] if self.shared_actor else self.actors[agent]

    def _recurrent(self) -> bool:
        return self.encoder is not None and bool(getattr(self.encoder, "recurrent", False))

    def features(self, tensordict: TensorDictBase) -> torch.Tensor:
        """f_β of every agent-step ``[..., n, F]`` (sequence mode over a ``[B, T]`` batch).

        Runs on a shallow copy, so the input's entries are untouched. Gradients flow when the
        caller has them enabled.
        """
        if self.encoder is None:
            feature = tensordict.get(self.keys["feature"], None)
            if feature is None:
                raise KeyError(
                    f"HAPPOLoss: no encoder given and {self.keys['feature']} is not in the batch; pass "
                    "encoder=<f_β module> or store the features at collection."
                )
            return feature
        sequence = self._recurrent() and tensordict.ndim >= 2
        with set_recurrent_mode(sequence):
            return self.encoder(tensordict.clone(False)).get(self.keys["feature"])

    def _dist(self, tensordict: TensorDictBase, feature: torch.Tensor, actor: TensorDictModuleBase):
        td = tensordict.clone(False)
        td.set(self.keys["feature"], feature)
        return actor.get_dist(td)

    def _entropy(self, dist) -> torch.Tensor:
        try:
            entropy = dist.entropy()
        except NotImplementedError:
            sample = dist.rsample((self.samples_mc_entropy,))
            entropy = -dist.log_prob(sample).mean(0)
        return entropy.unsqueeze(-1)

    def actor_loss(
        self, tensordict: TensorDictBase, actor: TensorDictModuleBase | None = None
    ) -> tuple[TensorDict, torch.Tensor]:
        """Clipped surrogate on ``(G, "advantage")`` (already multiplied by M) and entropy bonus.

        Args:
            tensordict: agent-steps ``[..., n]`` with action, behaviour log-prob, advantage.
            actor: the actor to evaluate (default: the shared one).

        With a ``(G, "behaviour_weight")`` entry (written by :meth:`anchor_to_proximal`) the
        surrogate of each sample is multiplied by it, and ``(G, "action_log_prob")`` is then the
        proximal policy's log-probability the clip is centred on.

        Returns:
            ``(TensorDict(loss_objective, loss_entropy, entropy, clip_fraction, kl_approx), feature)``.
        """
        actor = self.actors[0] if actor is None else actor
        feature = self.features(tensordict)
        dist = self._dist(tensordict, feature, actor)
        action = tensordict.get(self.keys["action"])
        if action.requires_grad:
            raise RuntimeError(f"HAPPOLoss: the stored {self.keys['action']} requires grad; detach it at collection.")
        log_prob = dist.log_prob(action)
        behaviour = tensordict.get(self.keys["log_prob"], None)
        if behaviour is None:
            raise KeyError(f"HAPPOLoss: {self.keys['log_prob']} missing; collect with return_log_prob=True.")
        advantage = tensordict.get(self.keys["advantage"], None)
        if advantage is None:
            raise KeyError(f"HAPPOLoss: {self.keys['advantage']} missing; call compute_advantages(batch) first.")
        mask = agent_mask(tensordict, self.group)
        log_weight = (log_prob - behaviour.reshape(log_prob.shape)).unsqueeze(-1)
        # clip in log space like torchrl's ClipPPOLoss, so both give identical numbers
        log_weight_clip = log_weight.clamp(math.log1p(-self.clip_epsilon), math.log1p(self.clip_epsilon))
        gain = torch.minimum(log_weight.exp() * advantage, log_weight_clip.exp() * advantage)
        behaviour_weight = tensordict.get(self.keys["behaviour_weight"], None)
        if behaviour_weight is not None:
            gain = gain * behaviour_weight.reshape(log_prob.shape).unsqueeze(-1)
        entropy = self._entropy(dist)
        out = TensorDict(
            {
                "loss_objective": -_masked_mean(gain, mask),
                "loss_entropy": -self.entropy_coef * _masked_mean(entropy, mask),
                "entropy": _masked_mean(entropy.detach(), mask),
                "clip_fraction": _masked_mean((log_weight_clip != log_weight).to(gain.dtype), mask).detach(),
                "kl_approx": _masked_mean(-log_weight.detach(), mask),
            }
        )
        return out, feature

    def critic_loss(self, tensordict: TensorDictBase, feature: torch.Tensor | None = None) -> TensorDict:
        """Clipped Huber loss of both value heads on detached features.

        Args:
            tensordict: agent-steps ``[..., n]`` with value targets and collection-time values.
            feature: features to use (default: :meth:`features` of ``tensordict``); detached here.

        Returns:
            ``TensorDict(loss_critic, loss_critic_main, loss_critic_aux, value_clip_fraction)``.
        """
        feature = self.features(tensordict) if feature is None else feature
        mask = agent_mask(tensordict, self.group)
        old_main = tensordict.get(self.keys["value_main"], None)
        old_aux = tensordict.get(self.keys["value_aux"], None)
        td = tensordict.clone(False)
        td.set(self.keys["feature"], feature.detach())
        td.set(self.keys["mask"], mask)
        td = self.critic(td)
        out = {}
        clip_fractions = []
        for head, old in (("main", old_main), ("aux", old_aux)):
            target = tensordict.get(self.keys[f"target_{head}"], None)
            if target is None:
                raise KeyError(f"HAPPOLoss: {self.keys[f'target_{head}']} missing; call compute_advantages first.")
            value = td.get(self.keys[f"value_{head}"])
            loss = F.huber_loss(value, target, reduction="none", delta=self.huber_delta)
            if self.value_clip is not None:
                if old is None:
                    raise KeyError(f"HAPPOLoss: value_clip needs the collection-time {self.keys[f'value_{head}']}.")
                delta = (value - old).clamp(-self.value_clip, self.value_clip)
                clip_fractions.append(_masked_mean((delta != value - old).to(value.dtype), mask).detach())
                loss_clipped = F.huber_loss(old + delta, target, reduction="none", delta=self.huber_delta)
                loss = torch.maximum(loss, loss_clipped)
            out[f"loss_critic_{head}"] = _masked_mean(loss, mask)
        out["loss_critic"] = self.critic_coef * (out["loss_critic_main"] + self.aux_value_coef * out["loss_critic_aux"])
        if clip_fractions:
            out["value_clip_fraction"] = torch.stack(clip_fractions).mean()
        return TensorDict(out)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """All losses on one batch with the shared actor and ``M = 1`` (a MAPPO-style step).

        With one agent this is torchrl's ``ClipPPOLoss`` with a second value head:
        ``loss_objective``, ``loss_entropy`` and ``loss_critic_main`` match it term by term.
        """
        if not self.shared_actor:
            raise RuntimeError("HAPPOLoss.forward needs shared_actor=True; use update() for separate actors.")
        out, feature = self.actor_loss(tensordict)
        out.update(self.critic_loss(tensordict, feature))
        return out

    # ------------------------------------------------------------------ advantages
    @torch.no_grad()
    def compute_advantages(self, batch: TensorDictBase, lagrange_lambda: float = 1.0) -> TensorDictBase:
        """GAE per head on a collected batch ``[B, T]`` and ``A = λ·A_main + A_aux``.

        Uses the batch's ``(G, "feature")`` when present (the collection policy computed it with
        the current parameters) and recomputes it with ``encoder`` otherwise. ``V(s_{t+1})`` comes
        from ``feature[t+1]`` inside a trajectory; at the batch end and after a reset it is
        computed from the ``"next"`` observation and recurrent state (one batched encoder step),
        so truncated episodes bootstrap correctly.

        Args:
            batch: collector output ``[B, T]`` (``split_trajs=False``), group batch ``[B, T, n]``.
            lagrange_lambda: λ ≥ 0 from :class:`~torchrl_crowd.hooks.PILagrangian` (1 if unused).

        Returns:
            ``batch``, with the advantage, value-target and value entries written.
        """
        if batch.ndim != 2:
            raise ValueError(
                f"HAPPOLoss.compute_advantages needs a [B, T] batch (envs × time), got batch_size "
                f"{tuple(batch.batch_size)}; collect with split_trajs=False and keep the time dim."
            )
        if not (lagrange_lambda >= 0.0) or math.isinf(lagrange_lambda):
            raise ValueError(f"compute_advantages: lagrange_lambda must be finite and >= 0, got {lagrange_lambda}.")
        g = self.group
        feature = batch.get(self.keys["feature"], None)
        if feature is None:
            feature = self.features(batch)
        mask = agent_mask(batch, g)
        next_td = batch.get("next")
        reward = next_td.get((g, "reward"), None)
        if reward is None:
            raise KeyError(f"compute_advantages: ('next', {g!r}, 'reward') missing from the batch.")
        reward_aux = next_td.get((g, "reward_aux"), None)
        if reward_aux is None:
            reward_aux = torch.zeros_like(reward)
        done, terminated = self._next_done(next_td, reward.shape)
        next_feature = self._next_features(batch, feature)
        # agents in s_{t+1}: those live at t that did not terminate; a truncated agent keeps its
        # value (the env may already flag it done/inactive, but its return goes on)
        next_mask = mask & ~terminated
        v_main, v_aux = self._values(batch, feature, mask)
        nv_main, nv_aux = self._values(next_td, next_feature, next_mask)
        adv_main, target_main = multiagent_gae(self.gamma, self.gae_lambda, v_main, nv_main, reward, done, terminated)
        adv_aux, target_aux = multiagent_gae(self.gamma, self.gae_lambda, v_aux, nv_aux, reward_aux, done, terminated)
        live = mask.to(adv_main.dtype)
        adv_main, adv_aux = adv_main * live, adv_aux * live
        batch.set(self.keys["advantage_main"], adv_main)
        batch.set(self.keys["advantage_aux"], adv_aux)
        self.combine_advantages(batch, lagrange_lambda)
        batch.set(self.keys["target_main"], target_main)
        batch.set(self.keys["target_aux"], target_aux)
        batch.set(self.keys["value_main"], v_main)
        batch.set(self.keys["value_aux"], v_aux)
        return batch

    def combine_advantages(self, batch: TensorDictBase, lagrange_lambda: float) -> TensorDictBase:
        """Rewrites ``(G, "advantage")`` = ``λ·A_main + A_aux`` from the stored per-head advantages.

        Lets a runner read the values written by :meth:`compute_advantages`, update λ with
        :class:`~torchrl_crowd.hooks.PILagrangian`, then re-weight without a second GAE pass.
        """
        if not (lagrange_lambda >= 0.0) or math.isinf(lagrange_lambda):
            raise ValueError(f"lagrange_lambda must be finite and >= 0, got {lagrange_lambda}.")
        adv_main = batch.get(self.keys["advantage_main"], None)
        adv_aux = batch.get(self.keys["advantage_aux"], None)
        if adv_main is None or adv_aux is None:
            raise KeyError("combine_advantages: per-head advantages missing; call compute_advantages(batch) first.")
        batch.set(self.keys["advantage"], lagrange_lambda * adv_main + adv_aux)
        return batch

    def _critic_condition(self, source: TensorDictBase, target: TensorDictBase) -> None:
        """Copies the condition a conditioned critic reads (``critic.condition_key``) from ``source``."""
        key = getattr(self.critic, "condition_key", None)
        if key is not None:
            value = source.get(key, None)
            if value is None:
                raise KeyError(f"HAPPOLoss: the critic reads {key}, missing from the batch.")
            target.set(key, value)

    def _values(self, tensordict: TensorDictBase, feature: torch.Tensor, mask: torch.Tensor):
        td = TensorDict({}, batch_size=tensordict.batch_size, device=tensordict.device)
        td.set(self.keys["feature"], feature)
        td.set(self.keys["mask"], mask)
        self._critic_condition(tensordict, td)
        td = self.critic(td)
        return td.get(self.keys["value_main"]), td.get(self.keys["value_aux"])

    def _next_done(self, next_td: TensorDictBase, shape: torch.Size) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-agent done and terminated ``[B, T, n, 1]``: group flags OR root flags."""
        flags = []
        for name in ("done", "terminated"):
            flag = torch.zeros(shape, dtype=torch.bool, device=next_td.device)
            group_flag = next_td.get((self.group, name), None)
            root_flag = next_td.get(name, None)
            if group_flag is None and root_flag is None:
                raise KeyError(f"compute_advantages: neither ('next', {self.group!r}, {name!r}) nor ('next', {name!r}).")
            if group_flag is not None:
                flag = flag | group_flag.to(torch.bool).reshape(shape)
            if root_flag is not None:
                flag = flag | root_flag.to(torch.bool).unsqueeze(-2).expand(shape)
            flags.append(flag)
        return flags[0], flags[1]

    def _next_features(self, batch: TensorDictBase, feature: torch.Tensor) -> torch.Tensor:
        """f_β(τ_{t+1}) ``[B, T, n, F]``: shifted features, recomputed where a trajectory ends."""
        next_td = batch.get("next")
        stored = next_td.get(self.keys["feature"], None)
        if self.encoder is None:
            if stored is None:
                raise KeyError(
                    f"compute_advantages: no encoder, so ('next', *{self.keys['feature']}) must be in the batch."
                )
            return stored
        n_envs, steps = batch.batch_size
        next_feature = torch.empty_like(feature)
        next_feature[:, :-1] = feature[:, 1:]
        boundary = torch.zeros(n_envs, steps, dtype=torch.bool, device=feature.device)
        boundary[:, -1] = True
        root_done = next_td.get("done", None)
        if root_done is not None:
            boundary |= root_done.reshape(n_envs, steps).to(torch.bool)
        is_init = batch.get("is_init", None)
        if is_init is not None:
            boundary[:, :-1] |= is_init.reshape(n_envs, steps)[:, 1:].to(torch.bool)
        env_index, time_index = boundary.nonzero(as_tuple=True)
        step_td = next_td[env_index, time_index].clone(False)
        step_td.set("is_init", torch.zeros(env_index.numel(), 1, dtype=torch.bool, device=feature.device))
        with set_recurrent_mode(False):
            next_feature[env_index, time_index] = self.encoder(step_td).get(self.keys["feature"])
        return next_feature

    # ------------------------------------------------------------------ the iteration
    def _agent_view(self, batch: TensorDictBase, agent: int, advantage: torch.Tensor, mask: torch.Tensor) -> TensorDict:
        """Agent ``agent``'s samples as a batch with a group of size 1."""
        group_td = batch.get(self.group)[..., agent : agent + 1].clone(False)
        group_td.set("advantage", advantage[..., agent : agent + 1, :])
        group_td.set("mask", mask[..., agent : agent + 1, :])
        view = TensorDict({self.group: group_td}, batch_size=batch.batch_size, device=batch.device)
        for key in ("is_init",):
            if key in batch.keys():
                view.set(key, batch.get(key))
        return view

    def _chunk(self, batch: TensorDictBase) -> TensorDictBase:
        """``[B, T]`` → ``[B·T/L, L]`` chunks (L = ``chunk_length``); each starts from its stored state."""
        if self.chunk_length is None:
            return batch
        n_envs, steps = batch.batch_size
        if steps % self.chunk_length:
            raise ValueError(
                f"HAPPOLoss: the batch has T={steps} steps, not a multiple of chunk_length={self.chunk_length}; "
                "collect a multiple of it, or set chunk_length to a divisor of T (or None for whole sequences)."
            )
        return batch.reshape(n_envs * (steps // self.chunk_length), self.chunk_length)

    def _minibatches(
        self, td: TensorDictBase, num_minibatches: int, generator: torch.Generator | None, by_env: bool
    ) -> Iterator[TensorDictBase]:
        # recurrent encoders need sequences: split over rows (envs or chunks); else over samples
        flat = td if by_env else td.reshape(-1)
        size = flat.batch_size[0]
        if size < num_minibatches:
            unit = "sequences" if by_env else "samples"
            raise ValueError(f"HAPPOLoss: {size} {unit} cannot be split into {num_minibatches} minibatches.")
        order = torch.randperm(size, generator=generator).to(flat.device)
        for chunk in order.chunk(num_minibatches):
            yield flat[chunk]

    def _step(self, loss: torch.Tensor, optimizer: torch.optim.Optimizer,
              terms: dict[str, torch.Tensor] | None = None, what: str = "actor") -> float:
        """Backward and optimizer step of ``loss`` (the sum of ``terms``); returns the gradient norm.

        Raises:
            TrainingDiverged: a term of the loss, or the gradient, is NaN or infinite. Nothing has been
                stepped then, so the parameters are still those of the last finite update.
        """
        terms = terms or {"loss": loss}
        if not bool(torch.isfinite(loss.detach())):
            bad = [f"{name}={float(value.detach()):g}" for name, value in terms.items()
                   if not bool(torch.isfinite(value.detach()))] or [f"loss={float(loss.detach()):g}"]
            raise TrainingDiverged(f"the {what} loss is not finite ({', '.join(bad)})")
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        params = [p for group in optimizer.param_groups for p in group["params"] if p.grad is not None]
        norm = 0.0
        if params:
            if self.max_grad_norm is not None:
                norm = float(torch.nn.utils.clip_grad_norm_(params, self.max_grad_norm))
                total = norm
            else:
                total = float(torch.nn.utils.get_total_norm([p.grad for p in params]))
            if not math.isfinite(total):
                raise TrainingDiverged(f"the gradient of the {what} loss is not finite (grad_norm_{what}={total:g}; "
                                       f"terms {', '.join(f'{k}={float(v.detach()):g}' for k, v in terms.items())})")
        optimizer.step()
        return norm

    def prepool(self, batch: TensorDictBase) -> TensorDictBase:
        """A shallow copy of ``batch`` whose scans are min-pooled once by f_β's ScanEncoder.

        The pooled scans go to the encoder's ``pooled_scan_key`` (the raw ones are dropped from the
        copy), so every pass of an iteration (epochs, factors, critic features) skips the pooling
        and shuffles 9× less scan data; the embedding is unchanged. Returns ``batch`` itself when
        the encoder does not pool.
        """
        scan_encoder = getattr(self.encoder, "scan_encoder", None)
        scan_key = getattr(self.encoder, "scan_key", None)
        pooled_key = getattr(self.encoder, "pooled_scan_key", None)
        if scan_encoder is None or pooled_key is None or not getattr(scan_encoder, "pools", False):
            return batch
        scan = batch.get(scan_key, None)
        if scan is None:
            return batch
        work = batch.exclude(scan_key)
        with torch.no_grad():
            work.set(pooled_key, scan_encoder.pool(scan))
        return work

    def anchor_to_proximal(self, view: TensorDictBase, proximal_log_prob: torch.Tensor | None = None,
                           actor: TensorDictModuleBase | None = None) -> dict[str, float]:
        """Centre the clip of ``view`` on the proximal policy (``clip_anchor="proximal"``), in place.

        Args:
            view: agent-steps ``[..., n]`` with the behaviour ``(G, "action_log_prob")``.
            proximal_log_prob: the log-probabilities of the same actions under the policy at the
                start of the update (no gradient), any shape with as many elements; ``None``:
                computed now with ``actor`` (default: the shared one).

        Writes ``(G, "action_log_prob")`` := ``proximal_log_prob`` and ``(G, "behaviour_weight")``
        := ``min(exp(proximal − behaviour), max_behaviour_weight)`` (1 on padding agent-steps).
        Returns the weight's mean and maximum over the live agent-steps and the share truncated.
        """
        behaviour = view.get(self.keys["log_prob"])
        if proximal_log_prob is None:
            proximal_log_prob = self._log_prob(view, self.actors[0] if actor is None else actor)
        proximal = proximal_log_prob.detach().reshape(behaviour.shape)
        live = agent_mask(view, self.group).reshape(behaviour.shape)
        weight = torch.where(live, (proximal - behaviour).exp(), torch.ones_like(behaviour))
        truncated = torch.zeros_like(live)
        if self.max_behaviour_weight is not None:
            truncated = live & (weight > self.max_behaviour_weight)
            weight = weight.clamp(max=self.max_behaviour_weight)
        view.set(self.keys["log_prob"], proximal)
        view.set(self.keys["behaviour_weight"], weight)
        n_live = live.sum().clamp_min(1)
        return {"behaviour_weight_mean": float(weight[live].sum() / n_live),
                "behaviour_weight_max": float(weight[live].max()) if bool(live.any()) else 1.0,
                "behaviour_weight_truncated": float(truncated.sum() / n_live)}

    @torch.no_grad()
    def _log_prob(self, view: TensorDictBase, actor: TensorDictModuleBase) -> torch.Tensor:
        return self._dist(view, self.features(view), actor).log_prob(view.get(self.keys["action"]))

    def update(
        self,
        batch: TensorDictBase,
        actor_optimizer: torch.optim.Optimizer,
        critic_optimizer: torch.optim.Optimizer,
        ppo_epochs: int = 5,
        num_minibatches: int = 1,
        generator: torch.Generator | None = None,
    ) -> dict[str, float]:
        """One HAPPO iteration on a batch that went through :meth:`compute_advantages`.

        Args:
            batch: ``[B, T]`` collected batch with advantages.
            actor_optimizer: holds :meth:`actor_parameters`.
            critic_optimizer: holds :meth:`critic_parameters`.
            ppo_epochs: passes over each agent's data (and the critic's).
            num_minibatches: minibatches per pass (split over sequence chunks for a recurrent
                encoder, over samples otherwise).
            generator: RNG for the permutation and the minibatch shuffles.

        Returns:
            mean training statistics as floats (losses, entropy, clip fractions, KL, factor
            range, discriminator loss/accuracy when attached).
        """
        if batch.ndim != 2:
            raise ValueError(f"HAPPOLoss.update needs a [B, T] batch, got batch_size {tuple(batch.batch_size)}.")
        if ppo_epochs < 1 or num_minibatches < 1:
            raise ValueError(f"HAPPOLoss.update: ppo_epochs ({ppo_epochs}) and num_minibatches ({num_minibatches}) must be >= 1.")
        advantage = batch.get(self.keys["advantage"], None)
        if advantage is None:
            raise KeyError(f"HAPPOLoss.update: {self.keys['advantage']} missing; call compute_advantages(batch) first.")
        n_agents = batch.get(self.group).batch_size[-1]
        if not self.shared_actor and len(self.actors) != n_agents:
            raise ValueError(f"HAPPOLoss: {len(self.actors)} actors for {n_agents} agents; give one per agent.")
        batch = self.prepool(batch)
        by_env = self._recurrent()
        full_mask = agent_mask(batch, self.group)
        actor_batch = self._chunk(batch) if by_env else batch
        advantage = actor_batch.get(self.keys["advantage"])
        mask = agent_mask(actor_batch, self.group)
        if self.normalize_advantage:
            live = mask.expand_as(advantage)
            values = advantage[live]
            if values.numel() > 1:
                advantage = (advantage - values.mean()) / (values.std() + 1e-8)
        advantage = advantage * mask.to(advantage.dtype)
        permutation = torch.randperm(n_agents, generator=generator).tolist()
        self.last_permutation = permutation
        proximal = None
        if self.clip_anchor == "proximal":  # every agent's log-probs under the policy before any update of this call
            with record_function("happo.proximal_log_prob"):
                proximal = [self._log_prob(self._agent_view(actor_batch, agent, advantage, mask), self._actor(agent))
                            for agent in range(n_agents)]
        factor = torch.ones(*actor_batch.batch_size, 1, 1, dtype=advantage.dtype, device=advantage.device)
        stats: dict[str, list[float]] = {}

        def record(name: str, value) -> None:
            stats.setdefault(name, []).append(float(value))

        # an agent's "before" policy is the behaviour policy unless an earlier update of this
        # iteration changed parameters it shares (the shared actor or f_β)
        for position, agent in enumerate(permutation):
            actor = self._actor(agent)
            view = self._agent_view(actor_batch, agent, advantage * factor, mask)
            if proximal is not None:
                for name, value in self.anchor_to_proximal(view, proximal[agent]).items():
                    record(name, value)
            if position < n_agents - 1:
                shared_changed = position > 0 and (self.shared_actor or self.encoder is not None)
                with record_function("happo.log_prob"):
                    before = self._log_prob(view, actor) if shared_changed else view.get(self.keys["log_prob"])
            for _ in range(ppo_epochs):
                for minibatch in self._minibatches(view, num_minibatches, generator, by_env):
                    with record_function("happo.actor_forward"):
                        out, feature = self.actor_loss(minibatch, actor)
                        loss = out["loss_objective"] + out["loss_entropy"]
                        terms = {"loss_objective": out["loss_objective"], "loss_entropy": out["loss_entropy"]}
                        if self.discriminator_loss is not None:
                            disc = self.discriminator_loss.from_batch(minibatch, feature)
                            loss = loss + disc["loss_discriminator"]
                            terms["loss_discriminator"] = disc["loss_discriminator"]
                            record("loss_discriminator", disc["loss_discriminator"].detach())
                            record("discriminator_accuracy", disc["accuracy"])
                    with record_function("happo.actor_backward_step"):
                        record("grad_norm_actor", self._step(loss, actor_optimizer, terms, "actor"))
                    for key in ("loss_objective", "loss_entropy", "entropy", "clip_fraction", "kl_approx"):
                        record(key, out[key].detach())
            if position < n_agents - 1:
                with record_function("happo.log_prob"):
                    after = self._log_prob(view, actor)
                ratio = torch.exp(after - before.reshape(after.shape)).unsqueeze(-1)
                ratio = torch.where(view.get((self.group, "mask")), ratio, torch.ones_like(ratio))
                factor = factor * ratio
        record("factor_min", factor.min())
        record("factor_max", factor.max())

        # critic: post-update features, detached (eq. 7–8 train the value weights only)
        with torch.no_grad(), record_function("happo.critic_features"):
            feature = self.features(batch)
        group_batch = batch.get(self.group).batch_size
        critic_group = TensorDict({"feature": feature, "mask": full_mask}, batch_size=group_batch, device=batch.device)
        for name in ("target_main", "target_aux", "value_main", "value_aux"):
            value = batch.get(self.keys[name], None)
            if value is not None:
                critic_group.set(self.keys[name][-1], value)
        critic_td = TensorDict({self.group: critic_group}, batch_size=batch.batch_size, device=batch.device)
        self._critic_condition(batch, critic_td)
        critic_td = critic_td.reshape(-1)
        for _ in range(ppo_epochs):
            for minibatch in self._minibatches(critic_td, num_minibatches, generator, by_env=False):
                with record_function("happo.critic_update"):
                    out = self.critic_loss(minibatch, minibatch.get(self.keys["feature"]))
                    record("grad_norm_critic", self._step(
                        out["loss_critic"], critic_optimizer,
                        {k: out[k] for k in ("loss_critic_main", "loss_critic_aux") if k in out.keys()}, "critic"))
                for key in ("loss_critic", "loss_critic_main", "loss_critic_aux", "value_clip_fraction"):
                    if key in out.keys():
                        record(key, out[key].detach())
        return {name: sum(values) / len(values) for name, values in stats.items()}


def _unique_parameters(modules: Sequence[nn.Module]) -> list[nn.Parameter]:
    seen: set[int] = set()
    params = []
    for module in modules:
        for p in module.parameters():
            if id(p) not in seen:
                seen.add(id(p))
                params.append(p)
    return params
