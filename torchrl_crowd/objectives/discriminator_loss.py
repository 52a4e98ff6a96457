"""Cross-entropy loss of the skill discriminator q(z | s) (paper's L_ce)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import set_recurrent_mode

from torchrl_crowd.modules.agent_mask import agent_mask
from torchrl_crowd.modules.discriminator import Discriminator

__all__ = ["DiscriminatorLoss"]


class DiscriminatorLoss(nn.Module):
    """``L_ce = −E[log q_φ(z | s_t)]`` over live agent-steps, and the discriminator's accuracy.

    Args:
        discriminator: the :class:`~torchrl_crowd.modules.Discriminator`.
        group: agent group.
        encoder: optional f_β (e.g. a :class:`~torchrl_crowd.modules.TrajectoryEncoder`). When
            given, the features are recomputed *with gradients* so L_ce also trains f_β (eq. 6);
            otherwise the batch's ``(G, "feature")`` is used as data. Ignored when the
            discriminator reads ``(G, "motion")`` (``Discriminator(input="motion")``): that input is
            a fixed function of positions, read from the batch, and L_ce does not reach f_β.
        latent_index_key: the integer code (default ``(G, "observation", "latent_index")``).
    """

    def __init__(
        self,
        discriminator: Discriminator,
        group: str = "humans",
        encoder: nn.Module | None = None,
        latent_index_key: NestedKey | None = None,
    ) -> None:
        super().__init__()
        self.discriminator = discriminator
        self.group = group
        self.encoder = encoder
        self.latent_index_key = (
            (group, "observation", "latent_index") if latent_index_key is None else latent_index_key
        )

    def from_features(self, feature: torch.Tensor, code: torch.Tensor, mask: torch.Tensor) -> TensorDict:
        """Loss on given features ``[..., n, F]``, codes ``[..., n]`` and mask ``[..., n, 1]``."""
        logits = self.discriminator.logits(feature)
        code = code.long()
        nll = F.cross_entropy(logits.flatten(0, -2), code.reshape(-1), reduction="none").reshape(code.shape)
        weight = mask.squeeze(-1).to(logits.dtype)
        count = weight.sum().clamp_min(1.0)
        loss = (nll * weight).sum() / count
        with torch.no_grad():
            accuracy = ((logits.argmax(-1) == code).to(logits.dtype) * weight).sum() / count
        return TensorDict({"loss_discriminator": loss, "accuracy": accuracy})

    @property
    def reads_feature(self) -> bool:
        """Whether the discriminator reads f_β (so the actor's features serve it) rather than a batch entry."""
        return self.discriminator.in_keys[0] == (self.group, "feature")

    def from_batch(self, batch: TensorDictBase, feature: torch.Tensor | None = None) -> TensorDict:
        """Loss on a minibatch: on ``feature`` (f_β recomputed by the caller, with gradients) when the
        discriminator reads f_β, else on the minibatch's own input entry (e.g. ``(G, "motion")``)."""
        code = batch.get(self.latent_index_key, None)
        if code is None:
            raise KeyError(f"DiscriminatorLoss: {self.latent_index_key} missing; add the LatentCode transform.")
        if not self.reads_feature or feature is None:
            key = self.discriminator.in_keys[0]
            feature = batch.get(key, None)
            if feature is None:
                hint = ("add the MotionFeature transform to the env" if key[-1] == "motion"
                        else "pass the features or an encoder")
                raise KeyError(f"DiscriminatorLoss: {key} missing from the batch; {hint}.")
        return self.from_features(feature, code, agent_mask(batch, self.group))

    def forward(self, batch: TensorDictBase) -> TensorDict:
        """Returns ``TensorDict(loss_discriminator, accuracy)`` for a batch ``[..., (T)]``."""
        code = batch.get(self.latent_index_key, None)
        if code is None:
            raise KeyError(f"DiscriminatorLoss: {self.latent_index_key} missing; add the LatentCode transform.")
        if not self.reads_feature:
            return self.from_batch(batch)
        if self.encoder is not None:
            with set_recurrent_mode(batch.ndim >= 2 and getattr(self.encoder, "recurrent", False)):
                feature = self.encoder(batch.clone(False)).get((self.group, "feature"))
        else:
            feature = batch.get((self.group, "feature"), None)
            if feature is None:
                raise KeyError(f"DiscriminatorLoss: ({self.group!r}, 'feature') missing and no encoder given.")
        return self.from_features(feature, code, agent_mask(batch, self.group))
