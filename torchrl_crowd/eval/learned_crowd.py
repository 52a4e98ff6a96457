"""Figures of merit of a trained crowd: success (P4), identifiability of z, head-on diversity (Fig. 4).

* :func:`crowd_success` — the fraction of human episodes that reach their goal without a
  collision, robot-free, with the env settings the crowd was trained with; per z as well.
* :func:`latent_identifiability` — can a discriminator trained on rollouts with known z tell
  the codes apart on *held-out* rollouts? Two readings: the crowd's own trajectory feature
  f_β(τ_t) (what the training discriminator sees) and hand-made motion features of the whole
  episode (what an observer of the trajectories sees).
* :func:`head_on_diversity` — two humans walking at each other in the open 3.5 m workspace,
  both with the same condition (a code z, CCP's reward weights, P-RL's speeds): which side they
  pass on (winding-angle sign), how close, how fast relative to v_pref, per condition, and a
  figure of the trajectories (:func:`default_conditions` is the documented grid per crowd kind).

All three run their own step loop over ``env.step_and_maybe_reset`` instead of ``env.rollout``:
a rollout stacks every observation, and 500 episodes of 5 humans with 720-ray scans would hold
gigabytes; the loop keeps only positions, outcome flags and (for identifiability) features.
Only the first episode of every env counts; the loop stops once all of them have ended.
"""
from __future__ import annotations

import itertools
import math
import os
import time
from typing import Any, Mapping, Sequence

import torch

from torchrl_crowd.eval.metrics import goal_heading_error

__all__ = ["crowd_success", "latent_identifiability", "head_on_diversity", "default_conditions", "condition_kind",
           "CCP_WEIGHT_GRID", "PRL_RATIO_GRID"]

_H = "humans"


# ----------------------------------------------------------------------------- shared pieces
def _env_options(crowd) -> dict[str, Any]:
    """CrowdEnv keyword arguments of the crowd's training recipe (``scans=False`` for a rule-based crowd)."""
    recipe = getattr(crowd, "recipe", None)
    if recipe is None:
        return {"scans": False}
    env = recipe["env"]
    return {"n_rays": env["n_rays"], "max_range": env["max_range"], "dt": env["dt"], "time_limit": env["time_limit"],
            "on_done": env["on_done"], "human_kinematics": env["human_kinematics"],
            "compile_raycast": env["compile_raycast"], **env.get("kwargs", {})}


def _n_codes(crowd) -> int:
    return int(getattr(crowd, "n_codes", 0) or 0)


def _check_count(name: str, value: int, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}.")
    return value


def _codes(crowd, z, num_envs: int, n_humans: int, generator: torch.Generator, device) -> torch.Tensor | None:
    """The ``[B, H]`` codes of an evaluation: ``z=None`` — every code equally often, in a seeded
    random arrangement; an int — every human that code; a ``[H]`` tensor — one code per human."""
    n_codes = _n_codes(crowd)
    if n_codes == 0:
        if z is not None:
            raise ValueError("this crowd has no latent codes (n_codes=0); pass z=None.")
        return None
    if z is None:
        flat = torch.arange(num_envs * n_humans) % n_codes
        flat = flat[torch.randperm(flat.numel(), generator=generator)]
        return flat.view(num_envs, n_humans).to(device)
    code = torch.as_tensor(z)
    if code.is_floating_point() or code.dtype == torch.bool or code.ndim > 1 or (code.ndim == 1 and code.shape[0] != n_humans) or bool((code < 0).any()) \
            or bool((code >= n_codes).any()):
        raise ValueError(f"z must be None, an int in [0, {n_codes - 1}] or a [{n_humans}] tensor of such codes, "
                         f"got {z!r}.")
    return code.long().expand(num_envs, n_humans).clone().to(device)


@torch.no_grad()
def _run_episodes(crowd, env, codes: torch.Tensor | None, keep_features: bool = False,
                  fixed: dict[tuple[str, ...], tuple[torch.Tensor, torch.Tensor]] | None = None,
                  ) -> dict[str, torch.Tensor]:
    """Run the first episode of every env of ``env`` with ``crowd``; record what the metrics need.

    ``codes [B, H]`` replaces the crowd's z draw; ``fixed`` maps a crowd state key (e.g.
    ``("humans", "crowd_condition", "reward_weights")``) to ``(value [B, H, ...], rows [B] bool)``:
    the envs flagged in ``rows`` get that value, the others keep the crowd's own draw.

    Returns a dict of tensors (``T`` = steps run):
        ``present [B, H]`` humans in the scene at reset; ``live [B, T, H]`` the human acts at step t
        (present, its episode not over); ``position [B, T+1, H, 2]`` (m, index 0 = reset);
        ``success / collision / ended [B, H]``; ``end_time [B, H]`` (s; NaN if not ended);
        ``goal [B, H, 2]``; ``radius [B, H]``; ``preferred_speed [B, H]`` (m/s: the first entry of a
        P-RL speed condition, else the env's ``v_pref``); ``feature [B, T, H, F]`` with ``keep_features``.
    """
    n_humans = env.n_humans
    max_steps = int(math.ceil(env.time_limit / env.dt)) + 1
    td = env.reset()
    world = td.get("world")
    B = env.num_envs
    device = world.get("position").device
    present = world.get("active")[:, :n_humans].clone()
    if codes is not None or fixed:
        crowd.reset(td, torch.ones(B, dtype=torch.bool, device=device))
        if codes is not None:
            td.set((_H, "crowd_latent"), codes)
        for key, (value, rows) in (fixed or {}).items():
            drawn = td.get(key)
            rows = rows.to(device).view(B, *([1] * (drawn.ndim - 1)))
            td.set(key, torch.where(rows, value.to(device=device, dtype=drawn.dtype), drawn))
    preferred_speed = world.get("v_pref")[:, :n_humans].clone()
    ended = torch.zeros(B, n_humans, dtype=torch.bool, device=device)
    success = torch.zeros_like(ended)
    collision = torch.zeros_like(ended)
    end_time = torch.full((B, n_humans), math.nan, device=device)
    episode_over = torch.zeros(B, dtype=torch.bool, device=device)
    positions = [world.get("position")[:, :n_humans].clone()]
    live_steps, features = [], []
    for step in range(max_steps):
        live = present & ~ended & ~episode_over.unsqueeze(-1)
        td = crowd(td)
        if step == 0:  # a P-RL crowd has drawn (or was given) its preferred speeds by now
            speed = td.get((_H, "crowd_condition", "speed"), None)
            if speed is not None:
                preferred_speed = speed[..., 0].clone()
        if keep_features:
            features.append(td.get((_H, "crowd_hidden"))[..., -1, :].to(torch.float16))
        transition, td = env.step_and_maybe_reset(td)
        nxt = transition.get("next")
        done = nxt.get((_H, "done"))[..., 0]
        rising = done & live
        reached = nxt.get((_H, "info", "reached_goal"))[..., 0]
        collided = nxt.get((_H, "info", "collided"))[..., 0]
        success |= rising & reached & ~collided
        collision |= rising & collided
        end_time = torch.where(rising, nxt.get(("world", "time")).expand(B, n_humans), end_time)
        ended |= rising
        positions.append(nxt.get(("world", "position"))[:, :n_humans].clone())
        live_steps.append(live)
        episode_over |= nxt.get("done")[..., 0]
        if bool(episode_over.all()):
            break
    out = {
        "present": present, "live": torch.stack(live_steps, 1), "position": torch.stack(positions, 1),
        "success": success, "collision": collision, "ended": ended, "end_time": end_time,
        "goal": world.get("goal")[:, :n_humans].clone(), "radius": world.get("radius")[:, :n_humans].clone(),
        "preferred_speed": preferred_speed,
    }
    if keep_features:
        out["feature"] = torch.stack(features, 1)
    if not bool(ended[present].all()):  # the time limit ends every episode: a bug if not
        raise RuntimeError("evaluation loop: some human episodes did not end within the time limit.")
    return out


def _make_env(crowd, scenario, n_humans, num_envs: int, seed: int, device, env_overrides: dict | None):
    from torchrl_crowd.envs import CrowdEnv

    options = _env_options(crowd)
    options.update(env_overrides or {})
    recipe = getattr(crowd, "recipe", None)
    if scenario is None:
        if recipe is None:
            raise ValueError("scenario=None takes the crowd's training scenario, but this crowd has no recipe; "
                             "pass a scenario name.")
        scenario = recipe["env"]["scenario"]
    if n_humans is None:
        n_humans = recipe["env"]["n_humans"] if recipe is not None else None
    if recipe is None or scenario != recipe["env"]["scenario"]:
        options.pop("scenario_kwargs", None)  # those belong to the training scenario
    return CrowdEnv(scenario, num_envs=num_envs, n_humans=n_humans, robot=False, device=device, seed=seed,
                    learning_groups=("humans",), **options)


class _Seeded:
    """Fork the global RNG and the crowd's action-noise generator (``LearnedCrowd(seed=...)`` samples
    from it, else the policy samples from the global one) and seed both: results depend on ``seed`` only."""

    def __init__(self, seed: int, device, crowd=None):
        device = torch.device(device)
        cuda = [device.index if device.index is not None else torch.cuda.current_device()] if device.type == "cuda" else []
        self.fork = torch.random.fork_rng(devices=cuda)
        self.seed = seed
        self.generator = getattr(crowd, "noise_generator", None)
        self.saved = None

    def __enter__(self):
        self.fork.__enter__()
        torch.manual_seed(self.seed)
        if self.generator is not None:
            self.saved = self.generator.get_state()
            self.generator.manual_seed(self.seed)

    def __exit__(self, *exc):
        if self.generator is not None:
            self.generator.set_state(self.saved)
        return self.fork.__exit__(*exc)


# ----------------------------------------------------------------------------- 1. success
def crowd_success(crowd, scenario=None, n_humans: int | None = None, episodes: int = 500, seed: int = 0, z=None,
                  device="cpu", env_overrides: dict | None = None) -> dict[str, Any]:
    """Success rate of a crowd: the fraction of human episodes that reach the goal without colliding.

    One batched robot-free ``CrowdEnv(scenario, num_envs=episodes, n_humans, robot=False)`` with
    the crowd's training settings (``n_rays``, ``max_range``, ``dt``, ``time_limit``,
    ``human_kinematics``, ``on_done``, ``env.kwargs``); every env plays one episode to its end
    (all humans done, or the time limit). A human's episode ends at the step its ``done`` rises:
    success when it reached its goal without a collision at that step (the definition of the
    paper's success rate and of :func:`torchrl_crowd.train.episode_statistics`), collision, or
    timeout. Actions are sampled as in training unless the crowd was built with ``sample=False``.

    Args:
        crowd: a crowd model (a :class:`~torchrl_crowd.crowds.LearnedCrowd`, or any rule-based
            model — it then runs with ``CrowdEnv`` defaults and no scans).
        scenario: scenario name or object (``None``: the crowd's training scenario).
        n_humans: humans per episode (``None``: the training crowd size).
        episodes: evaluation episodes (envs), >= 1.
        seed: seeds the env, the z arrangement and the policy's action sampling.
        z: ``None`` — every code equally often, over humans and episodes ("averaged over all z");
            an int — all humans that code; a ``[H]`` tensor — one code per human. It replaces
            any z the crowd was loaded with.
        device: device of the env (the crowd's networks must be on it).
        env_overrides: CrowdEnv keyword arguments replacing the recipe's (e.g. ``{"time_limit": 10.0}``).

    Returns:
        ``success``, ``collision``, ``timeout`` (rates over all human episodes, summing to 1),
        ``success_std_error``, ``human_episodes``, ``episodes``, ``n_humans``, ``scenario``,
        ``mean_time_to_goal_s`` (over successes; NaN without any), ``path_ratio`` (over successes,
        the walked path length over the distance to the goal it closed: 1 is a straight walk; NaN
        without any), ``goal_angle_deg`` (the mean over humans of
        :func:`~torchrl_crowd.eval.metrics.goal_heading_error` of their env steps, degrees), ``per_z``
        (``{code: {"success", "collision", "human_episodes"}}``; ``{}`` without codes), ``seed``,
        ``wall_s``.

    Raises:
        ValueError: ``episodes < 1``, a bad z, or settings ``CrowdEnv`` refuses.
    """
    _check_count("episodes", episodes, 1)
    start = time.perf_counter()
    with _Seeded(seed, device, crowd):
        env = _make_env(crowd, scenario, n_humans, episodes, seed, device, env_overrides)
        codes = _codes(crowd, z, episodes, env.n_humans, torch.Generator().manual_seed(seed), device)
        run = _run_episodes(crowd, env, codes)
    present = run["present"]
    count = int(present.sum())
    success = float((run["success"] & present).sum()) / count
    collision = float((run["collision"] & present).sum()) / count
    times = run["end_time"][run["success"] & present]
    position = run["position"]  # [B, T+1, H, 2]
    walked_to = torch.cat([present.unsqueeze(1), run["live"]], 1)  # [B, T+1, H]: the positions each human walked to
    steps = (position[:, 1:] - position[:, :-1]).norm(dim=-1)  # [B, T, H]
    path = torch.where(run["live"], steps, torch.zeros_like(steps)).sum(1)  # [B, H] m
    final = position.gather(1, walked_to.sum(1).sub(1).clamp_min(0).view(position.shape[0], 1, -1, 1)
                            .expand(-1, 1, -1, 2)).squeeze(1)  # [B, H, 2] where each human's walk ended
    # the distance the walk closed (the goal is reached within the goal tolerance)
    straight = ((run["goal"] - position[:, 0]).norm(dim=-1) - (run["goal"] - final).norm(dim=-1)).clamp_min(1e-6)
    ratios = (path / straight)[run["success"] & present]
    goal_angle = goal_heading_error(position, run["goal"], walked_to)[present]
    per_z = {}
    if codes is not None:
        for code in range(_n_codes(crowd)):
            mask = present & (codes == code)
            n = int(mask.sum())
            if n:
                per_z[code] = {"success": float((run["success"] & mask).sum()) / n,
                               "collision": float((run["collision"] & mask).sum()) / n, "human_episodes": n}
    return {
        "success": success, "collision": collision,
        "timeout": float((run["ended"] & present & ~run["success"] & ~run["collision"]).sum()) / count,
        "success_std_error": math.sqrt(success * (1 - success) / count),
        "human_episodes": count, "episodes": episodes, "n_humans": env.n_humans, "scenario": repr(env.scenario),
        "mean_time_to_goal_s": float(times.mean()) if times.numel() else math.nan,
        "path_ratio": float(ratios.mean()) if ratios.numel() else math.nan,
        "goal_angle_deg": math.degrees(float(goal_angle.nanmean())),
        "per_z": per_z, "seed": seed, "wall_s": time.perf_counter() - start,
    }


# ----------------------------------------------------------------------------- 2. identifiability
def _motion_features(run: dict[str, torch.Tensor], dt: float) -> torch.Tensor:
    """Per human-episode motion features ``[B, H, 7]`` from the positions alone.

    Mean and std of the speed (m/s), mean signed and mean absolute turn rate of the direction of
    travel (rad/s), mean and extreme signed lateral offset from the start→goal line (m; positive
    left of it), and path efficiency (straight start→end distance / path length).
    """
    position, live = run["position"], run["live"]  # [B, T+1, H, 2], [B, T, H]
    step = position[:, 1:] - position[:, :-1]  # [B, T, H, 2]
    weight = live.to(position.dtype)
    count = weight.sum(1).clamp_min(1.0)
    speed = step.norm(dim=-1) / dt
    mean_speed = (speed * weight).sum(1) / count
    std_speed = (((speed - mean_speed.unsqueeze(1)) ** 2 * weight).sum(1) / count).sqrt()
    direction = torch.atan2(step[..., 1], step[..., 0])
    moving = live[:, 1:] & live[:, :-1] & (speed[:, 1:] > 0.05) & (speed[:, :-1] > 0.05)
    turn = torch.remainder(direction[:, 1:] - direction[:, :-1] + math.pi, 2 * math.pi) - math.pi
    turn = torch.where(moving, turn / dt, torch.zeros_like(turn))
    n_moving = moving.sum(1).clamp_min(1)
    mean_turn, mean_abs_turn = turn.sum(1) / n_moving, turn.abs().sum(1) / n_moving
    start = position[:, 0]
    line = run["goal"] - start
    unit = line / line.norm(dim=-1, keepdim=True).clamp_min(1e-6)
    rel = position[:, 1:] - start.unsqueeze(1)
    lateral = unit[:, None, :, 0] * rel[..., 1] - unit[:, None, :, 1] * rel[..., 0]  # [B, T, H]
    lateral = torch.where(live, lateral, torch.zeros_like(lateral))
    mean_lateral = lateral.sum(1) / count
    extreme = lateral.gather(1, lateral.abs().argmax(1, keepdim=True)).squeeze(1)
    path = (step.norm(dim=-1) * weight).sum(1)
    last = (live.cumsum(1) * live).argmax(1)  # last live step
    end = position[:, 1:].gather(1, last[:, None, :, None].expand(-1, 1, -1, 2)).squeeze(1)
    efficiency = (end - start).norm(dim=-1) / path.clamp_min(1e-6)
    return torch.stack([mean_speed, std_speed, mean_turn, mean_abs_turn, mean_lateral, extreme, efficiency], -1)


def _fit_classifier(x_train, y_train, n_codes: int, hidden: Sequence[int], steps: int, batch: int,
                    generator: torch.Generator):
    """A fresh :class:`~torchrl_crowd.modules.Discriminator` (an MLP over a feature vector) fit by
    cross-entropy on standardised ``x_train [S, F]``; returns ``(predict_log_probs, train_accuracy)``."""
    from torchrl_crowd.modules import Discriminator

    mean, std = x_train.mean(0), x_train.std(0).clamp_min(1e-6)
    net = Discriminator(feature_dim=x_train.shape[-1], n_codes=n_codes, hidden=tuple(hidden))
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    normed = (x_train - mean) / std
    for _ in range(steps):
        pick = torch.randint(normed.shape[0], (min(batch, normed.shape[0]),), generator=generator)
        loss = torch.nn.functional.cross_entropy(net.logits(normed[pick]), y_train[pick])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    net.requires_grad_(False)

    def log_probs(x):
        return torch.log_softmax(net.logits((x - mean) / std), -1)

    train_accuracy = float((log_probs(x_train).argmax(-1) == y_train).float().mean())
    return log_probs, train_accuracy


def latent_identifiability(crowd, scenario=None, n_humans: int | None = None, episodes: int = 100, seed: int = 0,
                           train_fraction: float = 0.7, steps: int = 600, max_train_samples: int = 50_000,
                           device="cpu", env_overrides: dict | None = None) -> dict[str, Any]:
    """How well z can be told from behaviour on held-out rollouts (the issue's "accuracy ≥ 0.8 for N = 3").

    Rollouts as in :func:`crowd_success` (every code equally often over humans, in a seeded
    arrangement, z fixed per human and episode). The episodes (envs) are split at random into
    ``train_fraction`` for fitting and the rest held out — a split by episode, so no held-out
    trajectory was seen during the fit. A *fresh* classifier is then fit on the training part,
    separately for two feature sets:

    * **policy features** — f_β(τ_t), the crowd's own GRU trajectory feature at every step a
      human is walking (what the training discriminator q(z | s) reads), a fresh
      :class:`~torchrl_crowd.modules.Discriminator` (one 64-unit hidden layer, Adam 1e-3,
      ``steps`` minibatches of 512, at most ``max_train_samples`` steps). ``step_accuracy`` is
      the held-out per-step accuracy (early steps, before z has shaped the motion, pull it
      towards chance); ``episode_accuracy`` classifies each held-out human episode by the sum of
      its per-step log-probabilities.
    * **motion features** — seven numbers per human episode computed from positions only (mean /
      std speed, mean signed / absolute turn rate, mean and extreme signed lateral offset from
      the start→goal line, path efficiency), the same classifier: ``motion_accuracy``.

    Args:
        crowd: a :class:`~torchrl_crowd.crowds.LearnedCrowd` with ``n_codes >= 2``.
        scenario: scenario name or object (``None``: the training scenario).
        n_humans: humans per episode (``None``: the training crowd size).
        episodes: rollout episodes (>= 4; 70/30 split by default).
        seed: seeds env, z arrangement, action sampling, the split and the classifiers.
        train_fraction: share of episodes used for fitting, in (0, 1).
        steps: optimisation steps of each classifier.
        max_train_samples: cap on the per-step training samples (drawn at random).
        device: env / network device.
        env_overrides: CrowdEnv keyword arguments replacing the recipe's.

    Returns:
        ``step_accuracy``, ``episode_accuracy``, ``motion_accuracy`` (held out), their training
        counterparts ``train_step_accuracy`` / ``train_motion_accuracy``, ``chance`` (1/N),
        ``confusion`` (held-out per-step counts, rows = true z, columns = predicted), ``n_codes``,
        ``episodes``, ``train_episodes``, ``test_episodes``, ``test_human_episodes``,
        ``rollout_success`` (success rate of these rollouts), ``seed``, ``wall_s``.

    Raises:
        ValueError: a crowd without latent codes, too few episodes, a bad ``train_fraction``.
    """
    n_codes = _n_codes(crowd)
    if n_codes < 2 or not hasattr(crowd, "networks"):
        raise ValueError("latent_identifiability needs a LearnedCrowd trained with latent codes (n_codes >= 2).")
    _check_count("episodes", episodes, 4)
    _check_count("steps", steps, 1)
    if not (0.0 < float(train_fraction) < 1.0):
        raise ValueError(f"train_fraction must be in (0, 1), got {train_fraction!r}.")
    start = time.perf_counter()
    generator = torch.Generator().manual_seed(seed)
    with _Seeded(seed, device, crowd):
        env = _make_env(crowd, scenario, n_humans, episodes, seed, device, env_overrides)
        codes = _codes(crowd, None, episodes, env.n_humans, generator, device)
        run = _run_episodes(crowd, env, codes, keep_features=True)
        n_train = min(max(int(round(train_fraction * episodes)), 1), episodes - 1)
        order = torch.randperm(episodes, generator=generator)
        train_envs, test_envs = order[:n_train].to(device), order[n_train:].to(device)

        def steps_of(envs):
            live = run["live"][envs]  # [b, T, H]
            feature = run["feature"][envs].float()  # [b, T, H, F]
            label = codes[envs].unsqueeze(1).expand_as(live)
            return feature[live], label[live], live

        x_train, y_train, _ = steps_of(train_envs)
        if x_train.shape[0] > max_train_samples:
            keep = torch.randperm(x_train.shape[0], generator=generator)[:max_train_samples].to(device)
            x_train, y_train = x_train[keep], y_train[keep]
        policy_log_probs, train_step_accuracy = _fit_classifier(x_train, y_train, n_codes, (64,), steps, 512, generator)
        x_test, y_test, live_test = steps_of(test_envs)
        log_q = policy_log_probs(x_test)
        predicted = log_q.argmax(-1)
        step_accuracy = float((predicted == y_test).float().mean())
        confusion = torch.zeros(n_codes, n_codes, dtype=torch.long)
        confusion.index_put_((y_test.cpu(), predicted.cpu()), torch.ones_like(y_test.cpu()), accumulate=True)
        # episode-level: sum the per-step log q over each held-out human episode
        per_step = torch.zeros(*live_test.shape, n_codes, device=log_q.device)
        per_step[live_test] = log_q
        episode_log_q = per_step.sum(1)  # [b, H, N]
        test_present = run["present"][test_envs] & live_test.any(1)
        test_codes = codes[test_envs]
        episode_accuracy = float((episode_log_q.argmax(-1) == test_codes)[test_present].float().mean())

        motion = _motion_features(run, env.dt)
        train_present = run["present"][train_envs] & run["live"][train_envs].any(1)
        motion_log_probs, train_motion_accuracy = _fit_classifier(
            motion[train_envs][train_present], codes[train_envs][train_present], n_codes, (32,), steps, 256, generator)
        motion_predicted = motion_log_probs(motion[test_envs][test_present]).argmax(-1)
        motion_accuracy = float((motion_predicted == test_codes[test_present]).float().mean())
    present = run["present"]
    return {
        "step_accuracy": step_accuracy, "episode_accuracy": episode_accuracy, "motion_accuracy": motion_accuracy,
        "train_step_accuracy": train_step_accuracy, "train_motion_accuracy": train_motion_accuracy,
        "chance": 1.0 / n_codes, "confusion": confusion.tolist(), "n_codes": n_codes, "episodes": episodes,
        "train_episodes": n_train, "test_episodes": episodes - n_train, "test_human_episodes": int(test_present.sum()),
        "rollout_success": float((run["success"] & present).sum()) / int(present.sum()),
        "seed": seed, "wall_s": time.perf_counter() - start,
    }


# ----------------------------------------------------------------------------- 3. head-on crossing
#: CCP's default head-on weight sets ``(w_g, w_ca)``, as fractions of each weight's training range
#: ``[low, high]`` (with the recipe's ``[0, 1]`` ranges, the weights themselves): goal-driven,
#: cautious, both terms strong, and the centre of the box. Only the ratio w_g / w_ca changes the
#: optimum of the weighted reward, so the last two share a ratio and show whether the policy reads
#: the weights' scale as well; 0.2 rather than 0 keeps every term on (a zero weight switches its
#: reward term off, a degenerate edge of the training box).
CCP_WEIGHT_GRID = ((1.0, 0.2), (0.2, 1.0), (1.0, 1.0), (0.5, 0.5))
#: P-RL's default preferred-speed ratios ``ρ = v_pref / v_max``, as fractions of the training ratio
#: range (its low end, middle and top), all at the middle of the training ``v_max`` range.
PRL_RATIO_GRID = (0.0, 0.5, 1.0)


def condition_kind(crowd) -> str:
    """What conditions a crowd reads: ``"code"`` (z), ``"ccp"`` (reward weights), ``"p_rl"`` (speeds),
    joined with ``"+"`` when several, or ``"none"`` (a rule-based crowd, an optimal policy)."""
    spaces = getattr(crowd, "spaces", {}) or {}
    kinds = (["code"] if _n_codes(crowd) else []) + (["ccp"] if "reward_weights" in spaces else []) \
        + (["p_rl"] if "speed" in spaces else [])
    return "+".join(kinds) or "none"


def default_conditions(crowd) -> list[dict[str, Any]]:
    """The documented head-on condition grid of a crowd (every combination when it reads several kinds).

    * codes: every z, ``[{"latent": 0}, …, {"latent": N − 1}]``;
    * CCP reward weights: the sets of :data:`CCP_WEIGHT_GRID` mapped into the training box — with
      ``[0, 1]²``: ``[1.0, 0.2]``, ``[0.2, 1.0]``, ``[1.0, 1.0]``, ``[0.5, 0.5]``;
    * P-RL speeds ``[v_pref, v_max]``: ``v_max`` at the middle of its training range, ``ρ`` at the
      fractions :data:`PRL_RATIO_GRID` of its range — with the recipe's ``v_max ∈ [0.5, 1.5]``,
      ``ρ ∈ [0.7, 1.0]``: ``[0.7, 1.0]``, ``[0.85, 1.0]``, ``[1.0, 1.0]``;
    * no condition input: ``[{}]`` (one row, ``"none"``).
    """
    spaces = getattr(crowd, "spaces", {}) or {}
    grids: list[list[tuple[str, Any]]] = []
    if _n_codes(crowd):
        grids.append([("latent", code) for code in range(_n_codes(crowd))])
    if "reward_weights" in spaces:
        low, high = spaces["reward_weights"].low.tolist(), spaces["reward_weights"].high.tolist()
        grids.append([("reward_weights", [round(lo + f * (hi - lo), 4) for f, lo, hi in zip(fractions, low, high)])
                      for fractions in CCP_WEIGHT_GRID])
    if "speed" in spaces:
        space = spaces["speed"]
        v_max = round(sum(space.v_max) / 2, 4)
        low, high = space.v_pref_ratio
        grids.append([("speed", [round((low + f * (high - low)) * v_max, 4), v_max]) for f in PRL_RATIO_GRID])
    return [dict(combination) for combination in itertools.product(*grids)]


def _condition_label(condition: dict[str, Any], spaces: dict) -> str:
    """``"z=0"``, ``"w_g=1, w_ca=0.2"``, ``"v_pref=0.85, v_max=1"``; one row per human: ``"reward_weights=[[…], […]]"``."""
    def short(value):
        return "[" + ", ".join(short(v) for v in value) + "]" if isinstance(value, list) else f"{value:g}"

    parts = []
    for name, value in condition.items():
        value = torch.as_tensor(value, dtype=torch.float64)
        if name == "latent":
            parts.append(f"z={short(value.tolist())}")
        elif value.ndim == 1:
            parts.append(", ".join(f"{component}={float(v):g}" for component, v in zip(spaces[name].components, value)))
        else:
            parts.append(f"{name}={short(value.tolist())}")
    return ", ".join(parts) or "none"


def _head_on_conditions(crowd, conditions, z_values, n_humans: int) -> list[tuple[str, dict, dict]]:
    """Checks the head-on conditions: ``[(label, condition as JSON data, {name: tensor [H] codes or [H, K]})]``."""
    n_codes = _n_codes(crowd)
    spaces = getattr(crowd, "spaces", {}) or {}
    if z_values is not None:
        if conditions is not None:
            raise ValueError("head_on_diversity: give z_values or conditions, not both (z_values=[0, 1] is "
                             "conditions=[{'latent': 0}, {'latent': 1}]).")
        z_values = list(z_values)
        if not z_values:
            raise ValueError("z_values must name at least one code.")
        if not n_codes:
            raise ValueError("this crowd has no latent codes; pass z_values=None.")
        bad = [z for z in z_values if isinstance(z, bool) or not isinstance(z, int) or not 0 <= z < n_codes]
        if bad:
            raise ValueError(f"z_values {bad} are not codes in [0, {n_codes - 1}].")
        conditions = [{"latent": z} for z in z_values]
    if conditions is None:
        conditions = default_conditions(crowd)
    if isinstance(conditions, Mapping):
        raise ValueError("head_on_diversity: conditions must be a list of condition dicts, e.g. "
                         "[{'reward_weights': [1.0, 0.2]}, {'reward_weights': [0.2, 1.0]}].")
    conditions = list(conditions)
    if not conditions:
        raise ValueError("head_on_diversity: conditions must hold at least one condition dict ({} for none).")
    known = (["latent"] if n_codes else []) + sorted(spaces)
    checked, labels = [], set()
    for index, raw in enumerate(conditions):
        where = f"head_on_diversity: condition #{index} {raw!r}"
        if not isinstance(raw, Mapping):
            raise ValueError(f"{where}: not a dict of condition values, e.g. {{'reward_weights': [1.0, 0.2]}}.")
        raw = dict(raw)
        label = raw.pop("label", None)
        if label is not None and (not isinstance(label, str) or not label):
            raise ValueError(f"{where}: its label must be a non-empty string, got {label!r}.")
        values: dict[str, torch.Tensor] = {}
        for name, value in raw.items():
            if name not in known:
                raise ValueError(f"{where}: {name!r} is not an input of this crowd; it reads {known}.")
            if name == "latent":
                code = torch.as_tensor(value)
                if code.is_floating_point() or code.dtype == torch.bool or code.ndim > 1 \
                        or (code.ndim == 1 and code.shape[0] != n_humans) or bool((code < 0).any()) \
                        or bool((code >= n_codes).any()):
                    raise ValueError(f"{where}: 'latent' must be a code in [0, {n_codes - 1}] or {n_humans} such "
                                     f"codes, got {value!r}.")
                values[name] = code.long().expand(n_humans).clone()
            else:
                try:
                    checked_value = spaces[name].check(value, n_humans)
                except ValueError as err:
                    raise ValueError(f"{where}: {err}") from None
                values[name] = checked_value.expand(n_humans, spaces[name].size).clone()
        label = label or _condition_label(raw, spaces)
        if label in labels:
            raise ValueError(f"{where}: label {label!r} is used twice; give the conditions distinct 'label's.")
        labels.add(label)
        plain = {name: torch.as_tensor(value).long().tolist() if name == "latent"
                 else torch.as_tensor(value, dtype=torch.float64).tolist() for name, value in raw.items()}
        checked.append((label, plain, values))
    return checked


def head_on_diversity(crowd, z_values: Sequence[int] | None = None, samples: int = 20, seed: int = 0,
                      figure: str | os.PathLike | None = None, half_distance: float = 1.5, device="cpu", *,
                      conditions: Sequence[Mapping[str, Any]] | None = None,
                      trajectories: bool = False) -> dict[str, Any]:
    """Two humans walking head-on at each other, both with the same condition: passing side, clearance, speed.

    A :class:`~torchrl_crowd.scenarios.Replay` in the open 3.5 m workspace (no walls): human 0
    starts at ``(−half_distance, 0)`` facing +x with its goal at ``(half_distance, 0)``, human 1
    the mirror image; ``samples`` crossings per condition, with preferred speeds drawn uniformly
    from the env's human range (seeded) and actions sampled from the policy. All conditions ×
    samples run as one env batch. A condition is a dict of the values :class:`~torchrl_crowd.crowds.LearnedCrowd`
    takes (``condition=`` of :meth:`~torchrl_crowd.crowds.LearnedCrowd.load`), given to both humans
    (``[K]``) or one row per human (``[2, K]``): ``{"latent": z}`` (a code), ``{"reward_weights":
    [w_g, w_ca]}`` (CCP), ``{"speed": [v_pref, v_max]}`` (P-RL: the env's speed limit of the two
    humans is set to ``v_max``, as in training), an optional ``"label"``; what a condition leaves
    out the crowd draws from its training distribution; ``{}`` fixes nothing.

    Measured on positions, per crossing: the winding angle λ of the pair
    (:func:`~torchrl_crowd.eval.winding_angle`, over the steps where both walk) — ``λ ≥ π/2`` is a
    pass with both keeping right, ``λ ≤ −π/2`` both keeping left, anything smaller no pass (a
    collision or a stall) — and the clearance, the minimum surface-to-surface separation (m); per
    walking step (a human in its episode) the speed ``|Δp| / dt``, and its ratio to the human's
    preferred speed (the P-RL condition's ``v_pref``, else the env's ``v_pref``, the speed that
    scales the policy's action).

    Args:
        crowd: a :class:`~torchrl_crowd.crowds.LearnedCrowd` (or a rule-based crowd model).
        z_values: codes to compare, the older spelling of ``conditions=[{"latent": z}, …]`` (the same numbers).
        samples: crossings per condition (>= 1).
        seed: seeds the speeds and the action sampling.
        figure: PNG path of the trajectories, one panel per condition (``None``: no figure).
        half_distance: half the start-to-start distance (m), in (0.5, 1.75].
        device: env / network device.
        conditions: the condition dicts to compare; ``None``: :func:`default_conditions` (every
            code; CCP's four weight sets; P-RL's three speed ratios; ``[{}]`` for a crowd without
            condition inputs).
        trajectories: also return the crossings' positions (tensors, not JSON data).

    Returns:
        ``per_condition``: ``{label: {"right", "left", "none" (counts), "right_fraction",
        "left_fraction", "none_fraction", "winding_mean", "min_separation_mean",
        "min_separation_min" (clearance, m), "success" (both reached, no collision),
        "collision", "speed_median" (m/s), "speed_ratio_median" (speed / v_pref),
        "preferred_speed_mean" (m/s), "condition"}}`` (labels such as ``"z=0"``,
        ``"w_g=1, w_ca=0.2"``, ``"v_pref=0.85, v_max=1"``, ``"none"``); ``per_z``: the same rows
        keyed by code (or ``"none"`` for ``[{}]``) when every condition is a single code;
        ``side_spread`` (max − min of ``right_fraction``), ``clearance_spread`` (of
        ``min_separation_mean``, m) and ``speed_spread`` (of ``speed_ratio_median``) over the
        conditions say how much the condition changes the encounter; ``kind``
        (:func:`condition_kind`), ``samples``, ``seed``, ``half_distance``, ``figure`` (path or
        ``None``), ``wall_s``; with ``trajectories``: ``{label: {"position" [S, T+1, 2, 2],
        "walking" [S, T+1, 2], "goal" [S, 2, 2], "radius" [S, 2]}}``.

    Raises:
        ValueError: a bad condition (the message names it and its entry), z_values and conditions
            both, ``samples < 1`` or a bad ``half_distance``.

    Example:
        >>> from torchrl_crowd.crowds import LearnedCrowd
        >>> crowd = LearnedCrowd.load("ccp/square_cross", seed=0)  # doctest: +SKIP
        >>> conditions = [{"reward_weights": [1.0, 0.2]}, {"reward_weights": [0.2, 1.0], "label": "cautious"}]
        >>> result = head_on_diversity(crowd, conditions=conditions)  # doctest: +SKIP
        >>> sorted(result["per_condition"])  # doctest: +SKIP
        ['cautious', 'w_g=1, w_ca=0.2']
    """
    from torchrl_crowd.envs import CrowdEnv
    from torchrl_crowd.eval.metrics import winding_angle
    from torchrl_crowd.scenarios import Replay

    _check_count("samples", samples, 1)
    if not (0.5 < float(half_distance) <= 1.75):
        raise ValueError(f"half_distance must be in (0.5, 1.75] m (inside the 3.5 m workspace), got {half_distance!r}.")
    checked = _head_on_conditions(crowd, conditions, z_values, n_humans=2)
    start_time = time.perf_counter()
    options = _env_options(crowd)
    options.pop("scenario_kwargs", None)
    speeds = options.pop("human_v_pref", (0.9, 1.3))  # CrowdEnv's default range
    low, high = (float(speeds), float(speeds)) if isinstance(speeds, (int, float)) else map(float, speeds)
    radius = float(options.pop("radius", 0.3))
    E = len(checked) * samples
    generator = torch.Generator().manual_seed(seed)
    v_pref = low + (high - low) * torch.rand(E, 2, generator=generator)
    # every condition value as one [E, 2, ...] tensor (rows of a condition that lacks it: zeros, unused)
    fixed: dict[tuple[str, ...], tuple[torch.Tensor, torch.Tensor]] = {}
    for name in sorted({name for _, _, values in checked for name in values}):
        given = torch.tensor([name in values for _, _, values in checked])
        template = next(values[name] for _, _, values in checked if name in values)
        stacked = torch.stack([values.get(name, torch.zeros_like(template)) for _, _, values in checked])
        value, rows = stacked.repeat_interleave(samples, 0), given.repeat_interleave(samples)
        key = (_H, "crowd_latent") if name == "latent" else (_H, "crowd_condition", name)
        fixed[key] = (value, rows)
        if name == "speed":  # P-RL's speed limit v_max is the env's v_pref (its action scale), as in training
            v_pref = torch.where(rows.unsqueeze(-1), value[..., 1], v_pref)
    starts = torch.tensor([[-half_distance, 0.0], [half_distance, 0.0]]).expand(E, 2, 2)
    scenario = Replay(starts=starts, goals=starts.flip(1), headings=torch.tensor([0.0, math.pi]).expand(E, 2),
                      v_pref=v_pref, radii=torch.full((E, 2), radius))
    with _Seeded(seed, device, crowd):
        env = CrowdEnv(scenario, num_envs=E, n_humans=2, robot=False, device=device, seed=seed,
                       learning_groups=("humans",), **options)
        run = _run_episodes(crowd, env, None, fixed=fixed)
    position = run["position"]  # [E, T+1, 2, 2]
    walking = torch.cat([run["present"].unsqueeze(1), run["live"]], 1)  # [E, T+1, 2]: positions each human walked to
    valid = walking.all(-1)  # both walk: [E, T+1]
    winding = winding_angle(position[:, :, 0], position[:, :, 1], valid)
    gap = (position[:, :, 0] - position[:, :, 1]).norm(dim=-1) - run["radius"].sum(-1, keepdim=True)
    min_sep = torch.where(valid, gap, torch.full_like(gap, math.inf)).min(1).values
    both_success = run["success"].all(-1)
    any_collision = run["collision"].any(-1)
    speed = (position[:, 1:] - position[:, :-1]).norm(dim=-1) / env.dt  # [E, T, 2] m/s of each step
    ratio = speed / run["preferred_speed"].unsqueeze(1).clamp_min(1e-6)
    per_condition, paths = {}, {}
    for index, (label, plain, _) in enumerate(checked):
        rows = slice(index * samples, (index + 1) * samples)
        lam = torch.nan_to_num(winding[rows], nan=0.0)
        right, left = int((lam >= math.pi / 2).sum()), int((lam <= -math.pi / 2).sum())
        live = run["live"][rows]
        per_condition[label] = {
            "right": right, "left": left, "none": samples - right - left, "right_fraction": right / samples,
            "winding_mean": float(lam.mean()), "min_separation_mean": float(min_sep[rows].mean()),
            "min_separation_min": float(min_sep[rows].min()),
            "success": float(both_success[rows].float().mean()), "collision": float(any_collision[rows].float().mean()),
            "left_fraction": left / samples, "none_fraction": (samples - right - left) / samples,
            "speed_median": float(speed[rows][live].quantile(0.5)),
            "speed_ratio_median": float(ratio[rows][live].quantile(0.5)),
            "preferred_speed_mean": float(run["preferred_speed"][rows].mean()),
            "condition": plain,
        }
        paths[label] = {"position": position[rows].cpu(), "walking": walking[rows].cpu(),
                        "goal": run["goal"][rows].cpu(), "radius": run["radius"][rows].cpu()}

    def spread(key):
        values = [row[key] for row in per_condition.values()]
        return max(values) - min(values)

    result = {"kind": condition_kind(crowd), "per_condition": per_condition}
    codes = [plain.get("latent") for _, plain, _ in checked]
    if all(set(plain) == {"latent"} and isinstance(plain["latent"], int) for _, plain, _ in checked) \
            and len(set(codes)) == len(codes):
        result["per_z"] = {code: per_condition[label] for code, (label, _, _) in zip(codes, checked)}
    elif len(checked) == 1 and not checked[0][1]:
        result["per_z"] = {"none": per_condition[checked[0][0]]}
    result.update({"side_spread": spread("right_fraction"), "clearance_spread": spread("min_separation_mean"),
                   "speed_spread": spread("speed_ratio_median"), "samples": samples, "seed": seed,
                   "half_distance": float(half_distance), "figure": None})
    if figure is not None:
        from torchrl_crowd.eval.figures import plot_head_on

        result["figure"] = str(plot_head_on({"": dict(result, trajectories=paths)}, figure,
                                            title="head-on crossing, both humans with the same condition "
                                                  "(green starts left, blue right)"))
    result["wall_s"] = time.perf_counter() - start_time
    if trajectories:
        result["trajectories"] = paths
    return result
