"""q(z | s): the skill discriminator on a per-step input that does not contain z."""

from __future__ import annotations

from typing import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from torchrl_crowd.modules.latent_actor import mlp

__all__ = ["Discriminator"]


class Discriminator(TensorDictModuleBase):
    """Categorical posterior ``q_φ(z | f_β(τ_t))`` over the N latent codes.

    Its only input is one per-step vector without z: were z an input the posterior would be trivial
    and the auxiliary reward ``log N + log q(z | s)`` would carry no information about behaviour.
    By default (the paper) that is the trajectory feature f_β(τ_t) at ``(G, "feature")``; with
    ``input="motion"`` it is the onlooker's view ``(G, "motion")`` of
    :class:`~torchrl_crowd.transforms.MotionFeature`, which the policy can only change by walking
    differently.

    Args:
        feature_dim: size of the input vector.
        n_codes: number of codes N (>= 2).
        hidden: hidden layer sizes.
        group: agent group.
        device: parameter device.
        input: ``"feature"`` (f_β, trained with L_ce too) or ``"motion"`` (a fixed function of positions).

    Keys:
        reads ``(G, input)`` only; writes ``(G, "discriminator_logits")`` ``[..., n, n_codes]``.
    """

    #: the inputs a discriminator may read
    INPUTS = ("feature", "motion")

    def __init__(
        self,
        feature_dim: int = 128,
        n_codes: int = 3,
        hidden: Sequence[int] = (128,),
        group: str = "humans",
        device: torch.device | str | None = None,
        input: str = "feature",
    ) -> None:
        super().__init__()
        if input not in self.INPUTS:
            raise ValueError(f"Discriminator: input must be one of {self.INPUTS}, got {input!r}.")
        if n_codes < 2:
            raise ValueError(f"Discriminator: n_codes must be >= 2 to discriminate anything, got {n_codes}.")
        if feature_dim < 1:
            raise ValueError(f"Discriminator: feature_dim must be >= 1, got {feature_dim}.")
        self.group = group
        self.n_codes = int(n_codes)
        self.feature_dim = int(feature_dim)
        self.input = input
        self.in_keys = [(group, input)]
        self.out_keys = [(group, "discriminator_logits")]
        self.net = mlp(self.feature_dim, hidden, self.n_codes, device=device, activation=torch.nn.ReLU)

    def logits(self, feature: torch.Tensor) -> torch.Tensor:
        """Unnormalized log q(· | s), ``[..., n_codes]``."""
        if feature.shape[-1] != self.feature_dim:
            raise ValueError(f"Discriminator: {self.in_keys[0]} has {feature.shape[-1]} entries, expected {self.feature_dim}.")
        return self.net(feature)

    def log_prob(self, feature: torch.Tensor, code: torch.Tensor) -> torch.Tensor:
        """log q(code | s) ``[..., 1]`` for integer codes ``[...]``."""
        log_q = torch.log_softmax(self.logits(feature), dim=-1)
        return log_q.gather(-1, code.long().unsqueeze(-1))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(self.out_keys[0], self.logits(tensordict.get(self.in_keys[0])))
        return tensordict
