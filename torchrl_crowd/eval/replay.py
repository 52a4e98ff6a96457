"""The k-sample replay protocol: re-enact real interaction episodes with a crowd model.

Every episode is simulated ``k`` times (``k = 20`` in the paper) from the real starts, goals,
headings and preferred speeds; all ``E × k`` runs are one batched
:class:`~torchrl_crowd.envs.CrowdEnv` built on :class:`~torchrl_crowd.scenarios.Replay` (run
``b = e·k + s`` plays sample ``s`` of episode ``e``). Padding slots of episodes with fewer people
are inactive agents. The simulation steps at ``sim_dt`` (a divisor of the episodes' ``dt``) and
is read back at the real time stamps.

Truncation at the real arrival: simulated human ``a`` of episode ``e`` is evaluated up to the
step at which the real person reached its goal (``episodes.arrival_steps``); the run ends when
every real person of the episode has arrived. A simulated human that reaches its goal earlier
waits there; one that collides stops and leaves the scene (the env's ``on_done="leave"``).

Stateful crowd models (a latent ``z``, a recurrent state; see
:class:`~torchrl_crowd.crowds.CrowdModel`) get :meth:`~torchrl_crowd.crowds.CrowdModel.reset`
once for all runs, so a learned crowd draws its ``z`` per human and per run. Rule-based crowds
read only the ``"world"`` state, so the env skips ray casting for them (``scans=False``).

Only the work that can change a metric is done (``fast=True``, the default): a run stops (its env
is truncated) once every real person of its episode has arrived, and only the humans still
walking are ray cast (``CrowdEnv(scan_done=False)``); a :class:`~torchrl_crowd.crowds.LearnedCrowd`
runs its networks on those humans only. Nothing evaluated changes: the positions, collisions
and arrivals up to each real arrival are those of ``fast=False`` (the reference loop, every run
to the longest episode, every agent scanned), up to float rounding. Positions after a run's last
real arrival (never evaluated) stay where the run stopped. Small ops on a machine whose cores are
busy run far faster on one thread than on several (``num_threads``).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase

from torchrl_crowd.data.interactions import InteractionEpisodes
from torchrl_crowd.sim.geometry import swept_disc_contacts

__all__ = ["ReplayResult", "replay_episodes", "model_needs_scans"]


@dataclass
class ReplayResult:
    """Simulated trajectories of ``E`` episodes × ``K`` samples.

    Attributes:
        positions: ``[E, K, T, A, 2]`` simulated positions at the real time stamps (m), in the
            episodes' frame; ``T`` and ``A`` as in ``episodes``.
        valid: ``[E, T, A]`` the steps that are evaluated (``episodes.valid``: a real person
            before its real arrival).
        collisions: ``[E, K]`` int64 human–human contact onsets before the real arrivals, counted
            at every simulation step with the env's own test: overlap at the end of the step or during
            it (closest approach, :func:`~torchrl_crowd.sim.geometry.swept_disc_contacts`).
        collided: ``[E, K, A]`` bool, the simulated human collided (human or wall) before its
            real arrival.
        reached_goal: ``[E, K, A]`` bool, the simulated human reached its goal before its real arrival.
        episodes: the replayed episodes.
        samples: ``K``.
        sim_dt: simulation step (s).
        sim_steps: simulation steps run.
        wall_time: seconds spent in the simulation loop.
        cpu_time: CPU seconds of this process in the loop (all threads): on a shared machine a
            better measure of the work than ``wall_time``.
    """

    positions: torch.Tensor
    valid: torch.Tensor
    collisions: torch.Tensor
    collided: torch.Tensor
    reached_goal: torch.Tensor
    episodes: InteractionEpisodes
    samples: int
    sim_dt: float
    sim_steps: int
    wall_time: float
    cpu_time: float = math.nan


def model_needs_scans(crowd_model) -> bool:
    """Whether a crowd model reads the env's scans (learned crowds do, rule-based ones do not)."""
    for key in getattr(crowd_model, "in_keys", []):
        key = (key,) if isinstance(key, str) else tuple(key)
        if "observation" in key or "scan" in key or "scan_stack" in key:
            return True
    return False


def _initial_velocities(episodes) -> torch.Tensor:
    """``[E, A, 2]`` velocity of each real person over its first recorded step (m/s; 0 for padding),
    so the simulated people start walking as the real ones do instead of from rest."""
    if episodes.positions.shape[1] < 2:
        return torch.zeros_like(episodes.starts)
    first_step = (episodes.positions[:, 1] - episodes.positions[:, 0]) / episodes.dt
    moving = (episodes.valid[:, 0] & episodes.valid[:, 1]).unsqueeze(-1)
    return torch.where(moving, first_step, torch.zeros_like(first_step))


def replay_episodes(
    episodes: InteractionEpisodes,
    crowd_model,
    samples: int = 20,
    *,
    sim_dt: float = 0.1,
    device: torch.device | str = "cpu",
    seed: int = 0,
    scans: bool | None = None,
    goal_tolerance: float = 0.1,
    env_kwargs: dict | None = None,
    progress: bool = False,
    fast: bool = True,
    num_threads: int | None = None,
) -> ReplayResult:
    """Simulate every episode ``samples`` times with ``crowd_model`` in one batched env.

    Args:
        episodes: from :func:`~torchrl_crowd.data.extract_interactions`.
        crowd_model: a crowd policy (reads the env's TensorDict, writes ``("humans", "action")``).
        samples: ``K``, runs per episode (>= 1).
        sim_dt: simulation step (s); ``episodes.dt`` must be an integer multiple of it.
        device: torch device of the env and the results.
        seed: seeds the env and the model's sampling (``z``, stochastic actions); the caller's
            global RNG state is restored afterwards.
        scans: cast depth scans; ``None`` decides from the model (:func:`model_needs_scans`).
        goal_tolerance: a simulated human has arrived when its centre is this close to its goal
            (m). Smaller than the env's training default (0.3 m): a human stopping short of its
            goal would add up to this much to every FDE.
        env_kwargs: extra :class:`~torchrl_crowd.envs.CrowdEnv` options (e.g. ``omega_max``,
            ``human_fov_deg``). By default the env takes the model's ``kinematics`` and, for a
            learned crowd, the ``n_rays`` / ``max_range`` / kinematics / env kwargs of its recipe.
        progress: print the progress of the simulation loop.
        fast: stop every run at its episode's last real arrival and scan only walking humans (see
            the module docstring); ``False`` is the reference loop (same metrics, more work).
        num_threads: torch intra-op threads during the loop (restored afterwards); ``None`` keeps the
            caller's setting.

    Returns:
        :class:`ReplayResult`.

    Raises:
        ValueError: on an empty episode set, ``samples < 1``, or a ``sim_dt`` that does not divide
            ``episodes.dt``.
    """
    from torchrl_crowd.envs import CrowdEnv  # the env layer sits above data
    from torchrl_crowd.scenarios import Replay

    if len(episodes) == 0:
        raise ValueError("replay_episodes: no episodes to replay (extract_interactions found none?)")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise ValueError(f"replay_episodes: samples must be a positive int, got {samples!r}")
    if not (sim_dt > 0 and math.isfinite(sim_dt)):
        raise ValueError(f"replay_episodes: sim_dt must be a positive number of seconds, got {sim_dt}")
    substeps = episodes.dt / sim_dt
    if abs(substeps - round(substeps)) > 1e-6 or round(substeps) < 1:
        raise ValueError(f"replay_episodes: episodes.dt = {episodes.dt} s is not an integer multiple of sim_dt = {sim_dt} s")
    substeps = int(round(substeps))
    env_kwargs = dict(env_kwargs or {})
    for reserved in _RESERVED:
        if reserved in env_kwargs:
            raise ValueError(f"replay_episodes: env_kwargs may not set {reserved!r}; it is fixed by the replay protocol")
    if scans is None:
        scans = model_needs_scans(crowd_model)
    env_kwargs = {**_model_env_options(crowd_model, sim_dt), **env_kwargs}

    episodes = episodes.to(device)
    n_episodes, n_agents = len(episodes), episodes.num_agents
    n_runs = n_episodes * samples
    per_run = lambda tensor: tensor.repeat_interleave(samples, dim=0)  # noqa: E731  run b = e*K + s
    scenario = Replay(per_run(episodes.starts), per_run(episodes.goals), per_run(episodes.headings),
                      per_run(episodes.v_pref), per_run(episodes.radii), walls=None, robot=False,
                      active=per_run(episodes.active), velocities=per_run(_initial_velocities(episodes)))
    data_steps = int(episodes.episode_steps.max())
    sim_steps = data_steps * substeps
    # sim step s is evaluated for an agent while s·sim_dt <= its real arrival time
    arrival_sim_step = per_run(torch.where(episodes.active, episodes.arrival_steps * substeps,
                                           torch.full_like(episodes.arrival_steps, -1)))  # [B, A]
    if fast:  # every run ends (truncated) after the step of its last real arrival
        time_limit = arrival_sim_step.amax(-1).clamp_min(1).double().cpu() * sim_dt
        options = {"scan_done": False} if scans else {}
    else:
        time_limit, options = (sim_steps + 1) * sim_dt, {}
    env = CrowdEnv(scenario, num_envs=n_runs, n_humans=n_agents, robot=False, device=device, seed=seed,
                   dt=sim_dt, time_limit=time_limit, scans=bool(scans), goal_tolerance=goal_tolerance,
                   **options, **env_kwargs)

    radii = per_run(episodes.radii)
    upper_pair = torch.triu(torch.ones(n_agents, n_agents, dtype=torch.bool, device=device), diagonal=1)

    collisions = torch.zeros(n_runs, dtype=torch.long, device=device)
    collided = torch.zeros(n_runs, n_agents, dtype=torch.bool, device=device)
    reached = torch.zeros(n_runs, n_agents, dtype=torch.bool, device=device)
    in_contact = torch.zeros(n_runs, n_agents, n_agents, dtype=torch.bool, device=device)
    state_keys = list(getattr(crowd_model, "state_keys", ()))

    threads = torch.get_num_threads()
    if num_threads is not None:
        torch.set_num_threads(int(num_threads))
    started, cpu_started = time.perf_counter(), time.process_time()
    torch_device = torch.device(device)
    # restore the caller's RNG afterwards, on the CPU and on the env's accelerator if any
    rng_devices = [torch_device.index or 0] if torch_device.type == "cuda" else []
    try:
        with torch.random.fork_rng(devices=rng_devices), torch.inference_mode():
            torch.manual_seed(seed)
            td = env.reset()
            if hasattr(crowd_model, "reset"):
                reset_td = crowd_model.reset(td, torch.ones(n_runs, dtype=torch.bool, device=device))
                td = td if reset_td is None else reset_td
            recorded = [td.get(("world", "position")).clone()]
            for step in range(1, sim_steps + 1):
                moving_before = td.get(("world", "active")) & ~td.get(("world", "done"))
                td = crowd_model(td)
                td = env.step(td)
                after = td.get("next")
                evaluated = step <= arrival_sim_step  # [B, A]
                position = after.get(("world", "position"))
                # the env's test: overlap at the end of the step or during it (closest approach)
                contact, _ = swept_disc_contacts(td.get(("world", "position")), position, radii,
                                                 moving_before & evaluated)
                contact = contact & upper_pair
                collisions += (contact & ~in_contact).sum((-2, -1))
                in_contact = contact
                collided |= after.get(("humans", "info", "collided")).squeeze(-1) & evaluated
                reached |= after.get(("humans", "info", "reached_goal")).squeeze(-1) & evaluated
                td = _next_step(td, state_keys)
                if step % substeps == 0:
                    recorded.append(position.clone())
                if progress and (step % max(1, sim_steps // 10) == 0 or step == sim_steps):
                    print(f"replay: step {step}/{sim_steps} ({n_runs} runs, {time.perf_counter() - started:.1f} s)",
                          flush=True)
    finally:
        torch.set_num_threads(threads)
    wall_time, cpu_time = time.perf_counter() - started, time.process_time() - cpu_started

    positions = torch.stack(recorded, dim=1)  # [B, T_sim, A, 2]
    n_steps = episodes.num_steps
    if positions.shape[1] < n_steps:  # episodes padded in time beyond their last arrival
        positions = torch.cat([positions, positions[:, -1:].expand(-1, n_steps - positions.shape[1], -1, -1)], dim=1)
    positions = positions[:, :n_steps].reshape(n_episodes, samples, n_steps, n_agents, 2)
    return ReplayResult(
        positions=positions,
        valid=episodes.valid,
        collisions=collisions.view(n_episodes, samples),
        collided=collided.view(n_episodes, samples, n_agents),
        reached_goal=reached.view(n_episodes, samples, n_agents),
        episodes=episodes,
        samples=samples,
        sim_dt=float(sim_dt),
        sim_steps=sim_steps,
        wall_time=wall_time,
        cpu_time=cpu_time,
    )


_RESERVED = ("scenario", "num_envs", "n_humans", "robot", "device", "seed", "dt", "time_limit", "scans", "goal_tolerance",
             "learning_groups", "on_done", "scan_done")


def _model_env_options(crowd_model, sim_dt: float) -> dict:
    """Env options a model needs: its kinematics, and for a learned crowd the sensing it was trained with."""
    options = {}
    kinematics = getattr(crowd_model, "kinematics", None)
    if kinematics is not None:
        options["human_kinematics"] = kinematics
    recipe = getattr(crowd_model, "recipe", None)
    env_cfg = recipe.get("env") if isinstance(recipe, dict) else None
    if isinstance(env_cfg, dict):
        trained_dt = env_cfg.get("dt")
        if trained_dt is not None and abs(float(trained_dt) - sim_dt) > 1e-9:
            raise ValueError(f"replay_episodes: the crowd model was trained with dt = {trained_dt} s; "
                             f"replay it with sim_dt={trained_dt} (got {sim_dt})")
        for key in ("n_rays", "max_range", "human_kinematics"):
            if key in env_cfg:
                options[key] = env_cfg[key]
        for key, value in (env_cfg.get("kwargs") or {}).items():
            if key not in _RESERVED:
                options[key] = value
    return options


def _next_step(stepped: TensorDictBase, state_keys: list) -> TensorDictBase:
    """Root of the next step: the env's ``"next"`` output plus the model's state.

    The model may write its state at the root (read back before the step) or under ``"next"``
    (the TorchRL convention for recurrent modules); either is carried over. Nothing else of the
    previous root is needed by a crowd model, so this skips ``step_mdp``'s copy of it.
    """
    nxt = stepped.get("next")
    for key in state_keys:
        key = (key,) if isinstance(key, str) else tuple(key)
        if key in nxt.keys(include_nested=True):
            continue
        value = stepped.get(key, None)
        if value is not None:
            nxt.set(key, value)
    return nxt
