"""``CrowdEnv``: a batched crowd-navigation environment as a TorchRL ``EnvBase``.

Humans and an optional robot are discs with unicycle kinematics in a room of wall segments. Every
step is one tensor program over ``[B, A]`` (no Python loop over envs or agents): integrate,
detect collisions and goals, compute the reward of the paper's eq. (1)–(2), cast the depth scans.
The key layout is documented in ``docs/tensordict.md``.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Composite
from torchrl.envs import EnvBase

from .. import scenarios as scenario_lib
from ..sim.geometry import cast_rays, _cast_chunk, pairwise_surface_distance, point_segment_distance, ray_offsets, wrap_angle
from ..sim.compile import MaybeCompiled, check_compile_choice
from .physics import REWARD_COLUMNS, StepConfig, advance, move, resolve
from .specs import INFO_FLOAT_KEYS, OBSERVATION_MODES, done_spec, group_action_spec, group_observation_spec, world_spec

__all__ = ["CrowdEnv", "RewardParams", "REWARD_TERMS", "REWARD_WEIGHT_TERMS"]

ON_DONE = ("leave", "stop", "new_goal")
GROUPS = ("humans", "robot")
#: ``compile_raycast="auto"`` compiles the ray cast from this many rays per step (B × scanning agents ×
#: n_rays; 64 envs of 6 agents with 720 rays): below it, compilation (seconds) outweighs the gain.
AUTO_COMPILE_MIN_RAYS = 64 * 6 * 720
#: ``compile_collisions="auto"`` compiles the end-of-step distances (agent–wall, agent–agent) from this many
#: agents per step (B × A; the measured gain, ``docs/benchmarks.md``, grows from there)
AUTO_COMPILE_MIN_AGENTS = 4096
#: ``compile_step="auto"`` compiles the whole physics step from this many agents per step (B × A)
AUTO_COMPILE_STEP_MIN_AGENTS = 4096
#: the terms of eq. (1)–(2), in the order of ``(G, "info", "reward_<term>")``
REWARD_TERMS = ("goal", "collision", "progress", "discomfort")
#: which terms each entry of a per-agent ``(G, "condition", "reward_weights")`` scales: CCP's
#: goal-seeking weight w_g (goal + progress) and collision-avoidance weight w_ca (collision + discomfort)
REWARD_WEIGHT_TERMS = (("goal", "progress"), ("collision", "discomfort"))


@dataclass(frozen=True)
class RewardParams:
    """Parameters ``[r_g, r_c, d_comf, α1, α2]`` of eq. (1)–(2), and an optional time cost ``c_t``.

    ``r = r_g`` on reaching the goal, ``r_c`` on a collision, else ``α1·(d_g(t−1) − d_g(t)) + α2·r_d``
    with ``r_d = d_min − d_comf`` when the surface distance ``d_min`` to the nearest other agent is
    below ``d_comf`` (else 0).

    ``time_penalty`` ``c_t`` (per second, default 0: the paper's reward, whose only time preference
    is the discount) subtracts ``c_t·dt`` on every such walking step; it is part of the
    ``progress`` term (``(G, "info", "reward_progress")``), so CCP's ``w_g`` scales it too.

    ``turn_penalty`` ``c_ω`` (per radian, default 0: not in the paper) subtracts ``c_ω·|Δθ|`` on every
    such step, ``Δθ`` the step's heading change: an effort cost on turning, so that walking straight
    is worth more than an equally long arc (the paper's reward pays the same for both). It is part of
    the ``progress`` term as well. Its cost grows with the exploration noise of a sampled turn rate
    (every step's random turn is paid), which ``detour_penalty`` avoids.

    ``detour_penalty`` ``c_p`` (per metre, default 0: not in the paper) subtracts
    ``c_p·(|Δp| − Δd_g)`` on every such step: the length of the step beyond the progress it made
    towards the goal (≥ 0 by the triangle inequality). Summed over an episode it is ``c_p`` times the
    walked path beyond the straight line — an effort cost of the extra path (the progress term
    telescopes, so a detour costs nothing there once the goal is reached). A step a small angle ``ε``
    off the goal line costs ``c_p·|Δp|·ε²/2``: second order in heading noise. Part of the ``progress``
    term as well.
    """

    goal: float = 10.0
    collision: float = -20.0
    comfort_distance: float = 0.0
    progress_weight: float = 2.0
    discomfort_weight: float = 0.0
    time_penalty: float = 0.0
    turn_penalty: float = 0.0
    detour_penalty: float = 0.0

    @classmethod
    def make(cls, value) -> "RewardParams":
        """From a ``RewardParams``, a ``[r_g, r_c, d_comf, α1, α2]`` sequence (optionally followed by
        ``c_t``, ``c_ω`` and ``c_p``), or a dict of fields."""
        if isinstance(value, RewardParams):
            params = value
        elif isinstance(value, dict):
            params = cls(**value)
        else:
            values = list(value)
            if len(values) not in (5, 6, 7, 8):
                raise ValueError(f"reward parameters are [r_g, r_c, d_comf, alpha1, alpha2] (and optionally the "
                                 f"time penalty c_t, the turn penalty c_omega and the detour penalty c_p), got {values}")
            params = cls(*map(float, values))
        for name, val in vars(params).items():
            if not math.isfinite(val):
                raise ValueError(f"reward parameter {name} must be finite, got {val}")
        if params.comfort_distance < 0:
            raise ValueError(f"comfort_distance (d_comf) must be >= 0, got {params.comfort_distance}")
        if params.time_penalty < 0:
            raise ValueError(f"time_penalty (c_t, per second) must be >= 0, got {params.time_penalty}")
        if params.turn_penalty < 0:
            raise ValueError(f"turn_penalty (c_omega, per radian) must be >= 0, got {params.turn_penalty}")
        if params.detour_penalty < 0:
            raise ValueError(f"detour_penalty (c_p, per metre) must be >= 0, got {params.detour_penalty}")
        return params


#: paper § III-B
ROBOT_REWARD = RewardParams(10.0, -20.0, 1.0, 2.0, 0.2)
HUMAN_REWARD = RewardParams(10.0, -20.0, 0.0, 2.0, 0.0)


def _td(entries: dict, batch_size: tuple, device) -> TensorDict:
    """A TensorDict of tensors this env built itself (right device and shapes): skips validation,
    which costs more than the whole step at small batch sizes."""
    return TensorDict._new_unsafe(entries, batch_size=torch.Size(batch_size), device=device)


def _weight_terms(value) -> tuple[tuple[str, ...], ...]:
    groups = tuple(tuple(terms) for terms in value)
    named = [t for terms in groups for t in terms]
    unknown = [t for t in named if t not in REWARD_TERMS]
    if not groups or any(not terms for terms in groups) or unknown or len(set(named)) != len(named):
        raise ValueError(f"reward_weight_terms must be non-empty groups of distinct terms from {list(REWARD_TERMS)}, "
                         f"each term in at most one group; got {[list(t) for t in groups]}")
    return groups


def _strict_int(name: str, value):
    """``value`` as a Python int when it is an integer (int, NumPy or 0-d tensor integer); ``None`` passes.

    Bools and non-integral numbers (``True``, ``1.7``) are refused rather than silently converted.
    """
    if value is None:
        return None
    if isinstance(value, torch.Tensor) and value.ndim == 0 and not value.is_floating_point() \
            and value.dtype != torch.bool:
        return int(value)
    if type(value).__module__ == "numpy" and hasattr(value, "dtype") and value.dtype.kind in "iu":
        return int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name} must be an integer, got {value!r} ({type(value).__name__})")
    return value


def device_problem(device, runs_what: str = "CrowdEnv runs") -> tuple[torch.device | None, str]:
    """``(torch.device, "")`` for a device present on this machine, else ``(device or None, what is wrong)``.

    The problem is phrased to follow the quoted value (``" is not a torch device"``, ``", but CUDA is not
    available on this machine"`` …), so each caller names its own key and fix around it.
    """
    try:
        resolved = torch.device(device)
    except (RuntimeError, TypeError):
        return None, " is not a torch device"
    if resolved.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            return resolved, ", but CUDA is not available on this machine"
        if resolved.index is not None and resolved.index >= count:
            return resolved, f", but this machine has {count} CUDA device(s) (cuda:0 ... cuda:{count - 1})"
    elif resolved.type == "mps" and not torch.backends.mps.is_available():
        return resolved, ", but MPS is not available on this machine"
    elif resolved.type not in ("cpu", "cuda", "mps"):
        return resolved, f": {runs_what} on cpu, cuda or mps"
    return resolved, ""


def _check_device(device) -> torch.device:
    """``device`` as a ``torch.device`` that exists on this machine; ``ValueError`` naming it otherwise."""
    resolved, problem = device_problem(device)
    if problem:
        raise ValueError(f"device={device!r}{problem}. Fix: use device='cpu' (or an available 'cuda:N').")
    return resolved


def _range(value, what: str) -> tuple[float, float]:
    low, high = (value, value) if isinstance(value, (int, float)) else tuple(map(float, value))
    if not (math.isfinite(low) and math.isfinite(high)) or low <= 0 or high < low:
        raise ValueError(f"{what} must be a positive number or a range (low, high) with 0 < low <= high, got {value}")
    return float(low), float(high)


#: root keys of the env's TensorDicts a group key must not shadow
_ROOT_KEYS = ("world", "done", "terminated", "truncated", "next", "collector", "_reset", "_step")


def _group_keys(value, groups: Sequence[str]) -> dict[str, str]:
    """``{group: TensorDict key}`` for every group of the env, from a partial renaming ``value``."""
    value = {} if value is None else value
    if not isinstance(value, dict):
        raise ValueError(f"group_keys must be a dict {{group: key}}, e.g. {{'humans': 'agents'}}, got {value!r}")
    unknown = [g for g in value if g not in groups]
    if unknown:
        raise ValueError(f"group_keys: unknown group(s) {unknown}; this env has groups {list(groups)}")
    keys = {g: value.get(g, g) for g in groups}
    for group, key in keys.items():
        if not isinstance(key, str) or not key or key in _ROOT_KEYS:
            raise ValueError(f"group_keys[{group!r}] must be a non-empty string other than {list(_ROOT_KEYS)}, "
                             f"got {key!r}")
    if len(set(keys.values())) != len(keys):
        raise ValueError(f"group_keys must give every group its own key, got {keys}")
    return keys


class CrowdEnv(EnvBase):
    """Batched crowd navigation: ``"humans"`` ``[B, H]`` and an optional ``"robot"`` ``[B, 1]``.

    Args:
        scenario: a scenario name (``"circle_cross"``, ``"square_cross"``, ``"open_room"``) or a
            :class:`~torchrl_crowd.scenarios.Scenario` object (``Room``, ``Replay`` …).
        num_envs: batch size ``B`` (a ``Replay`` scenario needs ``B`` = its number of episodes).
        n_humans: number of humans ``H``; ``None`` takes the scenario's default.
        robot: add the robot (360° scan, robot reward parameters) as the last agent.
        device: torch device of every tensor.
        seed: seed of the env's generator (``None``: a random seed).
        n_rays: rays per scan (720 in the paper).
        max_range: scan range in metres; ranges are clipped to it.
        human_fov_deg, robot_fov_deg: fields of view in degrees (110 and 360 in the paper).
        dt: integration step (s). time_limit: episode length (s), truncation after it; a ``[B]``
            sequence or tensor gives every env its own (a replay of real episodes of different
            lengths stops each one at its end); :attr:`time_limit` is then the longest.
        radius: disc radius of agents (m) when the scenario does not give radii.
        human_v_pref, robot_v_pref: preferred speed (m/s), a number or a range drawn uniformly per
            agent at each reset.
        omega_max: largest turn rate (rad/s) for the normalised action ``ω ∈ [−1, 1]``.
        goal_tolerance: an agent reached its goal when its centre is closer than this (m).
        human_reward, robot_reward: ``[r_g, r_c, d_comf, α1, α2]`` (paper defaults), optionally with a
            sixth value, the time penalty ``c_t`` per second, a seventh, the turn penalty ``c_ω``
            per radian, and an eighth, the detour penalty ``c_p`` per metre (:class:`RewardParams`;
            all default 0), or a :class:`RewardParams`.
        reward_weight_terms: per-agent reward weights (CCP). When the step input holds
            ``(G, "condition", "reward_weights")`` ``[B, n, K]`` (written by
            :class:`~torchrl_crowd.transforms.Condition`), entry ``k`` multiplies the terms named in
            ``reward_weight_terms[k]`` for that agent (and in ``(G, "info", "reward_<term>")``);
            a group without the key keeps weight 1. Default :data:`REWARD_WEIGHT_TERMS`:
            ``r = w_g·(r_goal + r_progress) + w_ca·(r_collision + r_discomfort)``.
        on_done: what a finished agent does: ``"leave"`` (default: stops and leaves the scene, no
            longer seen nor collided with), ``"stop"`` (stays as a static obstacle), ``"new_goal"``
            (reaching the goal is rewarded but not terminal: the agent turns back to its start,
            keeping the crowd's density; collisions still terminate).
        human_kinematics: ``"unicycle"`` (default) or ``"holonomic"`` (action = normalised world
            velocity, speed capped at ``v_pref``).
        learning_groups: groups whose agents must all be done for the root ``done`` (default both).
        scans: cast depth scans (``False`` drops the ``scan`` observation, e.g. for rule-based crowds); a
            sequence of group names casts them for those groups only (``("robot",)``: a robot among a
            rule-based crowd, which reads ``"world"``, costs one agent's scan instead of ``H + 1``).
        out_of_bounds: ``"clip"`` saturates actions to their bounds (actuator limits), ``"raise"``
            raises on any out-of-bounds action. NaN/inf always raise.
        compile_raycast: ``torch.compile`` the ray-cast kernel: ``"auto"`` (default) when one step casts at
            least :data:`AUTO_COMPILE_MIN_RAYS` rays (``B`` × scanning agents × ``n_rays``; the
            measured crossover, ``docs/benchmarks.md``), ``True`` always, ``False`` never. Compiling
            takes seconds (a one-line :class:`~torchrl_crowd.sim.compile.CompileNotice` says so); a
            failed compilation falls back to the eager kernel with a warning.
        compile_collisions: ``torch.compile`` the dense distances of the collision test (every agent to
            every wall and to every agent, at the end of the step; the exact swept test of the few
            close pairs stays eager): ``"auto"`` (default) from :data:`AUTO_COMPILE_MIN_AGENTS`
            agents per step (``B × A``), ``True`` always, ``False`` never; same fallback as
            ``compile_raycast``. Both compute the same (to float rounding).
        compile_step: ``torch.compile`` the whole physics of a step (motion, swept collisions with the
            exact test on every agent and pair, goals, reward, endings: :func:`~torchrl_crowd.envs.physics.advance`)
            into two fused kernels: ``False`` (default: on the measured CPUs it is no faster,
            ``docs/benchmarks.md``), ``"auto"`` from :data:`AUTO_COMPILE_STEP_MIN_AGENTS` agents per
            step (``B × A``), ``True`` always. Without it ``compile_collisions`` applies. The compiled
            step has no ``nonzero`` (no host synchronisation on a GPU). Same fallback as
            ``compile_raycast``; the same state, flags and reward to float rounding.
        scan_done: cast the scans of agents whose episode is over (done, or padding) too. ``False``
            gives them ``max_range`` everywhere and casts only the rays of the agents still walking
            (eagerly: their number changes every step): a loop whose policy ignores finished agents,
            like the k-sample replay, saves their ray cast. The scans of the walking agents are the same.
        scenario_kwargs: options passed to the scenario's constructor when ``scenario`` is a name.
        observation_mode: ``"nested"`` (default): ``(G, "observation")`` holds ``"state"`` ``[B, n, 6]``
            and ``"scan"`` ``[B, n, R]``. ``"flat"``: ``(G, "observation")`` is one ``[B, n, D]`` tensor,
            the 6 state entries then the ``R`` scan ranges (``D = 6 + R``; ``D = 6`` for a group
            without scans), for generic multi-agent code (TorchRL's ``MultiAgentMLP``). The
            library's own transforms and networks read the nested layout.
        group_keys: TensorDict key of each group, ``{"humans": "agents"}`` to expose the humans under
            the key TorchRL's multi-agent examples use; every other argument (``learning_groups``,
            ``scans``) still names the groups ``"humans"`` / ``"robot"``. Default: the group names.

    Example:
        >>> env = CrowdEnv("circle_cross", num_envs=4, n_humans=5, robot=True, seed=0)
        >>> td = env.rollout(10)
        >>> td["humans", "observation", "scan"].shape
        torch.Size([4, 10, 5, 720])
    """

    batch_locked = True

    def __init__(
        self,
        scenario="circle_cross",
        num_envs: int = 1,
        n_humans: int | None = None,
        robot: bool = True,
        device="cpu",
        seed: int | None = None,
        *,
        n_rays: int = 720,
        max_range: float = 6.0,
        human_fov_deg: float = 110.0,
        robot_fov_deg: float = 360.0,
        dt: float = 0.1,
        time_limit: float | Sequence[float] | torch.Tensor = 25.0,
        radius: float = 0.3,
        human_v_pref=(0.9, 1.3),
        robot_v_pref=1.0,
        omega_max: float = math.pi,
        goal_tolerance: float = 0.3,
        human_reward=HUMAN_REWARD,
        robot_reward=ROBOT_REWARD,
        reward_weight_terms: Sequence[Sequence[str]] = REWARD_WEIGHT_TERMS,
        on_done: str = "leave",
        human_kinematics: str = "unicycle",
        learning_groups: Sequence[str] | None = None,
        scans: bool | Sequence[str] = True,
        out_of_bounds: str = "clip",
        compile_raycast: bool | str = "auto",
        compile_collisions: bool | str = "auto",
        compile_step: bool | str = False,
        scan_done: bool = True,
        scenario_kwargs: dict | None = None,
        observation_mode: str = "nested",
        group_keys: dict[str, str] | None = None,
    ):
        self.scenario = scenario_lib.get(scenario, **(scenario_kwargs or {}))
        num_envs, n_humans, n_rays = (_strict_int(name, value) for name, value in
                                      (("num_envs", num_envs), ("n_humans", n_humans), ("n_rays", n_rays)))
        seed = _strict_int("seed", seed)
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        if not isinstance(robot, bool) and not (isinstance(robot, int) and robot in (0, 1)):
            raise ValueError(f"robot must be True or False, got {robot!r} ({type(robot).__name__})")
        robot = bool(robot)
        fixed = self.scenario.fixed_num_envs
        if fixed is not None and num_envs != fixed:
            raise ValueError(f"scenario {self.scenario!r} holds {fixed} explicit episodes; build the env with num_envs={fixed}")
        if n_humans is None:
            n_humans = self.scenario.default_humans
        self.scenario.check_humans(n_humans, robot)
        for name, val in (("n_rays", n_rays),):
            if not isinstance(val, int) or val < 1:
                raise ValueError(f"{name} must be a positive int, got {val!r}")
        time_limits = None
        if isinstance(time_limit, (torch.Tensor, list, tuple)):
            time_limits = torch.as_tensor(time_limit, dtype=torch.float64).flatten()
            if time_limits.numel() != num_envs or not bool((torch.isfinite(time_limits) & (time_limits > 0)).all()):
                raise ValueError(f"time_limit: a per-env time limit needs {num_envs} positive finite values, got {time_limit!r}")
            time_limit = float(time_limits.max())
        for name, val in (("max_range", max_range), ("dt", dt), ("time_limit", time_limit), ("radius", radius),
                          ("omega_max", omega_max), ("goal_tolerance", goal_tolerance)):
            if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val) or val <= 0:
                raise ValueError(f"{name} must be a positive finite number, got {val!r}")
        # agents that overlap each other or a wall at their start would all collide at the first step
        self.scenario.check_radius(float(radius), n_humans + int(robot), robot)
        if time_limit < dt:
            raise ValueError(f"time_limit={time_limit} s is shorter than one step dt={dt} s: no episode could run. "
                             f"Fix: time_limit >= dt.")
        for name, val in (("human_fov_deg", human_fov_deg), ("robot_fov_deg", robot_fov_deg)):
            if isinstance(val, bool) or not isinstance(val, (int, float)):
                raise ValueError(f"{name} must be a number of degrees in (0, 360], got {val!r} ({type(val).__name__})")
            if not (0 < val <= 360):
                raise ValueError(f"{name} must be in (0, 360] degrees, got {val}")
        if on_done not in ON_DONE:
            raise ValueError(f"on_done must be one of {ON_DONE}, got {on_done!r}")
        if human_kinematics not in ("unicycle", "holonomic"):
            raise ValueError(f"human_kinematics must be 'unicycle' or 'holonomic', got {human_kinematics!r}")
        if out_of_bounds not in ("clip", "raise"):
            raise ValueError(f"out_of_bounds must be 'clip' or 'raise', got {out_of_bounds!r}")
        device = _check_device(device)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.num_envs = num_envs
        self.n_humans = n_humans
        self.has_robot = robot
        self.n_agents = n_humans + int(robot)
        self.group_names = [g for g, n in (("humans", n_humans), ("robot", int(robot))) if n > 0]
        if learning_groups is None:
            learning_groups = tuple(self.group_names)
        unknown = [g for g in learning_groups if g not in self.group_names]
        if unknown or not learning_groups:
            raise ValueError(f"learning_groups must be a non-empty subset of {self.group_names}, got {list(learning_groups)}")
        self.learning_groups = tuple(learning_groups)
        if observation_mode not in OBSERVATION_MODES:
            raise ValueError(f"observation_mode must be one of {OBSERVATION_MODES}, got {observation_mode!r}")
        self.observation_mode = observation_mode
        self.group_keys = _group_keys(group_keys, self.group_names)
        self.n_rays, self.max_range, self.dt, self.time_limit = n_rays, float(max_range), float(dt), float(time_limit)
        self.default_radius, self.omega_max, self.goal_tolerance = float(radius), float(omega_max), float(goal_tolerance)
        self.human_v_pref = _range(human_v_pref, "human_v_pref")
        self.robot_v_pref = _range(robot_v_pref, "robot_v_pref")
        self.rewards = {"humans": RewardParams.make(human_reward), "robot": RewardParams.make(robot_reward)}
        # the optional effort costs cost work on every step: measured only where a reward charges them
        self._charges_turns = any(params.turn_penalty > 0 for params in self.rewards.values())
        self._charges_detours = any(params.detour_penalty > 0 for params in self.rewards.values())
        self.reward_weight_terms = _weight_terms(reward_weight_terms)
        self.on_done, self.human_kinematics, self.out_of_bounds = on_done, human_kinematics, out_of_bounds
        if isinstance(scans, bool):
            self.scan_groups = tuple(self.group_names) if scans else ()
        elif isinstance(scans, (list, tuple)) and all(isinstance(g, str) for g in scans):
            unknown = [g for g in scans if g not in self.group_names]
            if unknown:
                raise ValueError(f"scans: unknown group(s) {unknown}; this env has groups {list(self.group_names)}")
            self.scan_groups = tuple(g for g in self.group_names if g in scans)
        else:
            raise ValueError(f"scans must be True, False or a list of group names, got {scans!r}")
        self.scans = bool(self.scan_groups)
        self._slices = {"humans": slice(0, n_humans), "robot": slice(n_humans, n_humans + 1)}
        # rows of the scan tensor per group, and which agents cast rays (None: all of them)
        self._scan_slices, offset = {}, 0
        for group in self.scan_groups:
            size = self._slices[group].stop - self._slices[group].start
            self._scan_slices[group] = slice(offset, offset + size)
            offset += size
        scanning = [i for g in self.scan_groups for i in range(self._slices[g].start, self._slices[g].stop)]
        self._scan_agents = None if len(scanning) == n_humans + int(robot) else torch.tensor(scanning, device=self.device)
        self._max_steps = int(round(self.time_limit / self.dt))
        if time_limits is not None:  # [B] steps of every env
            self._max_steps = (time_limits / self.dt).round().long().to(self.device)
        self.scan_done = bool(scan_done)

        dev = self.device
        self.human_fov_deg, self.robot_fov_deg = float(human_fov_deg), float(robot_fov_deg)
        human_offsets = ray_offsets(n_rays, math.radians(human_fov_deg), device=dev)
        robot_offsets = ray_offsets(n_rays, math.radians(robot_fov_deg), device=dev)
        self._ray_angles = torch.stack([human_offsets] * n_humans + [robot_offsets] * int(robot))  # [A, R]
        self._is_robot = torch.zeros(self.n_agents, dtype=torch.bool, device=dev)
        if robot:
            self._is_robot[-1] = True
        # [8, A]: every agent's reward parameters (the robot's or the humans'), rows physics.REWARD_COLUMNS
        self._reward_table = torch.stack([
            torch.where(self._is_robot, getattr(self.rewards["robot"], name), getattr(self.rewards["humans"], name))
            for name in REWARD_COLUMNS]).float()
        self._max_steps_tensor = torch.as_tensor(self._max_steps, dtype=torch.long, device=dev)
        # what a crowd model checks its settings against on its first step (published in "world")
        self._holonomic = ~self._is_robot & (human_kinematics == "holonomic")
        self._fov_deg = torch.where(self._is_robot, self.robot_fov_deg, self.human_fov_deg).float()
        self._max_range_column = torch.full((num_envs, 1), self.max_range, device=dev)
        n_scanning = sum(self._slices[g].stop - self._slices[g].start for g in self.scan_groups)
        self.rays_per_step = num_envs * n_scanning * n_rays
        raycast = MaybeCompiled(_cast_chunk, "the ray cast", check_compile_choice("compile_raycast", compile_raycast),
                                AUTO_COMPILE_MIN_RAYS)
        self.compiles_raycast = self.scans and raycast.uses_compiled(self.rays_per_step)
        # The compiled kernel takes the whole batch at once; eager chunks keep temporaries cache-sized.
        self._kernel = functools.partial(raycast, self.rays_per_step) if self.compiles_raycast else None
        self._chunk_rays = 1 << 30 if self.compiles_raycast else 1 << 18
        collisions = check_compile_choice("compile_collisions", compile_collisions)
        # batch-innermost inputs: the compiled loops vectorise over B, not over the 2 coordinates
        self._wall_distance, self._surface_distance = (
            MaybeCompiled(fn, name, collisions, AUTO_COMPILE_MIN_AGENTS, batch_innermost=True)
            for fn, name in ((point_segment_distance, "the wall distances"),
                             (pairwise_surface_distance, "the agent distances")))
        self.compiles_collisions = self._wall_distance.uses_compiled(num_envs * self.n_agents)
        # the physics of a step (motion, swept collisions, goals, reward, endings) as one tensor function
        self._step_config = StepConfig(
            dt=self.dt, goal_tolerance=self.goal_tolerance, max_range=self.max_range,
            n_holonomic=n_humans if human_kinematics == "holonomic" else 0, on_done=on_done,
            charges_turns=self._charges_turns, charges_detours=self._charges_detours,
            weight_terms=self.reward_weight_terms)
        self._step_config_dense = dataclasses.replace(self._step_config, dense=True)
        # row-major inputs: batch-innermost copies of the whole state cost more than they save (docs/benchmarks.md)
        step_choice = check_compile_choice("compile_step", compile_step)
        self._move_kernel, self._resolve_kernel = (
            MaybeCompiled(fn, name, step_choice, AUTO_COMPILE_STEP_MIN_AGENTS)
            for fn, name in ((move, "the env step (motion and walls)"), (resolve, "the env step (contacts and reward)")))
        self.compiles_step = self._move_kernel.uses_compiled(num_envs * self.n_agents)
        self._rng = torch.Generator(device=dev)
        self._set_seed(seed)

        probe = self.scenario.sample(1 if self.scenario.fixed_num_envs is None else self.scenario.fixed_num_envs,
                                     n_humans, robot, self._rng, dev)
        self.n_walls = probe.walls.shape[1]
        self._make_specs()
        self._allocate_state()
        self._rng.manual_seed(self._seed)  # the probe must not shift the seeded stream

    # ------------------------------------------------------------------ specs and state
    def _make_specs(self) -> None:
        B, dev = self.num_envs, self.device
        sizes = {"humans": self.n_humans, "robot": 1}
        key = self.group_keys
        flat = self.observation_mode == "flat"
        obs = {key[g]: group_observation_spec(B, sizes[g], self.n_rays, self.max_range, g in self.scan_groups, dev,
                                              flat=flat)
               for g in self.group_names}
        obs["world"] = world_spec(B, self.n_agents, self.n_walls, dev)
        self.observation_spec = Composite(obs, shape=(B,), device=dev)
        holonomic = {"humans": self.human_kinematics == "holonomic", "robot": False}
        self.action_spec = Composite({key[g]: group_action_spec(B, sizes[g], holonomic[g], dev) for g in self.group_names},
                                     shape=(B,), device=dev)
        from torchrl.data import Unbounded

        self.reward_spec = Composite(
            {key[g]: Composite(reward=Unbounded(shape=(B, sizes[g], 1), device=dev), shape=(B, sizes[g]), device=dev)
             for g in self.group_names}, shape=(B,), device=dev)
        self.done_spec = done_spec(B, {key[g]: sizes[g] for g in self.group_names}, dev)

    def _allocate_state(self) -> None:
        B, A, dev = self.num_envs, self.n_agents, self.device
        z = lambda *s, dtype=torch.float32: torch.zeros(B, *s, dtype=dtype, device=dev)  # noqa: E731
        self._pos, self._vel, self._goal, self._start = z(A, 2), z(A, 2), z(A, 2), z(A, 2)
        self._heading, self._radius, self._v_pref, self._omega = z(A), z(A), z(A), z(A)
        self._present, self._active = z(A, dtype=torch.bool), z(A, dtype=torch.bool)
        self._terminated, self._truncated = z(A, dtype=torch.bool), z(A, dtype=torch.bool)
        self._reached, self._collided = z(A, dtype=torch.bool), z(A, dtype=torch.bool)
        self._steps = torch.zeros(B, dtype=torch.long, device=dev)
        self._walls = z(self.n_walls, 2, 2)
        self._event_reward = {}

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = int(torch.randint(0, 2**62, (1,)).item())
        self._seed = int(seed)
        self._rng.manual_seed(self._seed)

    # ------------------------------------------------------------------ reset
    def _reset_mask(self, tensordict: TensorDictBase | None) -> torch.Tensor:
        mask = None
        if tensordict is not None:
            for key in self.reset_keys:
                value = tensordict.get(key, None)
                if value is None:
                    continue
                value = value.reshape(self.num_envs, -1).any(-1)
                mask = value if mask is None else mask | value
        if mask is None:
            mask = torch.ones(self.num_envs, dtype=torch.bool, device=self.device)
        return mask.to(self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = self._reset_mask(tensordict)
        if bool(mask.any()):
            self._sample_episodes(mask)
        keep = ~mask.view(-1, 1)
        self._reached, self._collided = self._reached & keep, self._collided & keep
        zeros = torch.zeros(self.num_envs, self.n_agents, device=self.device)
        self._event_reward = {k: self._event_reward.get(k, zeros) * keep for k in ("goal", "collision", "progress", "discomfort")}
        self._min_sep = pairwise_surface_distance(self._pos, self._radius, self._active).amin(-1).clamp_max(self.max_range)
        return self._observe(include_reward=False)

    def _sample_episodes(self, mask: torch.Tensor) -> None:
        dev, B, A = self.device, self.num_envs, self.n_agents
        eps = self.scenario.sample(B, self.n_humans, self.has_robot, self._rng, dev)
        shape = (B, A)
        if eps.start.shape != (B, A, 2) or eps.goal.shape != (B, A, 2):
            raise RuntimeError(f"scenario {self.scenario!r} returned starts {tuple(eps.start.shape)}, expected {(B, A, 2)}")
        heading = scenario_lib.initial_headings(eps)
        radius = eps.radius if eps.radius is not None else torch.full(shape, self.default_radius, device=dev)
        if eps.v_pref is not None:
            v_pref = eps.v_pref
        else:
            u = torch.rand(shape, generator=self._rng, device=dev)
            lo = torch.where(self._is_robot, self.robot_v_pref[0], self.human_v_pref[0])
            hi = torch.where(self._is_robot, self.robot_v_pref[1], self.human_v_pref[1])
            v_pref = lo + (hi - lo) * u
        present = eps.active if eps.active is not None else torch.ones(shape, dtype=torch.bool, device=dev)
        m1, m2 = mask.view(B, 1), mask.view(B, 1, 1)
        self._pos = torch.where(m2, eps.start, self._pos)
        self._start = torch.where(m2, eps.start, self._start)
        self._goal = torch.where(m2, eps.goal, self._goal)
        velocity = eps.velocity if eps.velocity is not None else torch.zeros_like(self._vel)
        self._vel = torch.where(m2, velocity, self._vel)
        self._heading = torch.where(m1, wrap_angle(heading), self._heading)
        self._radius = torch.where(m1, radius, self._radius)
        self._v_pref = torch.where(m1, v_pref, self._v_pref)
        self._omega = torch.full_like(self._omega, self.omega_max)
        self._present = torch.where(m1, present, self._present)
        self._active = torch.where(m1, present, self._active)
        self._terminated = self._terminated & ~m1
        self._truncated = self._truncated & ~m1
        self._steps = torch.where(mask, torch.zeros_like(self._steps), self._steps)
        self._walls = torch.where(mask.view(B, 1, 1, 1), eps.walls, self._walls)

    # ------------------------------------------------------------------ step
    def _actions_to_motion(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Reads the groups' actions and returns ``(speed [B, A], turn_rate [B, A], holo_velocity [B, A, 2])``."""
        B, A = self.num_envs, self.n_agents
        actions = []
        for name in self.group_names:
            n = self.n_humans if name == "humans" else 1
            group = self.group_keys[name]  # the TensorDict key of the group
            action = tensordict.get((group, "action"), None)
            if action is None:
                raise KeyError(f"missing action ({group!r}, 'action'): expected a [{B}, {n}, 2] tensor")
            if action.shape != (B, n, 2):
                raise ValueError(f"({group!r}, 'action') must have shape [{B}, {n}, 2], got {list(action.shape)}")
            if not torch.isfinite(action).all():
                raise ValueError(f"({group!r}, 'action') contains NaN or inf")
            spec = self.action_spec[group, "action"]
            low, high = spec.space.low, spec.space.high
            if self.out_of_bounds == "raise":
                if ((action < low - 1e-6) | (action > high + 1e-6)).any():
                    raise ValueError(f"({group!r}, 'action') outside its bounds [{low[0, 0].tolist()}, {high[0, 0].tolist()}]")
            actions.append(torch.maximum(torch.minimum(action.to(self.device, torch.float32), high), low))
        action = torch.cat(actions, dim=1)  # [B, A, 2]
        holo = torch.zeros(B, A, 2, device=self.device)
        speed = action[..., 0] * self._v_pref
        turn = action[..., 1] * self._omega
        if self.human_kinematics == "holonomic":
            h = self._slices["humans"]
            vel = action[:, h] * self._v_pref[:, h].unsqueeze(-1)
            norm = torch.linalg.vector_norm(vel, dim=-1, keepdim=True)
            cap = self._v_pref[:, h].unsqueeze(-1)
            holo[:, h] = torch.where(norm > cap, vel * cap / norm.clamp_min(1e-9), vel)
        return speed, turn, holo

    #: per-env state advanced by a step (restored for the envs a partial step leaves out)
    _STEP_STATE = ("_pos", "_heading", "_vel", "_goal", "_start", "_steps", "_active", "_terminated", "_truncated",
                   "_reached", "_collided", "_min_sep")

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        """One step of every env, or of the envs flagged by a partial-step mask ``"_step"`` ``[B]``.

        TorchRL's ``rollout(..., break_when_all_done=True)`` steps only the envs that are not done
        yet: it writes ``"_step"`` (and ``"_neg_step"`` next to every done key, group ones included);
        the envs left out keep their state and read zero reward.
        """
        for group in self.group_keys.values():  # group-level bookkeeping of the rollout, not inputs
            for key in ("_step", "_neg_step"):
                tensordict.pop((group, key), None)
        partial = tensordict.get("_step", None)
        if partial is None:
            return self._advance(tensordict)
        keep = ~partial.reshape(self.num_envs).to(torch.bool)
        before = {name: getattr(self, name) for name in self._STEP_STATE if hasattr(self, name)}
        self._advance(tensordict)
        for name, old in before.items():
            mask = keep.view(-1, *([1] * (old.ndim - 1)))
            setattr(self, name, torch.where(mask, old, getattr(self, name)))
        self._event_reward = {k: torch.where(keep.unsqueeze(-1), torch.zeros_like(v), v)
                              for k, v in self._event_reward.items()}
        return self._observe(include_reward=True)

    def _advance(self, tensordict: TensorDictBase) -> TensorDictBase:
        speed, turn, holo = self._actions_to_motion(tensordict)
        weights = self._reward_weights(tensordict)  # checked, like the actions, before any state moves
        size = self.num_envs * self.n_agents  # the work of a step, for the "auto" compile choices
        state = {"pos": self._pos, "heading": self._heading, "goal": self._goal, "start": self._start,
                 "radius": self._radius, "present": self._present, "active": self._active,
                 "terminated": self._terminated, "truncated": self._truncated, "steps": self._steps,
                 "max_steps": self._max_steps_tensor, "walls": self._walls}
        # two compiled halves (the first's results are materialised once); after a failed compilation, eager
        if self._move_kernel.uses_compiled(size) and self._resolve_kernel.uses_compiled(size):
            config = self._step_config_dense
            moved = self._move_kernel(size, config, state, speed, turn, holo)
            out = self._resolve_kernel(size, config, state, moved, self._reward_table, weights)
        else:  # eager: the (maybe compiled) dense distances, the exact swept tests on the close pairs only
            out = advance(self._step_config, state, speed, turn, holo, self._reward_table, weights,
                          functools.partial(self._wall_distance, size), functools.partial(self._surface_distance, size))
        self._pos, self._vel, self._heading, self._steps = out["pos"], out["vel"], out["heading"], out["steps"]
        self._goal, self._start, self._active = out["goal"], out["start"], out["active"]
        self._terminated, self._truncated = out["terminated"], out["truncated"]
        self._reached, self._collided, self._min_sep = out["reached"], out["collided"], out["min_sep"]
        self._event_reward = {name: out[f"reward_{name}"] for name in REWARD_TERMS}
        return self._observe(include_reward=True)

    def _reward_weights(self, tensordict: TensorDictBase) -> torch.Tensor | None:
        """``[B, A, K]`` per-agent reward weights of the step input (1 for a group without any); ``None`` if no group has them."""
        B, K = self.num_envs, len(self.reward_weight_terms)
        found = {}
        for group in self.group_names:
            value = tensordict.get((self.group_keys[group], "condition", "reward_weights"), None)
            if value is None:
                continue
            n = self._slices[group].stop - self._slices[group].start
            if value.shape != (B, n, K):
                raise ValueError(
                    f"({self.group_keys[group]!r}, 'condition', 'reward_weights') must have shape [{B}, {n}, {K}] (one weight per group "
                    f"of terms {[list(t) for t in self.reward_weight_terms]}), got {list(value.shape)}")
            if not bool(torch.isfinite(value).all()):
                raise ValueError(f"({self.group_keys[group]!r}, 'condition', 'reward_weights') contains NaN or inf")
            found[group] = value.to(self.device, torch.float32)
        if not found:
            return None
        ones = lambda n: torch.ones(B, n, K, device=self.device)  # noqa: E731
        return torch.cat([found[g] if g in found else ones(self._slices[g].stop - self._slices[g].start)
                          for g in self.group_names], dim=1)

    # ------------------------------------------------------------------ observation
    def _scan(self) -> torch.Tensor:
        """``[B, A', R]`` depth scans at the current state of the agents of :attr:`scan_groups` (in agent order)."""
        radii = torch.where(self._active, self._radius, torch.zeros_like(self._radius))
        if not self.scan_done:
            return self._scan_walking(radii)
        agents = self._scan_agents
        if agents is None:
            return cast_rays(self._pos, self._heading, self._ray_angles, self._pos, radii, self._walls,
                             self.max_range, chunk_rays=self._chunk_rays, kernel=self._kernel)
        return cast_rays(self._pos[:, agents], self._heading[:, agents], self._ray_angles[agents], self._pos, radii,
                         self._walls, self.max_range, chunk_rays=self._chunk_rays, kernel=self._kernel)

    def _scan_walking(self, radii: torch.Tensor) -> torch.Tensor:
        """:meth:`_scan` for ``scan_done=False``: rays of the walking agents only, ``max_range`` for the others.

        The work follows what can be hit: every (walking agent, other present disc) pair is cast on
        its own and the pairs of an agent are reduced with a minimum (the per-disc arithmetic of
        :func:`~torchrl_crowd.sim.geometry.cast_rays`, so the ranges are the same); walls are cast
        once per walking agent.
        """
        rows = sum(s.stop - s.start for s in self._scan_slices.values())
        scans = torch.full((self.num_envs, rows, self.n_rays), self.max_range, device=self.device)
        walking = self._present & ~(self._terminated | self._truncated)
        others = torch.arange(self.n_agents, device=self.device)
        no_walls = self._walls.new_zeros(1, 0, 2, 2)
        for group, scan_rows in self._scan_slices.items():
            agents = self._slices[group]
            env_index, member = walking[:, agents].nonzero(as_tuple=True)
            if env_index.numel() == 0:
                continue
            agent = member + agents.start
            origin, heading = self._pos[env_index, agent].unsqueeze(1), self._heading[env_index, agent].unsqueeze(1)
            fan = self._ray_angles[agents.start:agents.start + 1]  # the agents of a group share one field of view
            ranges = torch.full((env_index.numel(), self.n_rays), self.max_range, device=self.device)
            pair_row, disc = ((radii[env_index] > 0) & (others != agent.unsqueeze(-1))).nonzero(as_tuple=True)
            if pair_row.numel():
                pair_env = env_index[pair_row]
                hits = cast_rays(origin[pair_row], heading[pair_row], fan, self._pos[pair_env, disc].unsqueeze(1),
                                 radii[pair_env, disc].unsqueeze(1), no_walls.expand(pair_row.numel(), 0, 2, 2),
                                 self.max_range)
                ranges.scatter_reduce_(0, pair_row.unsqueeze(-1).expand(-1, self.n_rays), hits[:, 0], "amin")
            if self.n_walls:
                walls = cast_rays(origin, heading, fan, origin[:, :0], radii[env_index, :0], self._walls[env_index],
                                  self.max_range)
                ranges = torch.minimum(ranges, walls[:, 0])
            scans[env_index, scan_rows.start + member] = ranges
        return scans

    def _internal_state(self) -> torch.Tensor:
        """``[B, A, 6]``: d_g, h_g, velocity in the agent frame (forward, left), v_pref, radius."""
        to_goal = self._goal - self._pos
        d_goal = torch.linalg.vector_norm(to_goal, dim=-1)
        h_goal = wrap_angle(torch.atan2(to_goal[..., 1], to_goal[..., 0]) - self._heading)
        cos_h, sin_h = torch.cos(self._heading), torch.sin(self._heading)
        v_fwd = self._vel[..., 0] * cos_h + self._vel[..., 1] * sin_h
        v_left = -self._vel[..., 0] * sin_h + self._vel[..., 1] * cos_h
        return torch.stack((d_goal, h_goal, v_fwd, v_left, self._v_pref, self._radius), dim=-1)

    def _observe(self, include_reward: bool) -> TensorDictBase:
        B, dev = self.num_envs, self.device
        scans = self._scan() if self.scans else None
        state = self._internal_state()
        terms = self._event_reward
        reward = sum(terms.values())
        done = self._terminated | self._truncated
        out = {}
        for group in self.group_names:
            s = self._slices[group]
            n = s.stop - s.start
            obs = {"state": state[:, s]}
            if scans is not None and group in self.scan_groups:
                obs["scan"] = scans[:, self._scan_slices[group]]
            if self.observation_mode == "flat":  # [B, n, 6 + R]: state then scan
                observation = torch.cat(tuple(obs.values()), dim=-1) if len(obs) > 1 else obs["state"]
            else:
                observation = _td(obs, (B, n), dev)
            info = {
                "reached_goal": self._reached[:, s, None], "collided": self._collided[:, s, None],
                "active": self._active[:, s, None], "min_separation": self._min_sep[:, s, None],
                "reward_goal": terms["goal"][:, s, None], "reward_collision": terms["collision"][:, s, None],
                "reward_progress": terms["progress"][:, s, None], "reward_discomfort": terms["discomfort"][:, s, None],
                "position": self._pos[:, s], "velocity": self._vel[:, s], "goal": self._goal[:, s],
                "heading": self._heading[:, s, None],
            }
            entries = {"observation": observation, "info": _td(info, (B, n), dev),
                       "done": done[:, s, None], "terminated": self._terminated[:, s, None],
                       "truncated": self._truncated[:, s, None]}
            if include_reward:
                entries["reward"] = reward[:, s, None]
            out[self.group_keys[group]] = _td(entries, (B, n), dev)
        learners = torch.zeros(self.n_agents, dtype=torch.bool, device=dev)
        for group in self.learning_groups:
            learners[self._slices[group]] = True
        all_done = (done | ~learners).all(-1, keepdim=True)
        timeout = (self._steps >= self._max_steps).unsqueeze(-1)
        root_done = all_done | timeout
        root_trunc = timeout & ~((self._terminated | ~learners).all(-1, keepdim=True))
        out["world"] = _td(
            {"position": self._pos, "velocity": self._vel, "heading": self._heading, "goal": self._goal,
             "radius": self._radius, "v_pref": self._v_pref, "omega_max": self._omega, "active": self._active,
             "done": done, "is_robot": self._is_robot.expand(B, -1), "walls": self._walls,
             "time": (self._steps.float() * self.dt).unsqueeze(-1),
             "dt": torch.full((B, 1), self.dt, device=dev),
             "holonomic": self._holonomic.expand(B, -1), "max_range": self._max_range_column,
             "fov_deg": self._fov_deg.expand(B, -1)},
            (B,), dev,
        )
        out["done"], out["terminated"], out["truncated"] = root_done, root_done & ~root_trunc, root_trunc
        return _td(out, (B,), dev)

    @property
    def group_map(self) -> dict[str, list[str]]:
        """Agent names per group, as TorchRL's multi-agent envs give them (``VmasEnv``, ``PettingZooWrapper``).

        ``{"humans": ["human_0", …, "human_{H-1}"], "robot": ["robot_0"]}`` (no ``"robot"`` when
        ``robot=False``); the order is the agent order of each group's ``[B, n]`` batch. The keys
        are the TensorDict keys of the groups (:attr:`group_keys`).
        """
        sizes = {"humans": self.n_humans, "robot": 1}
        return {self.group_keys[group]: [f"{group.rstrip('s')}_{i}" for i in range(sizes[group])]
                for group in self.group_names}

    @property
    def max_steps(self) -> int:
        """Steps after which an episode is truncated (``time_limit / dt``; the longest one with per-env limits)."""
        steps = self._max_steps
        return int(steps.max()) if isinstance(steps, torch.Tensor) else int(steps)

    def render(self, mode: str = "rgb_array", env_index: int = 0, dpi: int = 80):
        """Top-down picture of the current state of env ``env_index``: an ``[H, W, 3]`` uint8 array.

        Drawn by :func:`torchrl_crowd.render.render_frame` (walls, the agents in the scene with their
        headings, their goals); once every agent has left the scene (episode over) the agents are
        drawn where they finished. ``dpi`` scales the frame (pixels = figure inches × dpi). Only
        ``mode="rgb_array"`` exists: the env never opens a window.
        """
        if mode != "rgb_array":
            raise ValueError(f"render(mode={mode!r}): only mode='rgb_array' is supported (returns an [H, W, 3] uint8 frame)")
        index = _strict_int("env_index", env_index)
        if not -self.num_envs <= index < self.num_envs:
            raise IndexError(f"env_index={env_index} is out of range for num_envs={self.num_envs}")
        from ..render import render_frame

        active = self._active[index]
        shown = active if bool(active.any()) else self._present[index]
        world = {"position": self._pos[index], "heading": self._heading[index], "goal": self._goal[index],
                 "radius": self._radius[index], "walls": self._walls[index], "active": shown,
                 "is_robot": self._is_robot, "dt": torch.full((1,), self.dt, device=self.device)}
        pose = TensorDict({"world": world}, batch_size=[]).unsqueeze(0)  # a [T = 1] rollout
        return render_frame(pose, dpi=dpi, title=f"t = {float(self._steps[index]) * self.dt:.1f} s")

    def __repr__(self) -> str:
        return (f"CrowdEnv(scenario={self.scenario!r}, num_envs={self.num_envs}, n_humans={self.n_humans}, "
                f"robot={self.has_robot}, n_rays={self.n_rays}, device={self.device})")
