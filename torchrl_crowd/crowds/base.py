"""Shared pieces of the crowd models: the policy base class, velocity → action conversion, checks.

A crowd model is a TensorDict policy for the humans of :class:`~torchrl_crowd.envs.CrowdEnv`. It
reads the privileged ``("world", …)`` state (humans are world indices ``0 … H−1``, the robot, when
present, index ``H``) and writes ``("humans", "action")`` ``[B, H, 2]``, so that
``env.rollout(T, policy=ORCA())`` runs a robot-free crowd and
``TransformedEnv(env, CrowdDriver(ORCA()))`` moves the humans around a learning robot.

Rule-based models only implement :meth:`CrowdModel.desired_velocity`; the base class turns that
world-frame velocity into the env's normalised action:

* **unicycle** humans (the env default) take ``(v / v_pref ∈ [0, 1], ω / ω_max ∈ [−1, 1])`` and the
  env applies ``θ ← θ + ω·dt`` *before* moving along the new heading. The model therefore turns
  towards the desired direction as far as ``ω_max·dt`` allows in this very step, and walks at the
  desired speed projected on the heading it will have after the turn:
  ``v = |v_des| · max(cos(θ_des − θ_new), 0)``. When the turn completes in one step the human moves
  exactly with ``v_des``; with a large remaining heading error it slows down (down to standing
  and turning in place for errors beyond 90°) instead of walking off sideways.
* **holonomic** humans take ``v_des / v_pref`` directly.

Every model checks the env it drives on each step, from what ``CrowdEnv`` publishes in
``"world"`` (``("world", "holonomic")``, ``("world", "max_range")``, ``("world", "fov_deg")``):
a model built for the wrong kinematics, or a learned crowd trained with another ray count, range
or field of view, raises :class:`EnvMismatchError` naming both values instead of moving the
humans wrongly.

Stateful models (a recurrent state, a latent code ``z`` per human and episode) declare the keys
they carry between steps in :attr:`CrowdModel.state_keys` and implement :meth:`CrowdModel.reset`.
:class:`~torchrl_crowd.transforms.CrowdDriver` keeps those keys between steps and calls ``reset``
with the mask of the envs that start a new episode (see :meth:`CrowdModel.reset`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from torchrl_crowd.sim.geometry import wrap_angle

HUMAN_ACTION_KEY = ("humans", "action")

#: The ``"world"`` entries every rule-based model reads.
WORLD_KEYS = (
    ("world", "position"),
    ("world", "velocity"),
    ("world", "heading"),
    ("world", "goal"),
    ("world", "radius"),
    ("world", "v_pref"),
    ("world", "omega_max"),
    ("world", "active"),
    ("world", "done"),
    ("world", "is_robot"),
    ("world", "walls"),
    ("world", "dt"),
)

KINEMATICS = ("unicycle", "holonomic")


class EnvMismatchError(ValueError):
    """A crowd model does not fit the env it drives (kinematics, scans, groups); the message names both values."""

# Below this speed (m/s) a desired velocity has no meaningful direction: the human stands still
# and keeps its heading rather than spinning towards numerical noise.
_STANDING_SPEED = 1e-6


# ---------------------------------------------------------------- parameter validation helpers
def check_positive(name: str, value: float, allow_zero: bool = False) -> float:
    """Returns ``float(value)`` after checking it is a finite positive number.

    Args:
        name: parameter name used in the error message.
        value: the number to check.
        allow_zero: accept ``0`` as well.

    Returns:
        The value as a Python float.

    Raises:
        ValueError: if the value is NaN, infinite, negative, or zero while ``allow_zero`` is false.
    """
    try:
        number = float(value)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be a number, got {value!r}") from error
    if not math.isfinite(number):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if number < 0 or (number == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be {bound}, got {value!r}")
    return number


def check_positive_int(name: str, value: int, allow_zero: bool = False) -> int:
    """Returns ``value`` after checking it is a (non-negative when ``allow_zero``) positive int.

    Args:
        name: parameter name used in the error message.
        value: the integer to check (bools are refused).
        allow_zero: accept ``0`` as well.

    Returns:
        The value as a Python int.

    Raises:
        ValueError: if the value is not an integer or out of range.
    """
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else ">= 1"
        raise ValueError(f"{name} must be {bound}, got {value!r}")
    return value


def check_in_range(name: str, value: float, low: float, high: float) -> float:
    """Returns ``float(value)`` after checking ``low <= value <= high`` (NaN refused).

    Args:
        name: parameter name used in the error message.
        value: the number to check.
        low: smallest accepted value.
        high: largest accepted value.

    Returns:
        The value as a Python float.

    Raises:
        ValueError: if the value is NaN or outside ``[low, high]``.
    """
    number = float(value)
    if not (low <= number <= high):
        raise ValueError(f"{name} must lie in [{low}, {high}], got {value!r}")
    return number


def check_kinematics(kinematics: str) -> str:
    """Checks the human kinematics name.

    Args:
        kinematics: ``"unicycle"`` or ``"holonomic"``.

    Returns:
        The name.

    Raises:
        ValueError: for any other name.
    """
    if kinematics not in KINEMATICS:
        raise ValueError(
            f"unknown kinematics {kinematics!r}; use one of {KINEMATICS} "
            "(the same value as CrowdEnv(human_kinematics=...))"
        )
    return kinematics


# ----------------------------------------------------------------------- geometry helpers
def det2(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """2-D cross product ``a.x·b.y − a.y·b.x`` over the last dimension ``[..., 2] → [...]``."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def dot2(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Dot product over the last dimension ``[..., 2] → [...]``."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def goal_velocity(
    position: torch.Tensor, goal: torch.Tensor, v_pref: torch.Tensor, dt: torch.Tensor
) -> torch.Tensor:
    """Preferred velocity: straight to the goal at ``v_pref``, slowing so as not to overshoot it.

    Args:
        position: ``[B, H, 2]`` metres.
        goal: ``[B, H, 2]`` metres.
        v_pref: ``[B, H]`` m/s.
        dt: ``[B, 1]`` s (broadcast over humans).

    Returns:
        ``[B, H, 2]`` m/s, of norm ``min(v_pref, distance / dt)``.
    """
    to_goal = goal - position
    distance = to_goal.norm(dim=-1)
    speed = torch.minimum(v_pref, distance / dt)
    return to_goal * (speed / distance.clamp_min(1e-9)).unsqueeze(-1)


def cap_speed(velocity: torch.Tensor, max_speed: torch.Tensor) -> torch.Tensor:
    """Scales velocities ``[..., 2]`` down to at most ``max_speed`` ``[...]`` (m/s)."""
    speed = velocity.norm(dim=-1)
    scale = torch.where(speed > max_speed, max_speed / speed.clamp_min(1e-12), torch.ones_like(speed))
    return velocity * scale.unsqueeze(-1)


def velocity_to_unicycle_action(
    desired_velocity: torch.Tensor,
    heading: torch.Tensor,
    v_pref: torch.Tensor,
    omega_max: torch.Tensor,
    dt: torch.Tensor,
) -> torch.Tensor:
    """Turns a world-frame desired velocity into the env's normalised unicycle action.

    The env turns first (``θ ← θ + ω·dt``) and then moves along the new heading, so the human
    turns towards the desired direction by at most ``ω_max·dt`` and walks at the desired speed
    projected on its new heading (never backwards).

    Args:
        desired_velocity: ``[B, H, 2]`` m/s, world frame, norm ≤ ``v_pref``.
        heading: ``[B, H]`` rad.
        v_pref: ``[B, H]`` m/s (> 0).
        omega_max: ``[B, H]`` rad/s (> 0).
        dt: ``[B, 1]`` s.

    Returns:
        ``[B, H, 2]``: ``(v / v_pref ∈ [0, 1], ω / ω_max ∈ [−1, 1])``.
    """
    desired_speed = desired_velocity.norm(dim=-1)
    desired_heading = torch.atan2(desired_velocity[..., 1], desired_velocity[..., 0])
    heading_error = wrap_angle(desired_heading - heading)
    max_turn = omega_max * dt
    turn = torch.maximum(torch.minimum(heading_error, max_turn), -max_turn)
    standing = desired_speed < _STANDING_SPEED
    turn = torch.where(standing, torch.zeros_like(turn), turn)
    speed = desired_speed * torch.cos(heading_error - turn).clamp_min(0.0)
    # The clamps only absorb float rounding of ratios that are ≤ 1 by construction.
    speed_fraction = (speed / v_pref).clamp(0.0, 1.0)
    turn_fraction = (turn / max_turn).clamp(-1.0, 1.0)
    return torch.stack((speed_fraction, turn_fraction), dim=-1)


def velocity_to_holonomic_action(desired_velocity: torch.Tensor, v_pref: torch.Tensor) -> torch.Tensor:
    """Normalises a world-frame desired velocity ``[B, H, 2]`` (norm ≤ ``v_pref`` ``[B, H]``) to ``[−1, 1]²``."""
    return (desired_velocity / v_pref.unsqueeze(-1)).clamp(-1.0, 1.0)


# --------------------------------------------------------------------------- the base class
class CrowdModel(TensorDictModuleBase):
    """Base class of crowd models: a TensorDict policy writing ``("humans", "action")``.

    Subclasses implement :meth:`desired_velocity` (rule-based models) or override
    :meth:`forward` entirely (learned models). ``forward`` gives done and inactive humans the
    zero action, and converts velocities with the chosen kinematics.

    Stateful models (hook for learned crowds): list the keys that must survive from one step to the
    next in :attr:`state_keys` (e.g. ``("humans", "crowd_hidden")`` ``[B, H, D]`` for a GRU state or
    ``("humans", "latent")`` ``[B, H]`` for a per-episode code ``z``), read and overwrite them in
    :meth:`forward`, and implement :meth:`reset`. :class:`~torchrl_crowd.transforms.CrowdDriver`
    holds one ``[B]`` TensorDict with those keys plus the humans' latest env outputs
    (``("humans", "observation", …)`` etc.), calls :meth:`reset` on it after every (partial)
    env reset, and passes it — with the current ``"world"`` entries — to :meth:`forward`
    before every env step.

    Args:
        kinematics: ``"unicycle"`` (default, the env's default) or ``"holonomic"``; must match
            ``CrowdEnv(human_kinematics=...)``.

    Attributes:
        in_keys: the entries read (the ``"world"`` keys for rule-based models).
        out_keys: ``[("humans", "action")]`` plus :attr:`state_keys`.
        state_keys: keys carried between steps; empty for stateless models.
    """

    #: a trained crowd (its kinematics and scan settings come from its training run, not from arguments)
    trained: bool = False

    state_keys: Sequence = ()

    def __init__(self, kinematics: str = "unicycle") -> None:
        super().__init__()
        self.kinematics = check_kinematics(kinematics)
        self.in_keys = list(WORLD_KEYS)
        self.out_keys = [HUMAN_ACTION_KEY, *self.state_keys]

    # -- hook for subclasses --------------------------------------------------------------
    def desired_velocity(self, world: TensorDictBase, n_humans: int) -> torch.Tensor:
        """World-frame velocity each human wants to walk at (rule-based models implement this).

        Args:
            world: the ``"world"`` sub-TensorDict, batch ``[B]`` (shapes in ``docs/tensordict.md``).
            n_humans: ``H``; humans are world indices ``0 … H−1``.

        Returns:
            ``[B, H, 2]`` m/s with norm ≤ ``v_pref``.
        """
        raise NotImplementedError(f"{type(self).__name__} must implement desired_velocity()")

    def reset(self, tensordict: TensorDictBase, reset_mask: torch.Tensor) -> TensorDictBase:
        """Starts new episodes for the model's per-episode state (stateless models: no-op).

        Called by :class:`~torchrl_crowd.transforms.CrowdDriver` after each env reset. A stateful
        model writes fresh values of its :attr:`state_keys` (zero recurrent state, a new latent
        ``z`` …) into ``tensordict`` for the envs where ``reset_mask`` is true and keeps the other
        envs' values — the first call finds the keys absent and must create them for all envs.

        Args:
            tensordict: batch ``[B]``; holds ``"world"``, the humans' env outputs of the reset, and
                the model's state keys from the previous episode (when they exist).
            reset_mask: ``[B]`` bool, envs starting a new episode.

        Returns:
            The same tensordict, updated in place.
        """
        return tensordict

    def velocity_to_action(self, world: TensorDictBase, n_humans: int, velocity: torch.Tensor) -> torch.Tensor:
        """Normalised env action ``[B, H, 2]`` for the desired velocities ``[B, H, 2]`` (m/s).

        Uses :func:`velocity_to_unicycle_action` or :func:`velocity_to_holonomic_action`; a model
        may override it to respect its own constraints while tracking (ORCA does).
        """
        v_pref = world.get("v_pref")[..., :n_humans]
        if self.kinematics == "holonomic":
            return velocity_to_holonomic_action(velocity, v_pref)
        return velocity_to_unicycle_action(
            velocity,
            world.get("heading")[..., :n_humans],
            v_pref,
            world.get("omega_max")[..., :n_humans],
            world.get("dt"),
        )

    # -- checks against the env ---------------------------------------------------------------
    def check_world(self, world: TensorDictBase | None, n_humans: int | None = None) -> None:
        """Refuses an env this model cannot drive: no ``"world"``, no humans, other kinematics.

        Args:
            world: the ``"world"`` sub-TensorDict (``None`` when the input has none).
            n_humans: ``H`` (default: counted from ``world``).

        Raises:
            KeyError: no ``"world"`` entries (the input is not a ``CrowdEnv`` TensorDict).
            EnvMismatchError: the env has no humans, or its ``human_kinematics`` differs from the model's.
        """
        name = type(self).__name__
        if world is None:
            raise KeyError(
                f"{name} reads the ('world', ...) state of CrowdEnv ({[k[1] for k in WORLD_KEYS]}), but the "
                f"TensorDict has no 'world' entry. Fix: pass the env's own TensorDicts (env.rollout(T, policy="
                f"model)), or build one with torchrl_crowd.crowds.base.world_tensordict."
            )
        n_humans = self.count_humans(world) if n_humans is None else n_humans
        if n_humans < 1:
            raise EnvMismatchError(f"{name} moves the humans, but this env has none (n_humans=0). Fix: build the "
                                   f"env with n_humans >= 1, or drive the robot alone without a crowd model.")
        holonomic = world.get("holonomic", None)
        if holonomic is None:  # a hand-built world that does not state the kinematics
            return
        env_holonomic = holonomic[..., :n_humans]
        if bool((env_holonomic != (self.kinematics == "holonomic")).any()):
            env_kinematics = "holonomic" if bool(env_holonomic.any()) else "unicycle"
            # a trained crowd's kinematics is fixed by its training run; a rule-based one takes it as an argument
            model_fix = (f"use a crowd trained with env.human_kinematics={env_kinematics}"
                         if self.trained else f"build the model with kinematics={env_kinematics!r}")
            raise EnvMismatchError(
                f"{name}(kinematics={self.kinematics!r}) on an env with human_kinematics={env_kinematics!r}: its "
                f"actions would be read as the wrong commands. Fix: {model_fix}, or the env with "
                f"human_kinematics={self.kinematics!r}."
            )

    # -- the policy -----------------------------------------------------------------------
    @staticmethod
    def count_humans(world: TensorDictBase) -> int:
        """``H``: world slots minus the robot slot (humans are ``0 … H−1``, the robot ``H``)."""
        is_robot = world.get("is_robot")
        n_agents = is_robot.shape[-1]
        return n_agents - int(bool(is_robot[:1].any()))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes ``("humans", "action")`` ``[B, H, 2]`` computed from ``tensordict["world"]``.

        Args:
            tensordict: batch ``[B]`` with the ``"world"`` entries of ``docs/tensordict.md``.

        Returns:
            The same tensordict with ``("humans", "action")`` set.
        """
        world = tensordict.get("world", None)
        n_humans = None if world is None else self.count_humans(world)
        self.check_world(world, n_humans)
        velocity = self.desired_velocity(world, n_humans)
        if velocity.shape[-2:] != (n_humans, 2):
            raise RuntimeError(
                f"{type(self).__name__}.desired_velocity returned shape {tuple(velocity.shape)}, "
                f"expected [B, {n_humans}, 2]"
            )
        action = self.velocity_to_action(world, n_humans, velocity)
        moving = world.get("active")[..., :n_humans] & ~world.get("done")[..., :n_humans]
        action = torch.where(moving.unsqueeze(-1), action, torch.zeros_like(action))
        tensordict.set(HUMAN_ACTION_KEY, action)
        return tensordict


def world_tensordict(
    position: torch.Tensor,
    goal: torch.Tensor,
    velocity: torch.Tensor | None = None,
    heading: torch.Tensor | None = None,
    radius: float | torch.Tensor = 0.3,
    v_pref: float | torch.Tensor = 1.0,
    omega_max: float | torch.Tensor = math.pi,
    walls: torch.Tensor | None = None,
    active: torch.Tensor | None = None,
    done: torch.Tensor | None = None,
    is_robot: torch.Tensor | None = None,
    dt: float = 0.1,
    time: float = 0.0,
    kinematics: str | None = None,
) -> TensorDictBase:
    """Builds a ``[B]`` TensorDict with the ``"world"`` entries of ``CrowdEnv`` from plain tensors.

    For unit tests, scripted scenes and models used outside the env.

    Args:
        position: ``[B, A, 2]`` m.
        goal: ``[B, A, 2]`` m.
        velocity: ``[B, A, 2]`` m/s (default zeros).
        heading: ``[B, A]`` rad (default: towards the goal).
        radius, v_pref, omega_max: numbers or ``[B, A]`` tensors (m, m/s, rad/s).
        walls: ``[B, W, 2, 2]`` segments (default none).
        active, done, is_robot: ``[B, A]`` bool (defaults: all active, none done, no robot).
        dt: step (s). time: time since reset (s).
        kinematics: the humans' kinematics (``"unicycle"`` / ``"holonomic"``) written to
            ``("world", "holonomic")`` as the env does, so models check theirs against it;
            ``None`` leaves the entry out (no check).

    Returns:
        TensorDict with the ``("world", …)`` keys of ``docs/tensordict.md``.
    """
    from tensordict import TensorDict

    position = torch.as_tensor(position, dtype=torch.float32)
    if position.ndim != 3 or position.shape[-1] != 2:
        raise ValueError(f"position must have shape [B, A, 2], got {list(position.shape)}")
    batch, n_agents = position.shape[:2]
    device = position.device
    goal = torch.as_tensor(goal, dtype=torch.float32, device=device)
    if goal.shape != position.shape:
        raise ValueError(f"goal must have the shape of position {list(position.shape)}, got {list(goal.shape)}")
    per_agent = lambda value: torch.as_tensor(value, dtype=torch.float32, device=device).expand(batch, n_agents).clone()  # noqa: E731
    flags = lambda value, default: (  # noqa: E731
        torch.full((batch, n_agents), default, dtype=torch.bool, device=device)
        if value is None else torch.as_tensor(value, dtype=torch.bool, device=device).expand(batch, n_agents).clone()
    )
    if velocity is None:
        velocity = torch.zeros_like(position)
    if heading is None:
        to_goal = goal - position
        heading = torch.atan2(to_goal[..., 1], to_goal[..., 0])
    if walls is None:
        walls = torch.zeros(batch, 0, 2, 2, device=device)
    world = {
        "position": position,
        "velocity": torch.as_tensor(velocity, dtype=torch.float32, device=device),
        "heading": per_agent(heading),
        "goal": goal,
        "radius": per_agent(radius),
        "v_pref": per_agent(v_pref),
        "omega_max": per_agent(omega_max),
        "active": flags(active, True),
        "done": flags(done, False),
        "is_robot": flags(is_robot, False),
        "walls": torch.as_tensor(walls, dtype=torch.float32, device=device),
        "time": torch.full((batch, 1), float(time), device=device),
        "dt": torch.full((batch, 1), float(dt), device=device),
    }
    if kinematics is not None:
        world["holonomic"] = flags(None, check_kinematics(kinematics) == "holonomic") & ~world["is_robot"]
    return TensorDict({"world": TensorDict(world, batch_size=(batch,))}, batch_size=(batch,), device=device)


def integrate(tensordict: TensorDictBase, action: torch.Tensor, kinematics: str = "unicycle") -> TensorDictBase:
    """Moves the humans of a hand-built world one step with the env's kinematics (for scripted tests).

    Unicycle: ``θ ← θ + ω·dt``, ``p ← p + v·dt·(cos θ, sin θ)``; holonomic: ``p ← p + v⃗·dt``.
    Done humans do not move; other agents (the robot) keep their velocity.

    Args:
        tensordict: from :func:`world_tensordict` (or the env), batch ``[B]``.
        action: ``[B, H, 2]`` normalised actions.
        kinematics: ``"unicycle"`` or ``"holonomic"``.

    Returns:
        A new TensorDict with the updated ``"world"`` (time advanced by ``dt``).
    """
    world = tensordict.get("world").clone()
    n_humans = action.shape[1]
    dt = world.get("dt")
    v_pref = world.get("v_pref")[:, :n_humans]
    moving = (world.get("active") & ~world.get("done"))[:, :n_humans]
    position = world.get("position").clone()
    velocity = world.get("velocity").clone()
    heading = world.get("heading").clone()
    if kinematics == "unicycle":
        new_heading = heading[:, :n_humans] + action[..., 1] * world.get("omega_max")[:, :n_humans] * dt
        speed = action[..., 0] * v_pref
        new_velocity = speed.unsqueeze(-1) * torch.stack((torch.cos(new_heading), torch.sin(new_heading)), -1)
    else:
        new_velocity = action * v_pref.unsqueeze(-1)
        new_heading = torch.where(
            new_velocity.norm(dim=-1) > 0, torch.atan2(new_velocity[..., 1], new_velocity[..., 0]), heading[:, :n_humans]
        )
    new_velocity = torch.where(moving.unsqueeze(-1), new_velocity, torch.zeros_like(new_velocity))
    heading[:, :n_humans] = torch.where(moving, new_heading, heading[:, :n_humans])
    velocity[:, :n_humans] = new_velocity
    position = position + velocity * dt.unsqueeze(-1)
    world.set("position", position)
    world.set("velocity", velocity)
    world.set("heading", heading)
    world.set("time", world.get("time") + dt)
    out = tensordict.clone(False)
    out.set("world", world)
    return out
