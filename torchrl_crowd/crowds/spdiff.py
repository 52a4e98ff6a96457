"""SPDiff: a social-physics-informed diffusion crowd (Chen et al., AAAI 2024), batched over ``[B, H]``.

Every ``model_dt`` seconds each human draws its next acceleration from a conditional diffusion
model ``p(a | history, destination, neighbours)`` and walks the velocity
``v_next = v + a · model_dt`` until the next draw (capped at its ``v_pref``, the env's speed
limit). The acceleration is denoised by :class:`SPDiffDenoiser`, which predicts the clean
acceleration ``â₀`` from the noisy one ``a_t`` as a sum of three terms:

* the **driving force** of the social force model, ``(v_pref · ê_goal − v) / τ`` (``τ`` learned),
* an **interaction force** ``Σ_j α_ij r̂_ij + β_ij (v_j − v_i)`` over the nearest neighbours, with
  scalar weights ``α, β`` from a message network (the EGNN-style, force-shaped aggregation of the
  original's interaction module),
* a residual from the history, the noisy acceleration and the diffusion step.

**Equivariance.** Every vector enters in the human's own frame — origin at its position,
first axis towards its goal (its velocity when it stands on its goal, the world x axis when it also
stands still) — and the output is rotated back. The denoiser is therefore exactly equivariant to
rotations and invariant to translations of the whole scene (``tests/test_crowds_spdiff.py``
checks it on random scenes); the Gaussian noise is isotropic, so the sampled accelerations are
equivariant in distribution as well.

**Samplers.** The noise schedule is the original's: 50 steps, ``β`` linear in ``[1e-4, 0.05]``.
``sampler="ddpm"`` runs the 50 ancestral steps; ``sampler="ddim"`` (the default) runs the
deterministic DDIM update (Song et al., ICLR 2021; ``eta`` > 0 adds its stochastic part) on
``sample_steps`` evenly spaced steps of the same schedule. Both use the same network: it predicts
``â₀``, from which DDIM's noise estimate is ``(a_t − √ᾱ_t â₀) / √(1 − ᾱ_t)``.

Example:
    >>> from torchrl_crowd.crowds import SPDiff
    >>> from torchrl_crowd.envs import CrowdEnv
    >>> crowd = SPDiff.load("spdiff/ucy")                        # the shipped UCY model
    >>> env = CrowdEnv("square_cross", num_envs=2, n_humans=4, robot=False, scans=False)
    >>> rollout = env.rollout(40, policy=crowd)
"""
from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn

from torchrl_crowd.crowds.base import CrowdModel, cap_speed, check_in_range, check_positive, check_positive_int

__all__ = ["SPDiff", "SPDiffConfig", "SPDiffDenoiser", "NoiseSchedule", "local_frame", "neighbour_context",
           "SAMPLERS", "FORMAT"]

#: the samplers of :meth:`SPDiff.sample_acceleration`
SAMPLERS = ("ddim", "ddpm")
#: format tag of an SPDiff checkpoint / zoo file
FORMAT = "torchrl_crowd.spdiff/1"
_ZOO = Path(__file__).resolve().parent.parent / "zoo"
# Below this length (m or m/s) a vector has no usable direction for the local frame.
_NO_DIRECTION = 1e-3
# m/s: a human slower than this at a reset starts with a walking history (SPDiff.reset)
_AT_REST = 0.05

HISTORY_KEY = ("humans", "spdiff_history")
COMMAND_KEY = ("humans", "spdiff_command")


@dataclass
class SPDiffConfig:
    """Sizes of the denoiser and of its inputs (stored in every checkpoint).

    Attributes:
        history: ``K`` past velocities the model reads (one per ``model_dt``, the newest is the current one).
        neighbours: ``M`` nearest other agents read (within ``neighbour_radius``).
        neighbour_radius: m; farther agents are ignored.
        hidden: width of the message and decoder networks.
        time_embedding: width of the sinusoidal diffusion-step embedding.
        diffusion_steps: ``T`` of the noise schedule (the original's 50).
        beta_start, beta_end: the linear ``β`` schedule.
        model_dt: s between two accelerations (the data's step).
        acceleration_scale: m/s² per unit of the diffused variable (the training data's std).
        tau_init: initial relaxation time of the driving force (s).
    """

    history: int = 4
    neighbours: int = 6
    neighbour_radius: float = 4.0
    hidden: int = 64
    time_embedding: int = 16
    diffusion_steps: int = 50
    beta_start: float = 1e-4
    beta_end: float = 0.05
    model_dt: float = 0.4
    acceleration_scale: float = 1.0
    tau_init: float = 1.0

    def __post_init__(self) -> None:
        check_positive_int("history", self.history)
        check_positive_int("neighbours", self.neighbours)
        check_positive("neighbour_radius", self.neighbour_radius)
        check_positive_int("hidden", self.hidden)
        if check_positive_int("time_embedding", self.time_embedding) % 2:
            raise ValueError(f"time_embedding must be even (sin and cos pairs), got {self.time_embedding}")
        check_positive_int("diffusion_steps", self.diffusion_steps)
        check_in_range("beta_start", self.beta_start, 1e-8, 0.999)
        check_in_range("beta_end", self.beta_end, self.beta_start, 0.999)
        check_positive("model_dt", self.model_dt)
        check_positive("acceleration_scale", self.acceleration_scale)
        check_positive("tau_init", self.tau_init)


# ------------------------------------------------------------------------------ geometry
def local_frame(position: torch.Tensor, goal: torch.Tensor, velocity: torch.Tensor) -> torch.Tensor:
    """Unit first axis ``[..., 2]`` of each agent's frame: towards its goal, else along its velocity, else world x.

    Args:
        position, goal, velocity: ``[..., 2]`` (m, m, m/s), world frame.

    Returns:
        ``[..., 2]`` unit vectors ``e₁``; the second axis is ``e₂ = (−e₁ᵧ, e₁ₓ)``.
    """
    to_goal = goal - position
    goal_norm = to_goal.norm(dim=-1, keepdim=True)
    speed = velocity.norm(dim=-1, keepdim=True)
    world_x = torch.zeros_like(to_goal)
    world_x[..., 0] = 1.0
    axis = torch.where(speed > _NO_DIRECTION, velocity / speed.clamp_min(_NO_DIRECTION), world_x)
    return torch.where(goal_norm > _NO_DIRECTION, to_goal / goal_norm.clamp_min(_NO_DIRECTION), axis)


def to_local(vector: torch.Tensor, axis: torch.Tensor) -> torch.Tensor:
    """World vectors ``[..., (n,) 2]`` in the frame of ``axis`` ``[..., 2]`` (broadcast over ``n`` when given)."""
    if vector.ndim == axis.ndim + 1:
        axis = axis.unsqueeze(-2)
    x = vector[..., 0] * axis[..., 0] + vector[..., 1] * axis[..., 1]
    y = -vector[..., 0] * axis[..., 1] + vector[..., 1] * axis[..., 0]
    return torch.stack((x, y), dim=-1)


def to_world(vector: torch.Tensor, axis: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`to_local` for ``[..., 2]`` vectors."""
    x = vector[..., 0] * axis[..., 0] - vector[..., 1] * axis[..., 1]
    y = vector[..., 0] * axis[..., 1] + vector[..., 1] * axis[..., 0]
    return torch.stack((x, y), dim=-1)


def neighbour_context(
    position: torch.Tensor, velocity: torch.Tensor, available: torch.Tensor, n_query: int, k: int, radius: float,
    body_radius: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The ``k`` nearest available other agents of each of the first ``n_query`` agents.

    Args:
        position: ``[..., A, 2]`` m.
        velocity: ``[..., A, 2]`` m/s.
        available: ``[..., A]`` bool, agents that can be seen (present, not gone).
        n_query: the agents ``0 … n_query−1`` whose neighbours are wanted (the humans).
        k: neighbours per agent (fewer agents: the rest is masked).
        radius: m; farther agents are masked.
        body_radius: ``[..., A]`` disc radii (m), gathered for the neighbours (default: zeros).

    Returns:
        ``(positions [..., n_query, k, 2], velocities [..., n_query, k, 2], mask [..., n_query, k],
        radii [..., n_query, k])``, world frame; masked slots hold zeros.
    """
    n_agents = position.shape[-2]
    query = position[..., :n_query, :]
    distance = (query.unsqueeze(-2) - position.unsqueeze(-3)).norm(dim=-1)  # [..., n, A]
    eye = torch.zeros(n_query, n_agents, dtype=torch.bool, device=position.device)
    eye[torch.arange(n_query), torch.arange(n_query)] = True
    visible = available.unsqueeze(-2) & ~eye & (distance <= radius)
    distance = torch.where(visible, distance, torch.full_like(distance, math.inf))
    k_eff = min(k, n_agents)
    nearest, index = torch.topk(distance, k_eff, dim=-1, largest=False)  # [..., n, k_eff]
    mask = torch.isfinite(nearest)
    batch_shape = position.shape[:-2]
    gather = lambda values: torch.gather(  # noqa: E731
        values.unsqueeze(-3).expand(*batch_shape, n_query, n_agents, 2), -2,
        index.unsqueeze(-1).expand(*index.shape, 2))
    positions = gather(position) * mask.unsqueeze(-1)
    velocities = gather(velocity) * mask.unsqueeze(-1)
    if body_radius is None:
        body_radius = torch.zeros_like(position[..., 0])
    radii = torch.gather(body_radius.unsqueeze(-2).expand(*batch_shape, n_query, n_agents), -1, index) * mask
    if k_eff < k:  # pad to k slots so the network always sees the same width
        pad = k - k_eff
        positions = torch.cat([positions, positions.new_zeros(*positions.shape[:-2], pad, 2)], dim=-2)
        velocities = torch.cat([velocities, velocities.new_zeros(*velocities.shape[:-2], pad, 2)], dim=-2)
        mask = torch.cat([mask, mask.new_zeros(*mask.shape[:-1], pad)], dim=-1)
        radii = torch.cat([radii, radii.new_zeros(*radii.shape[:-1], pad)], dim=-1)
    return positions, velocities, mask, radii


# ------------------------------------------------------------------------------ diffusion
class NoiseSchedule(nn.Module):
    """Linear-β variance schedule with the quantities both samplers need.

    Buffers (index ``t = 0 … T``, ``t = 0`` the clean data): ``betas [T+1]``, ``alpha_bars [T+1]``.

    Args:
        steps: ``T``.
        beta_start, beta_end: ``β_1`` and ``β_T``.
    """

    def __init__(self, steps: int, beta_start: float, beta_end: float) -> None:
        super().__init__()
        betas = torch.cat([torch.zeros(1, dtype=torch.float64), torch.linspace(beta_start, beta_end, steps, dtype=torch.float64)])
        alpha_bars = torch.cumprod(1.0 - betas, dim=0)
        self.steps = steps
        self.register_buffer("betas", betas.float(), persistent=False)
        self.register_buffer("alpha_bars", alpha_bars.float(), persistent=False)

    def add_noise(self, clean: torch.Tensor, step: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """``x_t = √ᾱ_t x₀ + √(1 − ᾱ_t) ε`` for ``clean, noise [N, 2]`` and integer ``step [N]`` in ``1 … T``."""
        alpha_bar = self.alpha_bars[step].unsqueeze(-1)
        return alpha_bar.sqrt() * clean + (1.0 - alpha_bar).sqrt() * noise

    def ddim_step(self, noisy: torch.Tensor, clean_estimate: torch.Tensor, step: int, previous: int,
                  eta: float, noise: torch.Tensor | None) -> torch.Tensor:
        """One DDIM update from step ``step`` to ``previous < step`` (``eta = 1`` matches DDPM's variance)."""
        alpha_bar, alpha_bar_prev = self.alpha_bars[step], self.alpha_bars[previous]
        eps = (noisy - alpha_bar.sqrt() * clean_estimate) / (1.0 - alpha_bar).sqrt()
        sigma = eta * ((1 - alpha_bar_prev) / (1 - alpha_bar) * (1 - alpha_bar / alpha_bar_prev)).clamp_min(0).sqrt()
        direction = (1.0 - alpha_bar_prev - sigma**2).clamp_min(0).sqrt() * eps
        out = alpha_bar_prev.sqrt() * clean_estimate + direction
        if eta > 0 and noise is not None:
            out = out + sigma * noise
        return out

    def ddpm_step(self, noisy: torch.Tensor, clean_estimate: torch.Tensor, step: int, noise: torch.Tensor) -> torch.Tensor:
        """One ancestral step ``t → t−1`` with the posterior ``q(x_{t−1} | x_t, x̂₀)`` (no noise at ``t = 1``)."""
        beta, alpha_bar, alpha_bar_prev = self.betas[step], self.alpha_bars[step], self.alpha_bars[step - 1]
        coef_clean = alpha_bar_prev.sqrt() * beta / (1.0 - alpha_bar)
        coef_noisy = (1.0 - beta).sqrt() * (1.0 - alpha_bar_prev) / (1.0 - alpha_bar)
        mean = coef_clean * clean_estimate + coef_noisy * noisy
        if step == 1:
            return mean
        variance = (1.0 - alpha_bar_prev) / (1.0 - alpha_bar) * beta
        return mean + variance.sqrt() * noise


def _mlp(sizes: list[int], final_activation: bool = False) -> nn.Sequential:
    layers: list[nn.Module] = []
    for index, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(n_in, n_out))
        if index < len(sizes) - 2 or final_activation:
            layers.append(nn.SiLU())
    return nn.Sequential(*layers)


class SPDiffDenoiser(nn.Module):
    """Predicts the clean acceleration ``â₀`` (m/s², world frame) from a noisy one, per agent.

    All inputs are world-frame tensors with any batch shape ``[...]`` (``[B, H]`` in the env,
    ``[N]`` in training); see the module docstring for the three terms and the local frame.

    Args:
        config: :class:`SPDiffConfig`.
    """

    def __init__(self, config: SPDiffConfig) -> None:
        super().__init__()
        self.config = config
        hidden = config.hidden
        self_features = 2 * config.history + 3  # local history, goal distance, v_pref, speed
        self.self_encoder = _mlp([self_features + config.time_embedding, hidden, hidden], final_activation=True)
        # edge input: relative position (2), its length (1), neighbour velocity (2), relative velocity (2)
        self.message = _mlp([hidden + 7, hidden, hidden], final_activation=True)
        self.force_weights = nn.Linear(hidden, 2)  # α (along r̂_ij), β (along v_j − v_i)
        self.decoder = _mlp([2 * hidden + 2 + config.time_embedding, 2 * hidden, hidden, 2])
        # τ = softplus(raw): the driving force's relaxation time stays positive
        self.raw_tau = nn.Parameter(torch.tensor(math.log(math.expm1(config.tau_init))))
        nn.init.zeros_(self.force_weights.weight)
        nn.init.zeros_(self.force_weights.bias)
        frequencies = torch.exp(-math.log(1000.0) * torch.arange(config.time_embedding // 2) / (config.time_embedding // 2))
        self.register_buffer("frequencies", frequencies, persistent=False)

    @property
    def tau(self) -> torch.Tensor:
        """Relaxation time of the driving force (s)."""
        return nn.functional.softplus(self.raw_tau)

    def embed_step(self, step: torch.Tensor) -> torch.Tensor:
        """Sinusoidal embedding ``[..., time_embedding]`` of integer diffusion steps ``[...]``."""
        angle = (step.float() / self.config.diffusion_steps * 1000.0).unsqueeze(-1) * self.frequencies
        return torch.cat([angle.sin(), angle.cos()], dim=-1)

    def forward(
        self,
        noisy_acceleration: torch.Tensor,
        step: torch.Tensor,
        position: torch.Tensor,
        goal: torch.Tensor,
        v_pref: torch.Tensor,
        history: torch.Tensor,
        neighbour_position: torch.Tensor,
        neighbour_velocity: torch.Tensor,
        neighbour_mask: torch.Tensor,
    ) -> torch.Tensor:
        """Clean-acceleration estimate.

        Args:
            noisy_acceleration: ``[..., 2]`` ``a_t`` in diffusion units (m/s² / ``acceleration_scale``).
            step: ``[...]`` int64 diffusion step in ``1 … T``.
            position: ``[..., 2]`` m.
            goal: ``[..., 2]`` m.
            v_pref: ``[...]`` m/s.
            history: ``[..., K, 2]`` past velocities (m/s), oldest first; the last is the current velocity.
            neighbour_position, neighbour_velocity: ``[..., M, 2]`` (m, m/s).
            neighbour_mask: ``[..., M]`` bool, real neighbours.

        Returns:
            ``[..., 2]`` ``â₀`` in diffusion units, world frame.
        """
        config = self.config
        velocity = history[..., -1, :]
        axis = local_frame(position, goal, velocity)
        scale = config.acceleration_scale
        time = self.embed_step(step)
        goal_distance = (goal - position).norm(dim=-1)
        history_local = to_local(history, axis)  # [..., K, 2]
        own = torch.cat([history_local.flatten(-2), goal_distance.unsqueeze(-1), v_pref.unsqueeze(-1),
                         velocity.norm(dim=-1, keepdim=True), time], dim=-1)
        own_embedding = self.self_encoder(own)  # [..., hidden]

        relative = to_local(neighbour_position - position.unsqueeze(-2), axis)  # [..., M, 2]
        distance = relative.norm(dim=-1, keepdim=True)
        neighbour_velocity_local = to_local(neighbour_velocity, axis)
        relative_velocity = neighbour_velocity_local - to_local(velocity, axis).unsqueeze(-2)
        edges = torch.cat([own_embedding.unsqueeze(-2).expand(*relative.shape[:-1], -1), relative, distance,
                           neighbour_velocity_local, relative_velocity], dim=-1)
        mask = neighbour_mask.unsqueeze(-1).to(relative.dtype)
        messages = self.message(edges) * mask  # [..., M, hidden]
        weights = self.force_weights(messages) * mask  # [..., M, 2]
        direction = relative / distance.clamp_min(1e-3)
        # pushed away from (α < 0) or drawn towards neighbours, and aligned with their relative motion
        interaction = (weights[..., :1] * direction + weights[..., 1:] * relative_velocity).sum(-2)

        decoder_input = torch.cat([own_embedding, messages.sum(-2), to_local(noisy_acceleration, axis), time], dim=-1)
        residual = self.decoder(decoder_input)
        # the goal-driving force of the social force model, in the local frame its direction is (1, 0)
        desired = torch.zeros_like(residual)
        desired[..., 0] = v_pref
        driving = (desired - to_local(velocity, axis)) / self.tau
        return to_world(driving / scale + interaction + residual, axis)


# ------------------------------------------------------------------------------ the crowd
class SPDiff(CrowdModel):
    """The SPDiff crowd: humans walk the accelerations drawn from :class:`SPDiffDenoiser`.

    A new acceleration is drawn for every human when the env time is a multiple of
    ``model_dt`` (the data's 0.4 s for the shipped model; ``model_dt`` must be a multiple of the
    env's ``dt``); between draws the human keeps its commanded velocity. The model reads only
    the ``"world"`` state (no scans) and sees every other present agent, the robot included,
    as a pedestrian. Its state, carried by :class:`~torchrl_crowd.transforms.CrowdDriver` and
    by the replay, is ``("humans", "spdiff_history")`` ``[B, H, K, 2]`` (the last ``K`` velocities
    at ``model_dt``, m/s) and ``("humans", "spdiff_command")`` ``[B, H, 2]`` (the held velocity).

    Args:
        denoiser: a trained :class:`SPDiffDenoiser` (see :meth:`load`).
        sampler: ``"ddim"`` (default, ``sample_steps`` steps) or ``"ddpm"`` (all ``T`` steps).
        sample_steps: DDIM steps (``1 … T``); ignored by ``"ddpm"``.
        eta: DDIM stochasticity in ``[0, 1]`` (0: deterministic given the initial noise).
        kinematics: ``"unicycle"`` (the env default) or ``"holonomic"``.
        seed: seeds the model's own noise generator (``None``: torch's global RNG).
        contact_guidance: fraction in ``[0, 1]`` of a predicted overlap removed at every denoising
            step (0, the default, samples the trained model as is). With ``g > 0`` the clean
            estimate ``â₀`` is corrected by ``g · Σ_j o_j û_j / Δ²``, where ``o_j`` is how far the
            human's next position (walking ``v + â₀Δ`` for ``Δ = model_dt``) would overlap
            neighbour ``j``'s next position (constant velocity), plus ``contact_margin``, and ``û_j``
            points away from it: a physics guidance of the sampler that the original does not have
            (docs/spdiff.md).
        contact_margin: m added to the sum of the two radii by the guidance.
    """

    state_keys = (HISTORY_KEY, COMMAND_KEY)

    def __init__(self, denoiser: SPDiffDenoiser, sampler: str = "ddim", sample_steps: int = 5, eta: float = 0.0,
                 kinematics: str = "unicycle", seed: int | None = None, contact_guidance: float = 0.0,
                 contact_margin: float = 0.05) -> None:
        super().__init__(kinematics=kinematics)
        if sampler not in SAMPLERS:
            raise ValueError(f"SPDiff: unknown sampler {sampler!r}; choose one of {SAMPLERS}")
        self.denoiser = denoiser
        self.config = denoiser.config
        self.schedule = NoiseSchedule(self.config.diffusion_steps, self.config.beta_start, self.config.beta_end)
        self.sampler = sampler
        steps = check_positive_int("sample_steps", sample_steps)
        if steps > self.config.diffusion_steps:
            raise ValueError(f"SPDiff: sample_steps={steps} exceeds the schedule's {self.config.diffusion_steps} steps")
        self.sample_steps = steps
        self.eta = check_in_range("eta", eta, 0.0, 1.0)
        self.contact_guidance = check_in_range("contact_guidance", contact_guidance, 0.0, 1.0)
        self.contact_margin = check_positive("contact_margin", contact_margin, allow_zero=True)
        self.seed = seed
        self._generator: torch.Generator | None = None
        self.card: dict[str, Any] = {}
        self.denoiser.eval()

    # ------------------------------------------------------------------------ persistence
    @classmethod
    def load(cls, name_or_path: str | os.PathLike = "spdiff/ucy", device: torch.device | str = "cpu",
             **kwargs) -> "SPDiff":
        """An SPDiff crowd from a zoo name (``"spdiff/ucy"``), a training checkpoint or a run directory.

        Args:
            name_or_path: ``NAME`` of ``torchrl_crowd/zoo/NAME.pt``, a ``.pt`` file, or ``RUN_DIR``
                (its ``checkpoints/last.pt``).
            device: device of the network (the env's device).
            **kwargs: :class:`SPDiff` options (``sampler``, ``sample_steps``, ``eta``, ``kinematics``, ``seed``).

        Raises:
            FileNotFoundError: nothing found (the message lists the SPDiff models of the zoo).
            ValueError: the file is not an SPDiff checkpoint.
        """
        path = Path(name_or_path)
        candidates = [path, path / "checkpoints" / "last.pt", _ZOO / f"{path.as_posix()}.pt", _ZOO / "spdiff" / f"{path.as_posix()}.pt"]
        found = next((candidate for candidate in candidates if candidate.is_file()), None)
        if found is None:
            names = sorted(p.relative_to(_ZOO).with_suffix("").as_posix() for p in (_ZOO / "spdiff").glob("*.pt")) \
                if (_ZOO / "spdiff").is_dir() else []
            raise FileNotFoundError(f"SPDiff.load: no checkpoint at {str(name_or_path)!r} (tried a file, "
                                    f"RUN_DIR/checkpoints/last.pt and the zoo {names}). Fix: train one with "
                                    f"`torchrl-crowd train recipes/crowd/spdiff.yaml` and pass its run directory.")
        state = torch.load(found, map_location=device, weights_only=False)
        if not isinstance(state, dict) or state.get("format") != FORMAT:
            raise ValueError(f"SPDiff.load: {found} is not an SPDiff checkpoint (format tag "
                             f"{state.get('format') if isinstance(state, dict) else None!r}, expected {FORMAT!r}).")
        denoiser = SPDiffDenoiser(SPDiffConfig(**state["config"])).to(device)
        denoiser.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in state["model"].items()})
        model = cls(denoiser, **kwargs)
        model.card = dict(state.get("card") or {})
        return model.to(device)

    def state_dict_payload(self, half: bool = False) -> dict[str, Any]:
        """What :meth:`load` reads: the format tag, the config and the weights (fp16 with ``half``)."""
        weights = {k: (v.half() if half and v.is_floating_point() else v).detach().cpu().clone()
                   for k, v in self.denoiser.state_dict().items()}
        return {"format": FORMAT, "config": asdict(self.config), "model": weights, "card": dict(self.card)}

    # ------------------------------------------------------------------------ sampling
    def _noise(self, shape, device) -> torch.Tensor:
        if self.seed is None:
            return torch.randn(shape, device=device)
        if self._generator is None or self._generator.device != torch.device(device):
            self._generator = torch.Generator(device=device)
            self._generator.manual_seed(int(self.seed))
        return torch.randn(shape, device=device, generator=self._generator)

    def step_sequence(self) -> list[int]:
        """The diffusion steps visited, from ``T`` down to 1."""
        total = self.config.diffusion_steps
        if self.sampler == "ddpm":
            return list(range(total, 0, -1))
        steps = torch.linspace(total, 1, self.sample_steps).round().long().tolist()
        return sorted(set(steps), reverse=True)

    def _guide(self, clean: torch.Tensor, position, history, neighbour_position, neighbour_velocity, neighbour_mask,
               contact_distance) -> torch.Tensor:
        """``clean`` (diffusion units) pushed out of the next-step overlaps (see ``contact_guidance``)."""
        dt, scale = self.config.model_dt, self.config.acceleration_scale
        next_position = position + (history[..., -1, :] + clean * scale * dt) * dt  # [..., 2]
        other_next = neighbour_position + neighbour_velocity * dt  # [..., M, 2]
        away = next_position.unsqueeze(-2) - other_next
        distance = away.norm(dim=-1)
        overlap = (contact_distance + self.contact_margin - distance).clamp_min(0.0) * neighbour_mask
        push = (overlap / distance.clamp_min(1e-3)).unsqueeze(-1) * away
        return clean + self.contact_guidance * push.sum(-2) / (dt * dt * scale)

    @torch.no_grad()
    def sample_acceleration(self, position, goal, v_pref, history, neighbour_position, neighbour_velocity,
                            neighbour_mask, contact_distance: torch.Tensor | None = None) -> torch.Tensor:
        """Draws one acceleration ``[..., 2]`` (m/s², world frame) per agent.

        Inputs as :meth:`SPDiffDenoiser.forward`, plus ``contact_distance [..., M]`` (m, the sums of
        the radii) read by the contact guidance (``None``: no guidance).
        """
        shape = position.shape
        noisy = self._noise(shape, position.device)
        steps = self.step_sequence()
        context = (position, goal, v_pref, history, neighbour_position, neighbour_velocity, neighbour_mask)
        guided = self.contact_guidance > 0 and contact_distance is not None
        for index, step in enumerate(steps):
            step_tensor = torch.full(shape[:-1], step, dtype=torch.long, device=position.device)
            clean = self.denoiser(noisy, step_tensor, *context)
            if guided:
                clean = self._guide(clean, position, history, neighbour_position, neighbour_velocity, neighbour_mask,
                                    contact_distance)
            if self.sampler == "ddpm":
                noisy = self.schedule.ddpm_step(noisy, clean, step, self._noise(shape, position.device))
            else:
                previous = steps[index + 1] if index + 1 < len(steps) else 0
                extra = self._noise(shape, position.device) if self.eta > 0 else None
                noisy = self.schedule.ddim_step(noisy, clean, step, previous, self.eta, extra) if previous > 0 else clean
        return noisy * self.config.acceleration_scale

    # ------------------------------------------------------------------------ the policy
    def reset(self, tensordict: TensorDictBase, reset_mask: torch.Tensor) -> TensorDictBase:
        """Fills the history with each human's velocity at the reset and holds that velocity.

        A human at rest at the reset (speed below ``_AT_REST`` m/s, as every synthetic scenario
        starts) gets the history of walking towards its goal at ``v_pref`` instead: the training
        tracks start when people enter the camera's view, already walking, and a history of zeros
        reads as a person standing in place, who then keeps standing.
        """
        world = tensordict.get("world")
        n_humans = self.count_humans(world)
        velocity = world.get("velocity")[:, :n_humans]
        position, goal = world.get("position")[:, :n_humans], world.get("goal")[:, :n_humans]
        walking = local_frame(position, goal, velocity) * world.get("v_pref")[:, :n_humans].unsqueeze(-1)
        at_rest = (velocity.norm(dim=-1, keepdim=True) < _AT_REST) & ((goal - position).norm(dim=-1, keepdim=True) > _NO_DIRECTION)
        velocity = torch.where(at_rest, walking, velocity)
        fresh_history = velocity.unsqueeze(-2).expand(-1, -1, self.config.history, -1).clone()
        old_history = tensordict.get(HISTORY_KEY, None)
        old_command = tensordict.get(COMMAND_KEY, None)
        if old_history is None or old_history.shape != fresh_history.shape:
            old_history, old_command = fresh_history, velocity.clone()
        mask = reset_mask.view(-1, 1, 1)
        tensordict.set(HISTORY_KEY, torch.where(mask.unsqueeze(-1), fresh_history, old_history))
        tensordict.set(COMMAND_KEY, torch.where(mask, velocity, old_command))
        return tensordict

    def _decision_mask(self, world: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """``([B], [B])`` bool: the envs whose time is a multiple of ``model_dt`` (a new draw), those at time 0."""
        dt = world.get("dt").reshape(-1)
        substeps = self.config.model_dt / dt
        if bool(((substeps - substeps.round()).abs() > 1e-4).any()) or bool((substeps.round() < 1).any()):
            raise ValueError(f"SPDiff: model_dt = {self.config.model_dt} s is not a multiple of the env's dt = "
                             f"{dt.unique().tolist()} s. Fix: build the env with dt={self.config.model_dt} / n.")
        time = world.get("time", None)
        if time is None:
            return torch.ones_like(dt, dtype=torch.bool), torch.zeros_like(dt, dtype=torch.bool)
        step = (time.reshape(-1) / dt).round().long()
        return step % substeps.round().long() == 0, step == 0

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes ``("humans", "action")`` ``[B, H, 2]`` and updates the model's state keys."""
        world = tensordict.get("world", None)
        n_humans = None if world is None else self.count_humans(world)
        self.check_world(world, n_humans)
        if tensordict.get(HISTORY_KEY, None) is None:  # first call without CrowdDriver / replay reset
            self.reset(tensordict, torch.ones(tensordict.batch_size, dtype=torch.bool, device=tensordict.device))
        history, command = tensordict.get(HISTORY_KEY), tensordict.get(COMMAND_KEY)
        decide, first = self._decision_mask(world)
        if bool(decide.any()):
            index = decide.nonzero().squeeze(-1)
            sub = world[index]
            position = sub.get("position")
            velocity = sub.get("velocity")
            available = sub.get("active") & ~sub.get("done")
            # at time 0 the history written by reset already ends with the current velocity
            appended = torch.cat([history[index, :, 1:], velocity[:, :n_humans].unsqueeze(-2)], dim=-2)
            new_history = torch.where(first[index].view(-1, 1, 1, 1), history[index], appended)
            own_velocity = new_history[..., -1, :]
            radius = sub.get("radius")
            *neighbours, neighbour_radius = neighbour_context(position, velocity, available, n_humans,
                                                              self.config.neighbours, self.config.neighbour_radius,
                                                              body_radius=radius)
            contact_distance = radius[:, :n_humans].unsqueeze(-1) + neighbour_radius
            acceleration = self.sample_acceleration(position[:, :n_humans], sub.get("goal")[:, :n_humans],
                                                    sub.get("v_pref")[:, :n_humans], new_history, *neighbours,
                                                    contact_distance=contact_distance)
            # the env's action space caps the speed at v_pref
            new_command = cap_speed(own_velocity + acceleration * self.config.model_dt, sub.get("v_pref")[:, :n_humans])
            history = history.clone()
            command = command.clone()
            history[index] = new_history
            command[index] = new_command
        tensordict.set(HISTORY_KEY, history)
        tensordict.set(COMMAND_KEY, command)
        action = self.velocity_to_action(world, n_humans, command)
        moving = world.get("active")[..., :n_humans] & ~world.get("done")[..., :n_humans]
        tensordict.set(("humans", "action"), torch.where(moving.unsqueeze(-1), action, torch.zeros_like(action)))
        return tensordict
