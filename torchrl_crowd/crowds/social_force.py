"""Social Force Model (Helbing & Molnár, Phys. Rev. E 51, 1995), batched over ``[B, H]``.

Acceleration of human ``α``::

    a_α = (v_α⁰ e_α − v_α) / τ                       driving term (relaxation time τ)
        + Σ_β w(e_α, −f_αβ) f_αβ,   f_αβ = −∇_r V0 exp(−b'/σ)   other agents (robot included)
        + Σ_B −∇_r U0 exp(−d/R)   (pointing away from the wall)  walls

with the 1995 elliptical ``b``: ``2b = sqrt((|r| + |r − s e_β|)² − s²)``, ``r = r_α − r_β``,
``s e_β = v_β Δt`` (the ellipse stretches along the other's motion), and a field-of-view weight
``w = 1`` inside ``±φ`` of the walking direction, ``c`` outside.

**Radius-aware:** the agent potential acts on the surface gap, not the centre distance —
``b' = b − (ρ_α + ρ_β)`` for agents of radii ``ρ`` — so the repulsion at contact is the same for
every body size and discs do not overlap for lack of a radius term (PySocialForce computes ``b``
from centres only and its agents overlap). The wall potential keeps the paper's centre distance
(see :func:`wall_repulsion`).

The new desired velocity is ``v + a·dt`` capped at ``v_pref`` (the env's action space caps speed
at ``v_pref``; Helbing's ``v_max = 1.3 v⁰`` is not reachable here).

One policy call is one tensor function, :func:`social_force_step` (forces, new velocity and the
env action together), which ``compile_force`` runs through ``torch.compile``
(:class:`~torchrl_crowd.sim.compile.MaybeCompiled`): ``"auto"`` compiles from
:data:`AUTO_COMPILE_MIN_HUMANS` humans per call. Eager and compiled compute the same (to float rounding).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from tensordict import TensorDictBase

from torchrl_crowd.crowds.base import (
    CrowdModel,
    cap_speed,
    check_in_range,
    check_positive,
    dot2,
    goal_velocity,
    velocity_to_holonomic_action,
    velocity_to_unicycle_action,
)
from torchrl_crowd.sim.compile import MaybeCompiled, check_compile_choice

#: ``compile_force="auto"`` compiles :func:`social_force_step` once one call moves at least this many
#: humans (``B·H``); below it the compilation (seconds) outweighs the gain (``docs/benchmarks.md``).
AUTO_COMPILE_MIN_HUMANS = 4096

#: the world entries :func:`social_force_step` reads, in its argument order
STEP_KEYS = ("position", "velocity", "radius", "active", "goal", "v_pref", "heading", "omega_max", "dt", "walls")


class Coefficients(NamedTuple):
    """The constants of :class:`SocialForce` that :func:`social_force_acceleration` reads."""

    v0: float
    sigma: float
    tau: float
    delta_t: float
    u0: float
    wall_range: float
    cos_half_fov: float
    out_of_view_weight: float


def pedestrian_repulsion(
    relative_position: torch.Tensor,
    other_velocity: torch.Tensor,
    radius_sum: torch.Tensor,
    v0: float,
    sigma: float,
    delta_t: float,
) -> torch.Tensor:
    """Helbing–Molnár repulsion ``f_αβ = −∇_r V0 exp(−b'/σ)`` on α from β (unit mass, m/s²).

    Args:
        relative_position: ``[..., 2]`` ``r = r_α − r_β`` (m).
        other_velocity: ``[..., 2]`` velocity of β (m/s); ``s e_β = v_β Δt``.
        radius_sum: ``[...]`` ``ρ_α + ρ_β`` (m), subtracted from ``b``.
        v0: potential strength ``V0`` (m²/s²).
        sigma: potential range ``σ`` (m).
        delta_t: step ``Δt`` of the ellipse (s).

    Returns:
        ``[..., 2]`` force on α.
    """
    step = other_velocity * delta_t  # s·e_β
    step_length = step.norm(dim=-1)
    ahead = relative_position - step  # r − s e_β
    d1 = relative_position.norm(dim=-1).clamp_min(1e-9)
    d2 = ahead.norm(dim=-1).clamp_min(1e-9)
    b = 0.5 * ((d1 + d2) ** 2 - step_length**2).clamp_min(1e-18).sqrt()
    gap = b - radius_sum
    magnitude = v0 / sigma * torch.exp(-gap / sigma)
    # ∇_r b = (d1 + d2) / (4 b) · (r / d1 + (r − s e) / d2)
    grad_b = ((d1 + d2) / (4.0 * b.clamp_min(1e-9))).unsqueeze(-1) * (
        relative_position / d1.unsqueeze(-1) + ahead / d2.unsqueeze(-1)
    )
    return magnitude.unsqueeze(-1) * grad_b


def wall_repulsion(position: torch.Tensor, walls: torch.Tensor, u0: float, wall_range: float) -> torch.Tensor:
    """Sum of wall forces ``(U0 / R) exp(−d/R) n`` over the segments (m/s²).

    ``d`` is the distance from the agent's centre to the nearest point of the wall, as in the 1995
    paper (its ``R = 0.2 m`` was chosen for centre distances: a 0.3 m disc touching a wall feels
    ``11 m/s²``, while measuring ``d`` from the disc's surface would push humans 0.5 m away from
    any wall and keep them from goals near walls).

    Args:
        position: ``[B, H, 2]`` m.
        walls: ``[B, W, 2, 2]`` segments (start, end), m.
        u0: potential strength ``U0`` (m²/s²).
        wall_range: potential range ``R`` (m).

    Returns:
        ``[B, H, 2]``; zeros when ``W = 0``.
    """
    if walls.shape[1] == 0:
        return torch.zeros_like(position)
    start = walls[:, None, :, 0]  # [B, 1, W, 2]
    segment = walls[:, None, :, 1] - start
    pos = position.unsqueeze(2)
    s = (dot2(pos - start, segment) / dot2(segment, segment).clamp_min(1e-12)).clamp(0.0, 1.0)
    away = pos - (start + s.unsqueeze(-1) * segment)  # from the nearest wall point to the agent
    distance = away.norm(dim=-1).clamp_min(1e-9)
    magnitude = u0 / wall_range * torch.exp(-distance / wall_range)
    return (magnitude / distance).unsqueeze(-1).mul(away).sum(dim=2)


class SocialForce(CrowdModel):
    """Helbing–Molnár social force crowd (radius-aware), with presets :func:`sfm_a` and :func:`sfm_c`.

    Defaults are the 1995 paper's: ``V0 = 2.1 m²/s²``, ``σ = 0.3 m``, ``τ = 0.5 s``, ``Δt = 2 s``,
    ``U0 = 10 m²/s²``, ``R = 0.2 m``, field of view ``2φ = 200°`` with weight ``c = 0.5`` behind.

    Args:
        v0: agent repulsion strength ``V0`` (m²/s²).
        sigma: agent repulsion range ``σ`` (m).
        tau: relaxation time of the driving term (s).
        delta_t: ellipse step ``Δt`` (s).
        u0: wall repulsion strength ``U0`` (m²/s²).
        wall_range: wall repulsion range ``R`` (m).
        fov_deg: full field of view ``2φ`` (degrees, in ``[0, 360]``).
        out_of_view_weight: weight ``c ∈ [0, 1]`` of agents outside the field of view.
        kinematics: ``"unicycle"`` or ``"holonomic"`` humans.
        compile_force: ``torch.compile`` :func:`social_force_step`: ``"auto"`` (default) once one
            call moves at least :data:`AUTO_COMPILE_MIN_HUMANS` humans (``B·H``), ``True`` always,
            ``False`` never. Compiling takes seconds per input shape (a one-line
            :class:`~torchrl_crowd.sim.compile.CompileNotice` says so); a failed compilation falls
            back to the eager function with a warning. Both compute the same.

    Example:
        >>> from torchrl_crowd.envs import CrowdEnv
        >>> env = CrowdEnv("square_cross", num_envs=2, n_humans=4, robot=False, scans=False)
        >>> rollout = env.rollout(50, policy=sfm_c())
    """

    def __init__(
        self,
        v0: float = 2.1,
        sigma: float = 0.3,
        tau: float = 0.5,
        delta_t: float = 2.0,
        u0: float = 10.0,
        wall_range: float = 0.2,
        fov_deg: float = 200.0,
        out_of_view_weight: float = 0.5,
        kinematics: str = "unicycle",
        compile_force: bool | str = "auto",
    ) -> None:
        super().__init__(kinematics=kinematics)
        self.v0 = check_positive("v0", v0, allow_zero=True)
        self.sigma = check_positive("sigma", sigma)
        self.tau = check_positive("tau", tau)
        self.delta_t = check_positive("delta_t", delta_t, allow_zero=True)
        self.u0 = check_positive("u0", u0, allow_zero=True)
        self.wall_range = check_positive("wall_range", wall_range)
        self.fov_deg = check_in_range("fov_deg", fov_deg, 0.0, 360.0)
        self.out_of_view_weight = check_in_range("out_of_view_weight", out_of_view_weight, 0.0, 1.0)
        self._cos_half_fov = math.cos(math.radians(self.fov_deg) / 2)
        self.compile_force = check_compile_choice("compile_force", compile_force)
        # batch-innermost inputs: the compiled loops run along the batch, vectorised (~3x faster on CPU)
        self._step = MaybeCompiled(social_force_step, "the social force", self.compile_force, AUTO_COMPILE_MIN_HUMANS,
                                   batch_innermost=True)
        self._tracked = None

    @property
    def coefficients(self) -> Coefficients:
        """The constants of the force, as :func:`social_force_acceleration` takes them."""
        return Coefficients(self.v0, self.sigma, self.tau, self.delta_t, self.u0, self.wall_range,
                            self._cos_half_fov, self.out_of_view_weight)

    def acceleration(self, world: TensorDictBase, n_humans: int) -> torch.Tensor:
        """Total social force on every human ``[B, H, 2]`` (m/s², unit mass)."""
        return social_force_acceleration(*(world.get(key) for key in STEP_KEYS[:6]), world.get("dt"),
                                         world.get("walls"), n_humans, self.coefficients)

    def desired_velocity(self, world: TensorDictBase, n_humans: int) -> torch.Tensor:
        """``v + a·dt`` capped at ``v_pref`` ``[B, H, 2]`` (m/s).

        The env action of that velocity is computed in the same (possibly compiled) call;
        :meth:`velocity_to_action`, which runs right after in the same forward call, returns it.
        """
        velocity, action = self._step(world.batch_size[0] * n_humans, *(world.get(key) for key in STEP_KEYS),
                                      n_humans, self.coefficients, self.kinematics)
        self._tracked = (velocity, action)
        return velocity

    def velocity_to_action(self, world: TensorDictBase, n_humans: int, velocity: torch.Tensor) -> torch.Tensor:
        """The action :meth:`desired_velocity` computed with ``velocity``; the base conversion for any other."""
        tracked, self._tracked = self._tracked, None
        if tracked is not None and velocity is tracked[0]:
            return tracked[1]
        return super().velocity_to_action(world, n_humans, velocity)


def social_force_acceleration(
    position: torch.Tensor,
    velocity: torch.Tensor,
    radius: torch.Tensor,
    active: torch.Tensor,
    goal: torch.Tensor,
    v_pref: torch.Tensor,
    dt: torch.Tensor,
    walls: torch.Tensor,
    n_humans: int,
    coefficients: Coefficients,
) -> torch.Tensor:
    """Total social force on every human (m/s², unit mass): driving + agents (field of view) + walls.

    Args:
        position, velocity, goal: ``[B, A, 2]`` of every agent (humans are ``0 … H−1``).
        radius, v_pref: ``[B, A]`` m, m/s; active: ``[B, A]`` bool (inactive agents exert no force).
        dt: ``[B, 1]`` s. walls: ``[B, W, 2, 2]``. n_humans: ``H``.
        coefficients: the model's constants.

    Returns:
        ``[B, H, 2]``.
    """
    c = coefficients
    own_position, own_velocity = position[:, :n_humans], velocity[:, :n_humans]
    desired = goal_velocity(own_position, goal[:, :n_humans], v_pref[:, :n_humans], dt)
    driving = (desired - own_velocity) / c.tau

    n_agents = position.shape[1]
    relative_position = own_position.unsqueeze(2) - position.unsqueeze(1)  # r_α − r_β, [B, H, A, 2]
    other_velocity = velocity.unsqueeze(1).expand(-1, n_humans, -1, -1)
    radius_sum = radius[:, :n_humans].unsqueeze(-1) + radius.unsqueeze(1)
    force = pedestrian_repulsion(relative_position, other_velocity, radius_sum, c.v0, c.sigma, c.delta_t)
    # Field of view around the walking direction e_α (towards the goal).
    walking_direction = desired / desired.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    in_view = dot2(walking_direction.unsqueeze(2), -force) >= force.norm(dim=-1) * c.cos_half_fov
    weight = torch.where(in_view, 1.0, c.out_of_view_weight)
    not_self = ~torch.eye(n_humans, n_agents, dtype=torch.bool, device=position.device)  # [H, A]
    weight = weight * (active.unsqueeze(1) & not_self)
    interaction = (weight.unsqueeze(-1) * force).sum(dim=2)

    return driving + interaction + wall_repulsion(own_position, walls, c.u0, c.wall_range)


def social_force_step(
    position: torch.Tensor,
    velocity: torch.Tensor,
    radius: torch.Tensor,
    active: torch.Tensor,
    goal: torch.Tensor,
    v_pref: torch.Tensor,
    heading: torch.Tensor,
    omega_max: torch.Tensor,
    dt: torch.Tensor,
    walls: torch.Tensor,
    n_humans: int,
    coefficients: Coefficients,
    kinematics: str,
) -> tuple[torch.Tensor, torch.Tensor]:
    """One policy call as one tensor function (what ``compile_force`` compiles).

    Args:
        position … walls: the world entries :data:`STEP_KEYS` (shapes of
            :func:`social_force_acceleration`; heading, omega_max ``[B, A]``).
        n_humans: ``H``. coefficients: the model's constants.
        kinematics: ``"unicycle"`` or ``"holonomic"``.

    Returns:
        ``(velocity [B, H, 2], action [B, H, 2])``: ``v + a·dt`` capped at ``v_pref`` (m/s), and the
        env action of that velocity (:meth:`CrowdModel.velocity_to_action`).
    """
    accel = social_force_acceleration(position, velocity, radius, active, goal, v_pref, dt, walls, n_humans,
                                      coefficients)
    own_v_pref = v_pref[:, :n_humans]
    new_velocity = cap_speed(velocity[:, :n_humans] + accel * dt.unsqueeze(-1), own_v_pref)
    if kinematics == "holonomic":
        return new_velocity, velocity_to_holonomic_action(new_velocity, own_v_pref)
    return new_velocity, velocity_to_unicycle_action(new_velocity, heading[:, :n_humans], own_v_pref,
                                                     omega_max[:, :n_humans], dt)


def sfm_a(**kwargs) -> SocialForce:
    """Aggressive social force crowd SFM-A of the paper: ``[V0, σ] = [10, 0.3]``.

    Args:
        **kwargs: other :class:`SocialForce` arguments.
    """
    return SocialForce(v0=10.0, sigma=0.3, **kwargs)


def sfm_c(**kwargs) -> SocialForce:
    """Conservative social force crowd SFM-C of the paper: ``[V0, σ] = [5, 1.5]``.

    Args:
        **kwargs: other :class:`SocialForce` arguments.
    """
    return SocialForce(v0=5.0, sigma=1.5, **kwargs)
