"""PI-controlled Lagrange multiplier for the optimality constraint (Stooke et al., ICML 2020; paper eq. 9)."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase

__all__ = ["PILagrangian", "reference_main_values"]


class PILagrangian:
    """λ for ``V^main(π^h) ≥ α·V^main(π*)``, updated once per iteration before the policy update.

    ``e = α·mean(V*) − mean(V_main)`` (positive while the constraint is violated);
    ``I ← max(0, I + K_i·e)``; ``λ ← clamp(K_p·e + I, 0, λ_max)``. λ therefore rises while the
    human policy is further than α from the optimal main value and decays once it is within,
    freeing the auxiliary (diversity) objective. The clamp to ``[0, λ_max]`` is part of the
    controller, not a silent fix: a multiplier is non-negative by definition, and ``λ_max`` bounds
    the advantage scale.

    Args:
        kp: proportional gain ``K_p`` (>= 0).
        ki: integral gain ``K_i`` (>= 0).
        alpha: relaxation coefficient α in ``[0, 1]``.
        lambda_max: upper bound of λ (> 0).
        lambda_init: λ before the first update, in ``[0, lambda_max]`` (the integral starts there).

    Examples:
        >>> pi = PILagrangian(kp=0.1, ki=0.01, alpha=0.9, lambda_max=10.0)
        >>> pi.update(torch.tensor([1.0, 2.0]), v_star=10.0) > 1.0   # violated: λ rises
        True
    """

    def __init__(self, kp: float, ki: float, alpha: float, lambda_max: float, lambda_init: float = 1.0) -> None:
        for name, value, ok, rule in (
            ("kp", kp, kp >= 0, ">= 0"),
            ("ki", ki, ki >= 0, ">= 0"),
            ("alpha", alpha, 0.0 <= alpha <= 1.0, "in [0, 1]"),
            ("lambda_max", lambda_max, lambda_max > 0 and math.isfinite(lambda_max), "finite and > 0"),
            ("lambda_init", lambda_init, 0.0 <= lambda_init <= lambda_max, f"in [0, lambda_max={lambda_max}]"),
        ):
            if not ok or math.isnan(value) or math.isinf(value):
                raise ValueError(f"PILagrangian: {name}={value!r} must be {rule}.")
        self.kp = float(kp)
        self.ki = float(ki)
        self.alpha = float(alpha)
        self.lambda_max = float(lambda_max)
        self.integral = float(lambda_init)
        self.value = float(lambda_init)
        self.last_error = 0.0

    @staticmethod
    def _mean(name: str, value: torch.Tensor | float, mask: torch.Tensor | None) -> float:
        tensor = torch.as_tensor(value, dtype=torch.float64).detach()
        if mask is not None and tensor.ndim > 0:
            selected = tensor[torch.as_tensor(mask, dtype=torch.bool).expand_as(tensor)]
        else:
            selected = tensor.reshape(-1)
        if selected.numel() == 0:
            raise ValueError(f"PILagrangian.update: {name} has no entries (empty or fully masked).")
        mean = float(selected.mean())
        if not math.isfinite(mean):
            raise ValueError(f"PILagrangian.update: {name} contains NaN or inf.")
        return mean

    def update(self, v_main: torch.Tensor | float, v_star: torch.Tensor | float, mask: torch.Tensor | None = None) -> float:
        """One controller step; returns the new λ.

        Args:
            v_main: main values of the current policy ``[...]`` (e.g. ``(G, "state_value_main")``).
            v_star: main values of the optimal policy on the same states, or one number.
            mask: optional bool mask broadcastable to the values (live agent-steps only).
        """
        error = self.alpha * self._mean("v_star", v_star, mask) - self._mean("v_main", v_main, mask)
        # anti-windup: the integral stays in [0, lambda_max], so λ leaves the clamp as soon as the error turns
        self.integral = min(max(0.0, self.integral + self.ki * error), self.lambda_max)
        self.value = min(max(self.kp * error + self.integral, 0.0), self.lambda_max)
        self.last_error = error
        return self.value

    def state_dict(self) -> dict[str, float]:
        return {"integral": self.integral, "value": self.value, "last_error": self.last_error}

    def load_state_dict(self, state: dict[str, float]) -> None:
        missing = {"integral", "value"} - set(state)
        if missing:
            raise KeyError(f"PILagrangian.load_state_dict: missing {sorted(missing)}.")
        self.integral = float(state["integral"])
        self.value = float(state["value"])
        self.last_error = float(state.get("last_error", 0.0))


@torch.no_grad()
def reference_main_values(
    encoder: torch.nn.Module, critic: torch.nn.Module, batch: TensorDictBase, group: str = "humans"
) -> tuple[torch.Tensor, torch.Tensor]:
    """``V^main,π*`` of eq. (9): a stage-1 encoder + critic evaluated on the current batch's states.

    The batch's stored recurrent state belongs to the current policy's encoder, so the stage-1
    GRU starts from zeros at the first step of each row (and at every ``is_init``); its features
    are computed in sequence mode on a shallow copy, leaving the batch untouched.

    Args:
        encoder: the stage-1 f_β (e.g. a :class:`~torchrl_crowd.modules.TrajectoryEncoder`).
        critic: the stage-1 :class:`~torchrl_crowd.modules.CentralCritic`.
        batch: collected ``[B, T]`` batch.
        group: agent group.

    Returns:
        ``(v_star [B, T, n, 1], mask [B, T, n, 1])`` — pass both to :meth:`PILagrangian.update`.
    """
    from torchrl.modules import set_recurrent_mode

    from torchrl_crowd.modules.agent_mask import agent_mask

    work = batch.exclude((group, "rnn_hidden"), (group, "feature"))
    with set_recurrent_mode(work.ndim >= 2 and bool(getattr(encoder, "recurrent", False))):
        feature = encoder(work).get((group, "feature"))
    mask = agent_mask(batch, group)
    v_star, _ = critic.values(feature, mask)
    return v_star, mask
