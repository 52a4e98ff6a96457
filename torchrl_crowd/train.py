"""``torchrl-crowd train RECIPE [key=value ...] [--out DIR] [--resume]``: the diversity-aware crowd recipe.

The whole training loop is :func:`train`, readable top to bottom (torchtune's linear recipes,
CleanRL's "everything visible"):

1. build the env (``CrowdEnv`` + ``InitTracker`` + ``LatentCode`` + ``ScanStack`` + GRU primer) and the
   networks (f_β, latent actor, centralised critic, discriminator) from the recipe;
2. each iteration: collect ``[num_envs, rollout_steps]`` transitions with the current policy;
   recompute r_aux with the current discriminator (eq. 4–5); GAE per head; update λ with the PI
   controller on ``α·V* − V_main`` (eq. 9), V* from the stage-1 critic on the same states or a given
   number; ``A = λ·A_main + A_aux``; one HAPPO update (eq. 6–8, L_ce included);
3. log (CSV, wandb offline, TensorBoard), checkpoint, and finally write ``summary.json``.

Collection is a plain loop over ``env.step_and_maybe_reset`` (what ``env.rollout(...,
break_when_any_done=False)`` does inside) rather than a ``torchrl.collectors.Collector``: it keeps the
carried TensorDict in our hands, which makes ``--resume`` exact, and measured on 2 CPU cores it is
as fast or faster (see ``docs/training.md``). ``collector.kind=collector`` selects the TorchRL
collector instead; ``collector.kind=multi_sync`` / ``ray`` split the envs over ``collector.num_workers``
processes or Ray actors (:mod:`torchrl_crowd.collectors`, ``docs/scaling.md``).

A run directory holds ``recipe.yaml`` (resolved), ``metrics.csv``, ``checkpoints/`` and
``summary.json``. ``--resume`` restores every state (networks, optimizers, PI controller, the
simulator's state and generator, the latent-code generator, the carried TensorDict, the update
generator, global RNGs), so iteration ``k + 1`` after a resume equals iteration ``k + 1`` of an
uninterrupted run.
"""
from __future__ import annotations

import json
import math
import os
import signal
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import torch
from tensordict import TensorDict, TensorDictBase
from torch.profiler import record_function
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_crowd.hooks import Checkpointer, CheckpointError, PILagrangian, restore_rng_state
from torchrl_crowd.logging import LoggerError, RunLogger
from torchrl_crowd.modules import agent_mask
from torchrl_crowd.objectives import DiscriminatorLoss, HAPPOLoss
from torchrl_crowd.recipes import (
    Recipe,
    RecipeError,
    fill_placeholders,
    build_env,
    build_networks,
    load_recipe_dict,
    resolve_stage1_checkpoint,
)
from torchrl_crowd.transforms import DiscriminatorReward
from torchrl_crowd.collectors import DISTRIBUTED_KINDS, WorkerCollection, make_worker_collection

__all__ = ["train", "collect", "episode_statistics", "episode_start_steps", "StageOneCritic", "Learner",
           "LEARNERS", "build_crowd_learner", "build_robot_learner", "collect_phase", "reward_phase",
           "advantage_phase", "constraint_phase", "update_phase", "iteration_metrics", "checkpoint_state",
           "StopSignals", "RunLock"]

G = "humans"
ROBOT = "robot"
#: Recipe sections that may change when a run is resumed (budgets and bookkeeping, not the method).
RESUMABLE_CHANGES = ("run.max_iterations", "run.target_success", "collector.total_frames", "logging.", "checkpoint.",
                     "collector.num_workers", "collector.worker_threads", "collector.ray.")


# ----------------------------------------------------------------------------- collection
@torch.no_grad()
def collect(env, policy, carry: TensorDictBase, steps: int) -> tuple[TensorDictBase, TensorDictBase]:
    """Run ``policy`` for ``steps`` env steps from ``carry``; finished envs reset on the fly.

    Args:
        env: a batched TorchRL env with ``batch_size [B]``.
        policy: TensorDict policy (sampling: called under ``ExplorationType.RANDOM``).
        carry: the env's current TensorDict (from ``env.reset()`` or the previous call).

    Returns:
        ``(batch [B, steps], carry)``: the transitions (with ``"next"``) and the TensorDict to
        continue from.
    """
    frames = []
    with set_exploration_type(ExplorationType.RANDOM):
        for _ in range(steps):
            with record_function("collect.policy"):
                carry = policy(carry)
            with record_function("collect.env_step"):
                transition, carry = env.step_and_maybe_reset(carry)
            frames.append(transition)
    return torch.stack(frames, dim=1), carry


def episode_statistics(batch: TensorDictBase, running_return: torch.Tensor,
                       group: str = "humans") -> tuple[dict[str, float], torch.Tensor]:
    """Count the agent episodes of ``group`` that ended in ``batch`` and how.

    A human's episode ends at the step where its ``done`` flag rises. It is a success when it
    reached its goal without colliding at that step (the env's ``("humans", "info",
    "reached_goal" / "collided")`` events), otherwise a collision or a timeout.

    Args:
        batch: ``[B, T]`` transitions.
        running_return: ``[B, n, 1]`` r_main accumulated since each human's episode started
            (carried across iterations).

    Returns:
        ``(counts, running_return)``: floats ``finished``, ``success``, ``collision``, ``timeout``,
        ``return_sum`` (sum of the finished episodes' returns) and the updated running return.
    """
    done = batch.get((group, "done"))
    next_done = batch.get(("next", group, "done"))
    ended = next_done & ~done  # [B, T, n, 1]
    reached = batch.get(("next", group, "info", "reached_goal"))
    collided = batch.get(("next", group, "info", "collided"))
    reward = batch.get(("next", group, "reward"))
    counts = {"finished": 0.0, "success": 0.0, "collision": 0.0, "timeout": 0.0, "return_sum": 0.0}
    counts["finished"] = float(ended.sum())
    counts["success"] = float((ended & reached & ~collided).sum())
    counts["collision"] = float((ended & collided).sum())
    counts["timeout"] = counts["finished"] - counts["success"] - counts["collision"]
    # A time loop over T small [B, n, 1] tensors: returns need the order of resets within a batch.
    is_init = batch.get("is_init").unsqueeze(-1)  # [B, T, 1, 1]: a new episode starts at this step
    return_sum = 0.0
    for t in range(batch.shape[1]):
        running_return = torch.where(is_init[:, t], torch.zeros_like(running_return), running_return)
        running_return = running_return + torch.where(done[:, t], torch.zeros_like(reward[:, t]), reward[:, t])
        return_sum += float(running_return[ended[:, t]].sum())
    counts["return_sum"] = return_sum
    return counts, running_return


def chunk_sequences(batch: TensorDictBase, length: int | None) -> TensorDictBase:
    """Cut a ``[B, T]`` batch into ``[B·T/length, length]`` sequences for the recurrent update.

    Each chunk starts from the GRU state the policy had at collection (``(G, "rnn_hidden")`` is
    stored at every step), so the update back-propagates through ``length`` steps instead of ``T``
    (truncated BPTT, HARL's ``data_chunk_length``). The GRU's sequential depth shrinks by
    ``T / length`` while the rows it processes in parallel grow by the same factor — on a CPU the
    recurrence is latency-bound, so this is most of the update's speed. Advantages must be computed
    on the uncut batch first (GAE runs along the whole rollout).
    """
    if length is None or length == batch.shape[1]:
        return batch
    envs, steps = batch.shape
    return batch.reshape(envs * (steps // length), length)


# ----------------------------------------------------------------------------- V* (eq. 9)
class StageOneCritic:
    """V^{main, π*} of eq. (9): the stage-1 (``optimal.yaml``) encoder and critic on the current states.

    The stage-1 f_β is recurrent, so it runs over each collected batch in sequence mode; its
    hidden state at the end of one batch is the state entering the next (``self.hidden``), which
    keeps V* exact across iterations (and it is saved in checkpoints).

    With ``lagrangian.constraint_states=episode_return`` no critic enters the constraint: the
    checkpoint is then only checked and read for J* (``critic=False``), and no network is built.

    Args:
        checkpoint: path of the stage-1 checkpoint.
        recipe: the current recipe (the scan / crowd settings must match stage 1's).
        device: device of the networks.
        critic: build the stage-1 encoder and critic (``False``: ``networks`` is ``None`` and only
            ``episode_return`` is read, by :func:`stage1_episode_return`).

    Raises:
        RecipeError: the stage-1 run used another crowd size, scan, stacking or reward cost.
    """

    def __init__(self, checkpoint: Path, recipe: Recipe, device: torch.device, critic: bool = True):
        state = Checkpointer.load(checkpoint, map_location=device)
        stage1 = load_recipe_dict(state["recipe"], source=str(checkpoint))
        for key in ("env.scenario", "env.n_humans", "env.n_rays", "env.max_range", "model.n_stack"):
            if stage1.get(key) != recipe.get(key):
                raise RecipeError(
                    f"lagrangian.stage1_checkpoint: {checkpoint} was trained with {key}={stage1.get(key)!r}, "
                    f"this recipe has {key}={recipe.get(key)!r}; its critic cannot value these states. "
                    f"Fix: train optimal.yaml with {key}={recipe.get(key)!r} first, or set lagrangian.v_star=NUMBER."
                )
        for key in ("env.human_time_penalty", "env.human_turn_penalty", "env.human_detour_penalty"):
            if stage1.get(key) != recipe.get(key):
                raise RecipeError(
                    f"lagrangian.stage1_checkpoint: {checkpoint} was trained with {key}={stage1.get(key)!r}, "
                    f"this recipe has {key}={recipe.get(key)!r}; its critic values another reward than the one "
                    f"this run's constraint compares with. Fix: train optimal.yaml with {key}={recipe.get(key)!r} "
                    f"first, or set lagrangian.v_star=NUMBER."
                )
        self.networks = None
        if critic:
            self.networks = build_networks(stage1, device=device)
            self.networks.load_state_dict(state["model"])
            self.networks.requires_grad_(False)
        self.path = Path(checkpoint)
        self.hidden: torch.Tensor | None = None  # [B, n, 1, H] entering the next batch
        # J* of lagrangian.constraint_states=episode_return
        self.episode_return: float | None = None if critic else _stage1_window_return(state, self.path)

    def _require_critic(self) -> None:
        if self.networks is None:
            raise RuntimeError(f"StageOneCritic({self.path}) was built with critic=False: it holds J*, not V*.")

    @torch.no_grad()
    def values(self, batch: TensorDictBase) -> torch.Tensor:
        """V_main of the stage-1 critic ``[B, T, n, 1]`` on the batch's observations."""
        from torchrl.modules import set_recurrent_mode

        self._require_critic()
        encoder = self.networks.encoder
        group = batch.get(G)
        td = _observations(batch, batch.get("is_init"))
        if self.hidden is not None:
            B, T, n = group.batch_size
            td.set((G, "rnn_hidden"), self.hidden.unsqueeze(1).expand(B, T, n, 1, encoder.hidden_size))
        with set_recurrent_mode(True):
            td = encoder(td)
        feature = td.get((G, "feature"))
        self.hidden = feature[:, -1].unsqueeze(-2).clone()
        td.set((G, "mask"), agent_mask(batch, G))
        return self.networks.critic(td).get((G, "state_value_main"))

    @torch.no_grad()
    def start_values(self, batch: TensorDictBase, start: torch.Tensor) -> torch.Tensor:
        """V_main of the stage-1 critic at the env-steps where an episode starts.

        At an episode start the GRU state is zero, so one non-recurrent encoder step per selected
        env-step gives the exact feature: no pass over the whole batch.

        Args:
            batch: collected ``[B, T]`` batch.
            start: bool ``[B, T]``, the env-steps to value (``is_init``).

        Returns:
            ``[K, n, 1]`` for the ``K = start.sum()`` selected env-steps, in ``start.nonzero()`` order.
        """
        from torchrl.modules import set_recurrent_mode

        self._require_critic()
        selected = batch[start]
        td = _observations(selected, torch.ones(*selected.batch_size, 1, dtype=torch.bool, device=start.device))
        with set_recurrent_mode(False):
            td = self.networks.encoder(td)
        td.set((G, "mask"), agent_mask(selected, G))
        return self.networks.critic(td).get((G, "state_value_main"))


def stage1_episode_return(checkpoint: Path) -> float:
    """J*: the mean r_main return of the episodes in the stage-1 run's success window at ``checkpoint``.

    Raises:
        RecipeError: the checkpoint holds no finished episodes to average.
    """
    return _stage1_window_return(Checkpointer.load(checkpoint, map_location="cpu"), checkpoint)


def _stage1_window_return(saved: dict, checkpoint: Path) -> float:
    """J* of a loaded stage-1 checkpoint ``saved`` (read from ``checkpoint``, named in the error)."""
    value = _window_return(saved.get("window") or [])
    if not math.isfinite(value):
        raise RecipeError(
            f"lagrangian.constraint_states=episode_return: the stage-1 checkpoint {checkpoint} holds no finished "
            "episodes to measure J* on. Fix: give lagrangian.v_star=NUMBER or use a later stage-1 checkpoint."
        )
    return value


def _observations(batch: TensorDictBase, is_init: torch.Tensor) -> TensorDict:
    """A fresh TensorDict with only the humans' observations and ``is_init`` (no recurrent state)."""
    group = batch.get(G)
    return TensorDict(
        {G: TensorDict({"observation": group.get("observation")}, batch_size=group.batch_size), "is_init": is_init},
        batch_size=batch.batch_size,
    )


def episode_start_steps(batch: TensorDictBase) -> torch.Tensor:
    """Bool ``[B, T]``: the env-steps where every human of the env begins an episode (``is_init``)."""
    is_init = batch.get("is_init", None)
    if is_init is None:
        raise KeyError("lagrangian.constraint_states=episode_start needs 'is_init' in the batch (an InitTracker).")
    return is_init.reshape(batch.batch_size).to(torch.bool)


# ----------------------------------------------------------------------------- the no-CTDE ablation
def independent_ppo_update(loss: HAPPOLoss, batch: TensorDictBase, actor_optimizer, critic_optimizer,
                           ppo_epochs: int, num_minibatches: int, generator: torch.Generator,
                           max_grad_norm: float) -> dict[str, float]:
    """Independent PPO (the single-agent diagram): every human updated at once with ``M = 1``.

    Same losses as :class:`HAPPOLoss` (its ``actor_loss`` / ``critic_loss``), without the
    sequential agent permutation and its factor M. Minibatches split over environments so the
    recurrent f_β sees whole sequences.
    """
    mask = agent_mask(batch, G)
    advantage = batch.get((G, "advantage"))
    live = advantage[mask.expand_as(advantage)]
    if live.numel() > 1:  # the same standardisation as HAPPOLoss.update
        advantage = (advantage - live.mean()) / (live.std() + 1e-8)
    batch = batch.clone(False)
    batch.set((G, "advantage"), advantage * mask.to(advantage.dtype))
    stats: dict[str, list[float]] = {}
    if loss.clip_anchor == "proximal":  # the clip around the policy before this update (HAPPOLoss's clip_anchor)
        for name, value in loss.anchor_to_proximal(batch).items():
            stats[name] = [value]

    def step(value: torch.Tensor, optimizer) -> float:
        optimizer.zero_grad(set_to_none=True)
        value.backward()
        params = [p for group in optimizer.param_groups for p in group["params"] if p.grad is not None]
        norm = float(torch.nn.utils.clip_grad_norm_(params, max_grad_norm))
        optimizer.step()
        return norm

    for _ in range(ppo_epochs):
        order = torch.randperm(batch.shape[0], generator=generator)
        for chunk in order.chunk(num_minibatches):
            minibatch = batch[chunk]
            out, feature = loss.actor_loss(minibatch)
            total = out["loss_objective"] + out["loss_entropy"]
            if loss.discriminator_loss is not None:
                code = minibatch.get(loss.discriminator_loss.latent_index_key)
                disc = loss.discriminator_loss.from_features(feature, code, agent_mask(minibatch, G))
                total = total + disc["loss_discriminator"]
                stats.setdefault("loss_discriminator", []).append(float(disc["loss_discriminator"].detach()))
                stats.setdefault("discriminator_accuracy", []).append(float(disc["accuracy"]))
            stats.setdefault("grad_norm_actor", []).append(step(total, actor_optimizer))
            critic_out = loss.critic_loss(minibatch, feature.detach())
            stats.setdefault("grad_norm_critic", []).append(step(critic_out["loss_critic"], critic_optimizer))
            for key in ("loss_objective", "loss_entropy", "entropy", "clip_fraction", "kl_approx"):
                stats.setdefault(key, []).append(float(out[key].detach()))
            for key in ("loss_critic", "loss_critic_main", "loss_critic_aux"):
                stats.setdefault(key, []).append(float(critic_out[key].detach()))
    return {name: sum(values) / len(values) for name, values in stats.items()}


# ----------------------------------------------------------------------------- simulator state
def simulator_state(env) -> dict[str, Any]:
    """Every tensor and generator state of the base ``CrowdEnv`` (positions, goals, timers, RNG …)."""
    state: dict[str, Any] = {}
    for name, value in vars(env.base_env).items():
        if isinstance(value, torch.Tensor):
            state[name] = value.clone()
        elif isinstance(value, torch.Generator):
            state[name] = value.get_state()
        elif isinstance(value, dict) and value and all(isinstance(v, torch.Tensor) for v in value.values()):
            state[name] = {k: v.clone() for k, v in value.items()}
    return state


def load_simulator_state(env, state: dict[str, Any]) -> None:
    """Inverse of :func:`simulator_state`."""
    base = env.base_env
    for name, value in state.items():
        current = getattr(base, name)
        if isinstance(current, torch.Generator):
            current.set_state(value)
        else:
            setattr(base, name, value)


# ----------------------------------------------------------------------------- who learns
@dataclass
class Learner:
    """What differs between training the crowd and training a robot; the loop is the same.

    Attributes:
        group: the learning group (``"humans"`` or ``"robot"``).
        networks: every trainable module (one ``state_dict``), with a ``policy`` for collection.
        env: the training env (batch ``[B]``).
        loss: :class:`HAPPOLoss` over ``group`` (one agent: clipped PPO).
        actor_optimizer, critic_optimizer: the two optimizers.
        n_agents: learning agents per env.
        discriminator_reward: r_aux of eq. (4-5), recomputed per batch (crowd with codes only).
        lagrangian: the PI controller of eq. (9) (``lagrangian.mode=pi`` only).
        stage1: the stage-1 critic giving V* (PI without a given ``v_star``).
        latent_generator: generator of the latent draws (crowd with codes only).
        crowd_driver: the transform moving the humans around a learning robot.
    """

    group: str
    networks: torch.nn.Module
    env: Any
    loss: HAPPOLoss
    actor_optimizer: torch.optim.Optimizer
    critic_optimizer: torch.optim.Optimizer
    n_agents: int
    discriminator_reward: DiscriminatorReward | None = None
    lagrangian: PILagrangian | None = None
    stage1: StageOneCritic | None = None
    latent_generator: torch.Generator | None = None
    crowd_driver: Any = None

    @property
    def n_codes(self) -> int:
        return int(getattr(self.networks, "n_codes", 0))


def _happo_loss(recipe: Recipe, networks, group: str, discriminator_loss=None) -> HAPPOLoss:
    cfg = recipe.loss
    return HAPPOLoss(
        networks.actor, networks.critic, clip_epsilon=cfg.clip_epsilon, entropy_coef=cfg.entropy_coef,
        value_clip=cfg.value_clip, huber_delta=cfg.huber_delta, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda,
        group=group, shared_actor=True, encoder=networks.encoder, discriminator_loss=discriminator_loss,
        max_grad_norm=recipe.optim.max_grad_norm, chunk_length=recipe.optim.sequence_length,
        clip_anchor=resolved_clip_anchor(recipe), max_behaviour_weight=cfg.max_behaviour_weight,
    )


def resolved_clip_anchor(recipe: Recipe) -> str:
    """``loss.clip_anchor`` with ``auto`` resolved: ``proximal`` when ``collector.overlap`` lags the batches by one
    update, ``behaviour`` otherwise (where both give the same update and ``behaviour`` skips a forward pass)."""
    anchor = recipe.loss.clip_anchor
    if anchor == "auto":
        return "proximal" if recipe.collector.overlap else "behaviour"
    return anchor


def build_crowd_learner(recipe: Recipe, device: torch.device, seed: int) -> Learner:
    """The diversity-aware crowd: HAPPO over ``"humans"`` with r_aux, the discriminator and the PI λ."""
    n_codes, mode = recipe.latent.n_codes, recipe.lagrangian.mode
    # V* source first: a missing stage-1 run fails before anything expensive.
    stage1_path = resolve_stage1_checkpoint(recipe)
    critic = recipe.lagrangian.constraint_states != "episode_return"  # measured returns need no stage-1 critic
    stage1 = StageOneCritic(stage1_path, recipe, device, critic=critic) if stage1_path is not None else None
    networks = build_networks(recipe, device=device)
    latent_generator = torch.Generator(device=device).manual_seed(seed + 1)
    env = build_env(recipe, networks, seed=seed, latent_generator=latent_generator, device=device, training=True)
    discriminator_loss = DiscriminatorLoss(networks.discriminator, group=G) if n_codes else None
    loss = _happo_loss(recipe, networks, G, discriminator_loss)
    # f_β is trained by the actor loss and L_ce (eq. 6): one optimizer, the discriminator with its own rate.
    discriminator_params = list(networks.discriminator.parameters()) if n_codes else []
    disc_ids = {id(p) for p in discriminator_params}
    actor_groups = [{"params": [p for p in loss.actor_parameters() if id(p) not in disc_ids], "lr": recipe.optim.actor_lr}]
    if discriminator_params:
        actor_groups.append({"params": discriminator_params, "lr": recipe.optim.discriminator_lr})
    lag = recipe.lagrangian
    return Learner(
        group=G, networks=networks, env=env, loss=loss, n_agents=recipe.env.n_humans,
        actor_optimizer=torch.optim.Adam(actor_groups),
        critic_optimizer=torch.optim.Adam(loss.critic_parameters(), lr=recipe.optim.critic_lr),
        discriminator_reward=DiscriminatorReward(networks.discriminator, n_codes, group=G) if n_codes else None,
        lagrangian=PILagrangian(lag.kp, lag.ki, lag.alpha, lag.lambda_max, lag.lambda_init) if mode == "pi" else None,
        stage1=stage1, latent_generator=latent_generator,
    )


def build_robot_learner(recipe: Recipe, device: torch.device, seed: int) -> Learner:
    """A robot among any crowd: PPO (HAPPO with one agent) over ``"robot"``, the humans moved by ``crowd.name``."""
    from torchrl_crowd.recipes import build_robot_env
    from torchrl_crowd.robots import RobotNetworks, initialize_from

    networks = RobotNetworks.from_recipe(recipe, device=device)
    if recipe.robot.init_from is not None:
        try:
            initialize_from(networks, recipe.robot.init_from, device)
        except (FileNotFoundError, ValueError) as error:
            raise RecipeError(f"robot.init_from: {error}") from None
    env = build_robot_env(recipe, seed=seed, device=device, training=True)
    loss = _happo_loss(recipe, networks, ROBOT)
    return Learner(
        group=ROBOT, networks=networks, env=env, loss=loss, n_agents=1,
        actor_optimizer=torch.optim.Adam(loss.actor_parameters(), lr=recipe.optim.actor_lr),
        critic_optimizer=torch.optim.Adam(loss.critic_parameters(), lr=recipe.optim.critic_lr),
        crowd_driver=env.transform[0],
    )


#: run.learner -> the function that builds its Learner
LEARNERS = {"humans": build_crowd_learner, "robot": build_robot_learner}


# ----------------------------------------------------------------------------- the loop's state
@dataclass
class LoopState:
    """Everything the loop carries from one iteration to the next (all of it is checkpointed)."""

    carry: TensorDictBase | None
    running_return: torch.Tensor
    window: deque
    update_generator: torch.Generator
    lagrange_lambda: float
    iteration: int = 0
    frames: int = 0
    wall_time: float = 0.0
    best: dict = field(default_factory=dict)


@dataclass
class ConstraintReading:
    """What the constraint phase measured: V_main and V* on the states the PI error averages over."""

    v_main: torch.Tensor
    mask: torch.Tensor
    v_star: Any = None


# ----------------------------------------------------------------------------- the phases
def collect_phase(learner: Learner, state: LoopState, steps: int, collector_iter=None) -> TensorDictBase:
    """``[B, T]`` transitions with the current policy; episode outcomes go into the success window."""
    with record_function("train.collect"):
        if collector_iter is None:
            batch, state.carry = collect(learner.env, learner.networks.policy, state.carry, steps)
        else:
            batch = next(collector_iter)
    counts, state.running_return = episode_statistics(batch, state.running_return, group=learner.group)
    state.window.append(counts)
    return batch


@torch.no_grad()
def reward_phase(learner: Learner, batch: TensorDictBase) -> None:
    """r_aux with the current discriminator, detached (eq. 4-5); nothing to do without codes."""
    if learner.discriminator_reward is not None:
        with record_function("train.reward_aux"):
            learner.discriminator_reward.recompute(batch)


@torch.no_grad()
def advantage_phase(learner: Learner, state: LoopState, batch: TensorDictBase) -> None:
    """GAE per head with the current critic and ``A = λ·A_main + A_aux`` at the current λ."""
    with record_function("train.advantages"):
        learner.loss.compute_advantages(batch, state.lagrange_lambda)


@torch.no_grad()
def constraint_phase(learner: Learner, state: LoopState, batch: TensorDictBase, lag: Recipe) -> ConstraintReading:
    """The PI update of λ on ``α·V* − V_main`` (eq. 9), once per iteration, before the policy update.

    With ``lagrangian.constraint_states=episode_start`` both values are read where episodes begin
    (the constrained-MDP reading of eq. 3: they do not drift with the current policy). λ keeps its
    value when no such state is in the batch, or without a PI controller.
    """
    group = learner.group
    v_main = batch.get((group, "state_value_main"))
    reading = ConstraintReading(v_main, agent_mask(batch, group))
    if learner.lagrangian is None:
        return reading
    if lag.constraint_states == "episode_return":
        # the measured returns of the window's episodes against stage 1's: both sides are observed, no critic
        measured = _window_return(state.window)
        if not math.isfinite(measured):
            return reading
        reading = ConstraintReading(torch.tensor(measured), torch.tensor(True))
        reading.v_star = lag.v_star if lag.v_star is not None else learner.stage1.episode_return
        state.lagrange_lambda = learner.lagrangian.update(reading.v_main, reading.v_star)
        learner.loss.combine_advantages(batch, state.lagrange_lambda)
        return reading
    starts = None
    if lag.constraint_states == "episode_start":
        starts = episode_start_steps(batch)
        reading = ConstraintReading(v_main[starts], reading.mask[starts])
    if not reading.mask.any():
        return reading
    with record_function("train.stage1_values"):
        if lag.v_star is not None:
            reading.v_star = lag.v_star
        elif starts is not None:
            reading.v_star = learner.stage1.start_values(batch, starts)
        else:
            reading.v_star = learner.stage1.values(batch)
    state.lagrange_lambda = learner.lagrangian.update(reading.v_main, reading.v_star, mask=reading.mask)
    learner.loss.combine_advantages(batch, state.lagrange_lambda)
    return reading


def update_phase(learner: Learner, state: LoopState, batch: TensorDictBase, recipe: Recipe) -> dict[str, float]:
    """One policy and critic update: HAPPO (CTDE; PPO for one agent) or independent PPO (no-CTDE ablation).

    Raises:
        TrainingDiverged: a loss term, a gradient or, after the update, a network parameter is NaN or
            infinite; the message names the term and the iteration. It is raised before the
            iteration's checkpoint, so no checkpoint ever holds non-finite weights.
    """
    from torchrl_crowd.objectives import TrainingDiverged

    optim = recipe.optim
    iteration = state.iteration + 1
    fix = ("Fix: lower optim.actor_lr / optim.critic_lr / optim.discriminator_lr (or optim.max_grad_norm) and "
           "resume from the last checkpoint with --resume, or start again.")
    try:
        with record_function("train.update"):
            if recipe.loss.algorithm == "happo":
                stats = learner.loss.update(batch, learner.actor_optimizer, learner.critic_optimizer,
                                            ppo_epochs=optim.ppo_epochs, num_minibatches=optim.num_minibatches,
                                            generator=state.update_generator)
            else:
                sequences = chunk_sequences(batch, optim.sequence_length)  # as HAPPOLoss(chunk_length=...)
                stats = independent_ppo_update(learner.loss, sequences, learner.actor_optimizer,
                                               learner.critic_optimizer, optim.ppo_epochs, optim.num_minibatches,
                                               state.update_generator, optim.max_grad_norm)
    except TrainingDiverged as err:
        raise TrainingDiverged(f"training diverged at iteration {iteration}: {err}. {fix}") from None
    bad = [f"{k}={v:g}" for k, v in stats.items()
           if (k.startswith("loss_") or k.startswith("grad_norm_")) and not math.isfinite(v)]
    if bad:
        raise TrainingDiverged(f"training diverged at iteration {iteration}: {', '.join(bad)}. {fix}")
    named = list(learner.networks.named_parameters())
    finite = torch.stack([torch.isfinite(param).all() for _, param in named]) if named else None
    if finite is not None and not bool(finite.all()):  # one device sync per iteration
        name = named[int((~finite).nonzero()[0])][0]
        raise TrainingDiverged(f"training diverged at iteration {iteration}: parameter {name} holds NaN or inf "
                               f"after the update. {fix}")
    return stats


def iteration_metrics(learner: Learner, state: LoopState, batch: TensorDictBase, stats: dict[str, float],
                      reading: ConstraintReading, frames_per_batch: int, timings: tuple[float, float, float]) -> dict:
    """The row ``metrics.csv`` gets for this iteration (windowed outcomes, λ, values, speeds, losses)."""
    start, collected, updated = timings
    agent_steps = frames_per_batch * learner.n_agents
    success_rate, finished = _window_rate(state.window, "success")
    mask = agent_mask(batch, learner.group)
    reward_aux = batch.get(("next", learner.group, "reward_aux"), None)
    return {
        "frames": state.frames, "agent_transitions": state.frames * learner.n_agents, "wall_time_s": state.wall_time,
        "success_rate": success_rate, "collision_rate": _window_rate(state.window, "collision")[0],
        "timeout_rate": _window_rate(state.window, "timeout")[0], "episodes_finished": finished,
        "episode_return": _window_return(state.window), "lambda": state.lagrange_lambda,
        "v_main": float(_masked_mean(reading.v_main, reading.mask)) if reading.mask.any() else float("nan"),
        "v_star": float("nan") if reading.v_star is None
        else float(_masked_mean(torch.as_tensor(reading.v_star), reading.mask)),
        "reward_aux": float(_masked_mean(reward_aux, mask)) if learner.n_codes and reward_aux is not None
        else float("nan"),
        "collect_agent_steps_per_s": agent_steps / max(collected - start, 1e-9),
        "update_agent_steps_per_s": agent_steps / max(updated - collected, 1e-9),
        "agent_steps_per_s": agent_steps / max(updated - start, 1e-9),
        **stats,
    }


def checkpoint_state(recipe: Recipe, learner: Learner, state: LoopState, collector=None) -> dict[str, Any]:
    """Every state an exact ``--resume`` needs: networks, optimizers, λ, simulator, generators, carried TensorDict.

    With ``collector.kind=multi_sync`` / ``ray`` the envs live in the workers: ``"carry"`` is ``None`` and
    ``"simulator"`` is the learner's own (unstepped) env; a resumed run's workers start from fresh resets.
    """
    driver = learner.crowd_driver
    distributed = isinstance(collector, WorkerCollection)
    return {
        "recipe": recipe.to_dict(), "model": learner.networks.state_dict(),
        "actor_optimizer": learner.actor_optimizer.state_dict(),
        "critic_optimizer": learner.critic_optimizer.state_dict(),
        "lagrangian": learner.lagrangian.state_dict() if learner.lagrangian is not None else None,
        "stage1_hidden": learner.stage1.hidden if learner.stage1 is not None else None,
        "simulator": simulator_state(learner.env),
        "latent_generator": learner.latent_generator.get_state() if learner.latent_generator is not None else None,
        "crowd_state": driver.crowd_state.clone() if driver is not None and driver.crowd_state is not None else None,
        "update_generator": state.update_generator.get_state(),
        "carry": None if distributed else (state.carry if collector is None else collector._carrier).clone(),
        "running_return": state.running_return.clone(), "window": list(state.window),
        "frames": state.frames, "wall_time_s": state.wall_time, "best": dict(state.best),
    }


def restore_checkpoint(saved: dict[str, Any], learner: Learner, state: LoopState, collector=None) -> None:
    """Inverse of :func:`checkpoint_state` (global RNGs last: building the objects consumed random numbers)."""
    learner.networks.load_state_dict(saved["model"])
    learner.actor_optimizer.load_state_dict(saved["actor_optimizer"])
    learner.critic_optimizer.load_state_dict(saved["critic_optimizer"])
    if learner.lagrangian is not None:
        learner.lagrangian.load_state_dict(saved["lagrangian"])
    if learner.stage1 is not None:
        learner.stage1.hidden = saved["stage1_hidden"]
    load_simulator_state(learner.env, saved["simulator"])
    if learner.latent_generator is not None:
        learner.latent_generator.set_state(saved["latent_generator"])
    if learner.crowd_driver is not None and saved.get("crowd_state") is not None:
        learner.crowd_driver.crowd_state = saved["crowd_state"]
    state.update_generator.set_state(saved["update_generator"])
    if collector is None:
        state.carry = saved["carry"]
    elif not isinstance(collector, WorkerCollection):  # the workers' envs restart from fresh resets
        collector._carrier.update(saved["carry"])
    state.best.update(saved.get("best", {}))
    state.running_return = saved["running_return"]
    state.window.extend(saved["window"])
    state.iteration, state.frames, state.wall_time = saved["iteration"], saved["frames"], saved["wall_time_s"]
    restore_rng_state(saved["rng"])


def _update_best(recipe: Recipe, learner: Learner, state: LoopState, checkpointer: Checkpointer, metrics: dict,
                 collector=None) -> None:
    """``best.pt``: the most diverse (crowd) or most successful (robot, stage 1) iteration above the success bar."""
    best_min = recipe.checkpoint.best_min_success
    success_rate, finished = metrics["success_rate"], metrics["episodes_finished"]
    if best_min is None or finished < 20 or not success_rate >= best_min:
        return
    disc_accuracy = metrics.get("discriminator_accuracy", float("nan"))
    score = disc_accuracy if learner.n_codes else success_rate
    if math.isfinite(score) and score > state.best.get("score", -math.inf):
        state.best.update(iteration=state.iteration, frames=state.frames, wall_time_s=state.wall_time, score=score,
                          success_rate=success_rate,
                          discriminator_accuracy=disc_accuracy if learner.n_codes else None,
                          path=str(checkpointer.directory / "best.pt"))
        checkpointer.save_named(checkpoint_state(recipe, learner, state, collector), state.iteration, "best.pt")


def _stop_reason(recipe: Recipe, state: LoopState) -> str | None:
    """Why the run stops before the next iteration (``None``: it goes on)."""
    target = recipe.run.target_success
    if target is not None and state.iteration:
        success_rate, finished = _window_rate(state.window, "success")
        if finished >= 20 and success_rate >= target:
            return "target_success"
    if state.frames >= recipe.collector.total_frames:
        return "total_frames"
    if recipe.run.max_iterations is not None and state.iteration >= recipe.run.max_iterations:
        return "max_iterations"
    return None


# ----------------------------------------------------------------------------- interruptions and the run lock
class StopSignals:
    """SIGINT / SIGTERM finish the current iteration instead of killing the run.

    Inside ``with StopSignals() as stop:`` the first SIGINT or SIGTERM only sets ``stop.received``
    (the signal number); the loop then ends after its iteration, checkpoints and writes
    ``summary.json`` marked ``interrupted``. A second signal of the same kind acts as usual (a
    second Ctrl-C raises ``KeyboardInterrupt``). Outside the main thread it does nothing.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, echo: Callable[[str], None] = print) -> None:
        self.received: int | None = None
        self.echo = echo
        self._previous: dict[int, Any] = {}

    def _handle(self, signum, frame) -> None:
        if self.received is not None:  # the second one: the default behaviour
            signal.signal(signum, self._previous.get(signum, signal.SIG_DFL))
            signal.raise_signal(signum)
            return
        self.received = signum
        self.echo(f"{signal.Signals(signum).name}: finishing this iteration, then checkpoint and summary "
                  f"(send it again to stop at once)")

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            for signum in self.SIGNALS:
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    @property
    def exit_status(self) -> int:
        """The shell's status for a process ended by the received signal (130 for SIGINT, 143 for SIGTERM)."""
        return 128 + int(self.received) if self.received is not None else 0


class RunLock:
    """``OUT/.lock`` holding the writer's pid: a second run into the same directory is refused.

    A lock left by a process that no longer exists (a ``kill -9``) is taken over.

    Raises:
        RecipeError: another live process holds the lock (the message names its pid).
    """

    def __init__(self, out_dir: Path) -> None:
        self.path = Path(out_dir) / ".lock"

    def __enter__(self) -> "RunLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                owner = self._owner()
                if owner is not None and owner != os.getpid() and _pid_alive(owner):
                    raise RecipeError(
                        f"run.out_dir: {self.path.parent} is being written by another run (pid {owner}). Fix: wait "
                        f"for it, or give this run --out NEW_DIR.") from None
                self.path.unlink(missing_ok=True)  # stale: its writer is gone
                continue
            with os.fdopen(fd, "w") as handle:
                handle.write(str(os.getpid()))
            return self
        raise RecipeError(f"run.out_dir: could not take {self.path}. Fix: remove it if no run is writing there.")

    def _owner(self) -> int | None:
        try:
            return int(self.path.read_text().strip() or -1)
        except (OSError, ValueError):
            return None

    def __exit__(self, *exc) -> None:
        if self._owner() == os.getpid():
            self.path.unlink(missing_ok=True)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# ----------------------------------------------------------------------------- the recipe
def train(recipe: Recipe, out_dir: str | Path, resume: bool = False,
          echo: Callable[[str], None] = print,
          on_iteration: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Train the learning group of ``recipe`` (``run.learner``: the crowd or a robot) into ``out_dir``.

    The loop reads top to bottom: :func:`collect_phase`, :func:`reward_phase`,
    :func:`advantage_phase`, :func:`constraint_phase`, :func:`update_phase`, then the metrics row
    (:func:`iteration_metrics`), ``best.pt`` and the periodic checkpoint. What differs between the
    crowd and a robot is only the :class:`Learner` (:data:`LEARNERS`); a robot has no r_aux and no λ,
    so those phases do nothing.

    Args:
        recipe: a validated recipe.
        out_dir: run directory (created).
        resume: continue from ``out_dir/checkpoints/last.pt``.
        echo: where one-line messages go.
        on_iteration: called with the iteration number after each iteration (e.g. a
            ``torch.profiler.profile``'s ``step``; ``benchmarks/profile_train.py`` uses it). The
            phases of an iteration are labelled with ``record_function`` (``train.collect``,
            ``train.reward_aux``, ``train.advantages``, ``train.stage1_values``, ``train.update``;
            inside the update ``happo.*``).

    SIGINT / SIGTERM end the run after the current iteration with a checkpoint and a summary whose
    ``stopped_because`` is ``"interrupted"`` (:class:`StopSignals`; ``torchrl-crowd train`` then exits
    130 / 143), and ``out_dir/.lock`` refuses a second run into the same directory (:class:`RunLock`).

    Returns:
        The dict written to ``out_dir/summary.json`` (plus ``exit_status``).

    Raises:
        RecipeError: a missing stage-1 checkpoint, an incompatible resume, bad env settings or crowd,
            another live run writing into ``out_dir``.
        CheckpointError: ``resume`` without a checkpoint.
    """
    from torchrl_crowd.recipes import check_out_dir

    out_dir = check_out_dir(out_dir)  # a file, or an unwritable parent, is refused before anything is written
    checkpoints = out_dir / "checkpoints"
    if resume and not ((checkpoints / "last.pt").is_file() or any(checkpoints.glob("iter_*.pt"))):
        raise CheckpointError(f"--resume: no checkpoint at {checkpoints / 'last.pt'}. Fix: drop --resume to start "
                              f"a new run, or give --out the directory of the run to continue.")
    created = not out_dir.exists()
    try:
        with RunLock(out_dir), StopSignals(echo) as stop:
            return _train(recipe, out_dir, resume, echo, on_iteration, stop)
    except BaseException:
        # a run refused before its first write (a bad env or crowd setting) leaves no empty directory behind
        if created and out_dir.is_dir() and not any(p.is_file() for p in out_dir.rglob("*")):
            for folder in sorted((p for p in out_dir.rglob("*") if p.is_dir()), key=lambda p: -len(p.parts)):
                folder.rmdir()
            out_dir.rmdir()
        raise


def _train(recipe: Recipe, out_dir: Path, resume: bool, echo: Callable[[str], None],
           on_iteration: Callable[[int], None] | None, stop: StopSignals) -> dict[str, Any]:
    checkpointer = Checkpointer(out_dir / "checkpoints", every=recipe.checkpoint.every, keep=recipe.checkpoint.keep)
    for orphan in checkpointer.remove_orphans():  # we hold the directory's lock: nobody else writes them
        echo(f"removed {orphan}, a temporary file of an interrupted write")
    device = torch.device(recipe.run.device)
    if recipe.run.threads:
        torch.set_num_threads(recipe.run.threads)
    seed = recipe.run.seed
    torch.manual_seed(seed)
    # built before anything is written: an env or crowd the recipe check could not judge fails here;
    # a resumed run restores its own weights, so it does not read robot.init_from's source again
    reads_source = resume and recipe.robot.init_from is not None
    build_recipe = load_recipe_dict(recipe.to_dict(), ["robot.init_from=null"]) if reads_source else recipe
    learner = LEARNERS[recipe.run.learner](build_recipe, device, seed)
    saved = _open_run_directory(recipe, out_dir, checkpointer, resume)

    num_envs, steps = recipe.env.num_envs, recipe.collector.rollout_steps
    frames_per_batch = num_envs * steps
    collector = _make_collector(recipe, learner.env, learner.networks.policy) if recipe.collector.kind == "collector" else None
    lag = recipe.lagrangian
    state = LoopState(
        carry=learner.env.reset() if recipe.collector.kind == "rollout" else None,
        running_return=torch.zeros(num_envs, learner.n_agents, 1, device=device),
        window=deque(maxlen=recipe.logging.success_window),
        update_generator=torch.Generator().manual_seed(seed + 2),
        lagrange_lambda=lag.lambda_init if lag.mode == "fixed" else 1.0,
    )
    if saved is not None:
        restore_checkpoint(saved, learner, state, collector)
        echo(f"resumed {out_dir} at iteration {state.iteration} ({state.frames} frames)")
    if learner.lagrangian is not None:
        state.lagrange_lambda = learner.lagrangian.value
    collector_iter = iter(collector) if collector is not None else None

    logger = RunLogger(out_dir, recipe.logging.backends, recipe.logging.wandb_project, recipe.logging.wandb_mode,
                       config=recipe.to_dict(), resume_from_iteration=state.iteration if saved else None)
    progress = _progress_bar(recipe, state.frames, frames_per_batch)
    stop_reason, metrics = "total_frames", {}
    if recipe.collector.kind in DISTRIBUTED_KINDS:  # after the restore: the workers start from its weights
        collector = collector_iter = make_worker_collection(recipe, learner.networks.policy, state.iteration)
    try:
        while (reason := "interrupted" if stop.received is not None else _stop_reason(recipe, state)) is None:
            start = time.perf_counter()
            batch = collect_phase(learner, state, steps, collector_iter)
            collected = time.perf_counter()
            reward_phase(learner, batch)
            advantage_phase(learner, state, batch)
            reading = constraint_phase(learner, state, batch, lag)
            stats = update_phase(learner, state, batch, recipe)
            updated = time.perf_counter()
            state.iteration += 1
            state.frames += frames_per_batch
            state.wall_time += updated - start

            metrics = iteration_metrics(learner, state, batch, stats, reading, frames_per_batch,
                                        (start, collected, updated))
            logger.log(state.iteration, metrics)
            if progress is not None:
                progress.update(frames_per_batch)
                progress.set_postfix(success=f"{metrics['success_rate']:.2f}", lam=f"{state.lagrange_lambda:.2f}",
                                     disc_acc=f"{metrics.get('discriminator_accuracy', float('nan')):.2f}",
                                     refresh=False)
            _update_best(recipe, learner, state, checkpointer, metrics, collector)
            if checkpointer.due(state.iteration):
                checkpointer.save(checkpoint_state(recipe, learner, state, collector), iteration=state.iteration)
            if on_iteration is not None:
                on_iteration(state.iteration)
        stop_reason = reason
        checkpoint = (checkpointer.save(checkpoint_state(recipe, learner, state, collector), iteration=state.iteration)
                      if state.iteration else None)
    finally:
        if progress is not None:
            progress.close()
        logger.close()
        if collector is not None:
            collector.shutdown()
    summary = _write_summary(recipe, learner, state, out_dir, metrics, checkpoint, stop_reason, echo,
                             signal_name=signal.Signals(stop.received).name if stop.received is not None else None)
    summary["exit_status"] = stop.exit_status
    return summary


def _open_run_directory(recipe: Recipe, out_dir: Path, checkpointer: Checkpointer, resume: bool) -> dict | None:
    """Check the run directory (new, or a compatible run to resume); write ``recipe.yaml``; the saved state or None."""
    saved = None
    if resume:
        if not checkpointer.last_path.is_file() and not checkpointer.numbered():
            raise CheckpointError(f"--resume: no checkpoint at {checkpointer.last_path}. Fix: drop --resume to start "
                                  f"a new run, or give --out the directory of the run to continue.")
        # the newest checkpoint that loads: a damaged last.pt falls back to iter_*.pt (with a warning)
        _, saved = checkpointer.load_latest(map_location=recipe.run.device)
        _check_resume_compatible(Recipe(saved["recipe"]), recipe)
    elif checkpointer.last_path.is_file() or checkpointer.numbered():
        raise RecipeError(f"run.out_dir: {out_dir} already holds a run. Fix: pass --resume to continue it, or "
                          f"--out NEW_DIR / run.out_dir=NEW_DIR for a new one.")
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "recipe.yaml").write_text(recipe.to_yaml())
    return saved


def _write_summary(recipe: Recipe, learner: Learner, state: LoopState, out_dir: Path, last_metrics: dict,
                   checkpoint, stop_reason: str, echo, signal_name: str | None = None) -> dict[str, Any]:
    success_rate, finished = _window_rate(state.window, "success")
    summary = {
        "recipe": recipe.run.name,
        "learner": learner.group,
        "success_rate": success_rate,
        "collision_rate": _window_rate(state.window, "collision")[0],
        "timeout_rate": _window_rate(state.window, "timeout")[0],
        "episodes_in_window": finished,
        "frames": state.frames,
        "agent_transitions": state.frames * learner.n_agents,
        "iterations": state.iteration,
        "wall_time_s": state.wall_time,
        "agent_transitions_per_s": state.frames * learner.n_agents / state.wall_time if state.wall_time else float("nan"),
        "lambda": state.lagrange_lambda,
        "discriminator_accuracy": last_metrics.get("discriminator_accuracy", float("nan")),
        "checkpoint": str(checkpoint) if checkpoint else None,
        "stopped_because": stop_reason,
        "signal": signal_name,
        "best": dict(state.best) or None,
        "last_iteration": {k: v for k, v in last_metrics.items() if isinstance(v, (int, float))},
    }
    (out_dir / "summary.json").write_text(json.dumps(_json_safe(summary), indent=2))
    echo(f"{out_dir}: success {success_rate:.3f} over {finished:.0f} episodes, {state.frames} frames, "
         f"{state.wall_time:.0f} s, checkpoint {checkpoint}")
    return summary


def _masked_mean(value: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    if value.ndim == 0:
        return value
    weight = mask.to(value.dtype).expand_as(value)
    return (value * weight).sum() / weight.sum().clamp_min(1.0)


def _window_rate(window, key: str) -> tuple[float, float]:
    finished = sum(c["finished"] for c in window)
    return (sum(c[key] for c in window) / finished if finished else float("nan")), finished


def _window_return(window) -> float:
    finished = sum(c["finished"] for c in window)
    return sum(c["return_sum"] for c in window) / finished if finished else float("nan")


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    return value


def progress_total(recipe: Recipe, frames_per_batch: int) -> int:
    """Frames a run of ``recipe`` collects unless ``run.target_success`` stops it earlier.

    Whole batches of ``frames_per_batch`` (= ``env.num_envs * collector.rollout_steps``) until
    ``collector.total_frames`` is reached or ``run.max_iterations`` batches have run, whichever
    comes first.
    """
    iterations = math.ceil(recipe.collector.total_frames / frames_per_batch)
    if recipe.run.max_iterations is not None:
        iterations = min(iterations, recipe.run.max_iterations)
    return iterations * frames_per_batch


def _progress_bar(recipe: Recipe, frames: int, frames_per_batch: int):
    """A tqdm bar over the frames of whichever budget stops the run first (frames or iterations).

    The run stops before the first iteration at which ``frames >= collector.total_frames`` or
    ``iteration >= run.max_iterations`` (:func:`_stop_reason`), so it runs whole batches: the bar's
    total is ``min(ceil(total_frames / frames_per_batch), max_iterations) * frames_per_batch``.
    """
    if not recipe.logging.progress_bar:
        return None
    from tqdm import tqdm

    total = progress_total(recipe, frames_per_batch)
    return tqdm(total=total, initial=frames, unit="frame", unit_scale=True,
                desc=recipe.run.name, dynamic_ncols=True)


def _make_collector(recipe: Recipe, env, policy):
    from torchrl.collectors import Collector

    return Collector(env, policy, frames_per_batch=recipe.env.num_envs * recipe.collector.rollout_steps,
                     total_frames=-1, split_trajs=False, exploration_type=ExplorationType.RANDOM, auto_register_policy_transforms=False,
                     device=recipe.run.device)


#: recipe keys that may hold ``{section.key}`` placeholders: compared on resume after filling them in, so a
#: template and the path it names are the same setting
_TEMPLATE_KEYS = ("lagrangian.stage1_checkpoint",)


def _check_resume_compatible(saved: Recipe, given: Recipe) -> None:
    saved_flat, given_flat = _flatten(saved.to_dict()), _flatten(given.to_dict())
    for flat, recipe in ((saved_flat, saved), (given_flat, given)):
        for key in _TEMPLATE_KEYS:
            if isinstance(flat.get(key), str):
                flat[key] = fill_placeholders(flat[key], recipe.to_dict(), key)
    changed = [k for k in saved_flat if saved_flat[k] != given_flat.get(k)
               and not any(k == p or (p.endswith(".") and k.startswith(p)) for p in RESUMABLE_CHANGES)]
    if changed:
        details = ", ".join(f"{k}: {saved_flat[k]!r} -> {given_flat.get(k)!r}" for k in changed)
        raise RecipeError(
            f"--resume: the recipe differs from the run's recipe.yaml in {details}. A resumed run must use the same "
            f"method; only {', '.join(RESUMABLE_CHANGES)} may change. Fix: resume with the same recipe and overrides, "
            f"or start a new run with --out NEW_DIR."
        )


def _flatten(tree: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict) and key != "kwargs":
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def tune_malloc() -> bool:
    """Raise glibc's mmap and trim thresholds, as ``MALLOC_MMAP_THRESHOLD_=33554432
    MALLOC_TRIM_THRESHOLD_=17179869184`` would at process start.

    glibc's dynamic mmap threshold turns every large per-step temporary into a fresh, page-faulted
    mapping; keeping them on the heap lets the allocator reuse them. Returns ``False`` (and changes
    nothing) where ``mallopt`` is unavailable (non-glibc platforms).
    """
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3  # glibc's <malloc.h> constants
    return bool(mallopt(m_mmap_threshold, 32 * 1024 * 1024)) and bool(mallopt(m_trim_threshold, 16 * 1024**3))


# ----------------------------------------------------------------------------- command line
def __getattr__(name: str):
    # the command line is torchrl_crowd._cli.train (library modules hold no argparse); the old name still imports
    if name == "main":
        from torchrl_crowd._cli.train import main

        return main
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
