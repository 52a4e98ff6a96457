"""Agent-specific centralized critic ("FP" state): V_main and V_aux per agent from f_share ⊕ own feature."""

from __future__ import annotations

from typing import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

__all__ = ["CentralCritic"]


class CentralCritic(TensorDictModuleBase):
    """Per-agent main and auxiliary values from all agents' trajectory features plus the agent's own.

    Human rewards are individual, so each agent gets its own value of the shared state
    ``f_share = concat_j(f_j)``: the input of agent i is ``[f_share, f_i]``. The first layer of
    that input is split into ``W_share · f_share + W_own · f_i`` — the same function as a linear
    layer on the concatenation — so ``W_share · f_share`` is computed once per environment step and
    broadcast over the agents instead of ``n`` times.

    Absent or finished agents (``(G, "mask")`` false) contribute zeros to ``f_share`` and get
    value 0 (no bootstrap from a finished agent).

    Args:
        feature_dim: size of each agent's feature.
        n_agents: agents in the group (fixed: ``f_share`` has ``n_agents · feature_dim`` entries).
        hidden: hidden sizes of the value MLP.
        centralised: ``False`` gives a per-agent critic on the own feature only (no-CTDE ablation).
        group: agent group.
        device: parameter device.
        condition_dim: size of a per-agent condition the own input is extended with (0: none, the
            paper). With the latent code z here, V_aux can predict ``log q(z | s)``, which depends
            on z; without it the aux head must average over the codes.
        condition_key: where that condition is read (default ``(G, "observation", "latent")``,
            the one-hot z of :class:`~torchrl_crowd.transforms.LatentCode`).

    Keys:
        reads ``(G, "feature")`` ``[..., n, F]``, ``condition_key`` ``[..., n, condition_dim]`` when
        ``condition_dim > 0`` and, if present, ``(G, "mask")`` bool ``[..., n, 1]``; writes
        ``(G, "state_value_main")`` and ``(G, "state_value_aux")`` ``[..., n, 1]``.
    """

    def __init__(
        self,
        feature_dim: int = 128,
        n_agents: int = 1,
        hidden: Sequence[int] = (256, 256),
        centralised: bool = True,
        group: str = "humans",
        device: torch.device | str | None = None,
        condition_dim: int = 0,
        condition_key: tuple | None = None,
    ) -> None:
        super().__init__()
        if condition_dim < 0:
            raise ValueError(f"CentralCritic: condition_dim must be >= 0, got {condition_dim}.")
        if feature_dim < 1 or n_agents < 1 or len(hidden) < 1 or any(h < 1 for h in hidden):
            raise ValueError(
                f"CentralCritic: feature_dim ({feature_dim}) and n_agents ({n_agents}) must be >= 1 and "
                f"hidden ({list(hidden)}) a non-empty list of positive sizes."
            )
        self.group = group
        self.feature_dim = int(feature_dim)
        self.n_agents = int(n_agents)
        self.centralised = bool(centralised)
        self.condition_dim = int(condition_dim)
        self.condition_key = ((group, "observation", "latent") if condition_key is None else tuple(condition_key)
                              ) if self.condition_dim else None
        self.in_keys = [(group, "feature"), (group, "mask")] + ([self.condition_key] if self.condition_dim else [])
        self.out_keys = [(group, "state_value_main"), (group, "state_value_aux")]
        self.own_proj = nn.Linear(self.feature_dim + self.condition_dim, hidden[0], device=device)
        self.share_proj = (
            nn.Linear(self.n_agents * self.feature_dim, hidden[0], bias=False, device=device)
            if self.centralised
            else None
        )
        layers: list[nn.Module] = [nn.Tanh()]
        last = hidden[0]
        for size in hidden[1:]:
            layers += [nn.Linear(last, size, device=device), nn.Tanh()]
            last = size
        layers.append(nn.Linear(last, 2, device=device))
        self.trunk = nn.Sequential(*layers)

    def values(self, feature: torch.Tensor, mask: torch.Tensor | None = None,
               condition: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """``(V_main, V_aux)`` ``[..., n, 1]`` from features ``[..., n, F]``, a mask ``[..., n, 1]`` and,
        for a conditioned critic, the condition ``[..., n, condition_dim]``."""
        if feature.shape[-1] != self.feature_dim:
            raise ValueError(f"CentralCritic: feature has {feature.shape[-1]} entries, expected {self.feature_dim}.")
        if mask is not None:
            mask = mask.to(torch.bool)
            feature = feature * mask.to(feature.dtype)
        own = feature
        if self.condition_dim:
            if condition is None or condition.shape[-1] != self.condition_dim:
                got = None if condition is None else tuple(condition.shape)
                raise ValueError(f"CentralCritic: built with condition_dim={self.condition_dim} ({self.condition_key}), "
                                 f"got condition of shape {got}.")
            own = torch.cat((feature, condition.to(feature.dtype).expand(*feature.shape[:-1], -1)), dim=-1)
        pre = self.own_proj(own)
        if self.centralised:
            n = feature.shape[-2]
            if n != self.n_agents:
                raise ValueError(
                    f"CentralCritic: built for n_agents={self.n_agents}, got {n} agents; "
                    "build one critic per group size."
                )
            shared = self.share_proj(feature.flatten(-2))  # [..., hidden] once per env step
            pre = pre + shared.unsqueeze(-2)
        out = self.trunk(pre)
        if mask is not None:
            out = out * mask.to(out.dtype)
        return out[..., :1], out[..., 1:]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        feature = tensordict.get((self.group, "feature"))
        mask = tensordict.get((self.group, "mask"), None)
        condition = tensordict.get(self.condition_key, None) if self.condition_dim else None
        if self.condition_dim and condition is None:
            raise KeyError(f"CentralCritic: {self.condition_key} missing; the critic is conditioned on it.")
        v_main, v_aux = self.values(feature, mask, condition)
        tensordict.set(self.out_keys[0], v_main)
        tensordict.set(self.out_keys[1], v_aux)
        return tensordict
