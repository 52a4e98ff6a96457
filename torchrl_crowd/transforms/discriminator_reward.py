"""DiscriminatorReward: the DIAYN-style auxiliary reward r_aux = log N + log q(z | s_t) (paper eq. 4–5)."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from torchrl_crowd.modules.agent_mask import agent_mask
from torchrl_crowd.modules.discriminator import Discriminator

__all__ = ["DiscriminatorReward"]


class DiscriminatorReward(Transform):
    """Writes ``(G, "reward_aux")`` = ``log N + log q(z | f_β(τ_t))``, detached, 0 for finished agents.

    ``s_t = f_β(τ_t)`` is the trajectory feature ``(G, "feature")`` the policy computed for the
    step (eq. 5 with τ_t = o_{0:t}), so the reward costs one small MLP and no extra encoder pass.
    The reward is computed under ``torch.no_grad``: it never sends gradients into the
    discriminator (which learns only from its cross-entropy). A discriminator reading the
    onlooker's view ``(G, "motion")`` (``Discriminator(input="motion")``) is scored on the
    *next* state's motion, where the action led: ``("next", G, "motion")``.

    Two uses:

    * as an env transform (online): the policy must run a :class:`TrajectoryEncoder` so the step
      input holds ``(G, "feature")``; the reward lands in ``("next", G, "reward_aux")``;
    * on a collected batch ``[B, T]`` (:meth:`recompute`, also :meth:`forward`): recomputes the
      reward with the *current* discriminator before the advantages are estimated.

    Args:
        discriminator: the :class:`~torchrl_crowd.modules.Discriminator`.
        n_codes: N, must equal ``discriminator.n_codes``.
        group: agent group.
        latent_index_key: the integer code (default ``(G, "observation", "latent_index")``).
    """

    def __init__(
        self, discriminator: Discriminator, n_codes: int, group: str = "humans", latent_index_key: NestedKey | None = None
    ) -> None:
        if n_codes != discriminator.n_codes:
            raise ValueError(
                f"DiscriminatorReward: n_codes={n_codes} but the discriminator has {discriminator.n_codes} outputs."
            )
        self.n_codes = int(n_codes)
        self.group = group
        # f_β(τ_t) is the feature of the step the action was taken in; the onlooker's view
        # (G, "motion") is read where the action led, s_{t+1} (DIAYN's r(s_{t+1}))
        self.feature_key = discriminator.in_keys[0]
        self.reads_next = self.feature_key[-1] == "motion"
        self.latent_index_key = (
            (group, "observation", "latent_index") if latent_index_key is None else latent_index_key
        )
        self.reward_key = (group, "reward_aux")
        super().__init__(in_keys=[self.feature_key, self.latent_index_key], out_keys=[self.reward_key])
        self.discriminator = discriminator

    @torch.no_grad()
    def reward(self, feature: torch.Tensor, code: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """``log N + log q(code | feature)`` ``[..., n, 1]``, zero where ``mask`` is false."""
        r_aux = math.log(self.n_codes) + self.discriminator.log_prob(feature, code)
        if mask is not None:
            r_aux = torch.where(mask, r_aux, torch.zeros_like(r_aux))
        return r_aux

    def _inputs(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase | None = None):
        source = (tensordict.get("next") if next_tensordict is None else next_tensordict) if self.reads_next else tensordict
        feature = source.get(self.feature_key, None)
        code = tensordict.get(self.latent_index_key, None)
        if feature is None:
            hint = ("add the MotionFeature transform to the env" if self.reads_next
                    else "the policy must start with a TrajectoryEncoder writing the trajectory feature")
            raise KeyError(f"DiscriminatorReward: {self.feature_key} missing; {hint}.")
        if code is None:
            raise KeyError(f"DiscriminatorReward: {self.latent_index_key} missing; add the LatentCode transform.")
        return feature, code

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        feature, code = self._inputs(tensordict, next_tensordict)
        next_tensordict.set(self.reward_key, self.reward(feature, code, agent_mask(tensordict, self.group)))
        return next_tensordict

    def recompute(self, batch: TensorDictBase) -> TensorDictBase:
        """Overwrites ``("next", G, "reward_aux")`` of a collected batch with the current discriminator."""
        feature, code = self._inputs(batch)
        batch.set(("next", *self.reward_key), self.reward(feature, code, agent_mask(batch, self.group)))
        return batch

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.recompute(tensordict)

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        agent_shape = reward_spec[self.group].shape if self.group in reward_spec.keys() else None
        if agent_shape is None:
            raise KeyError(
                f"DiscriminatorReward: the env has no reward for group {self.group!r}; "
                f"its reward keys are {list(reward_spec.keys(True, True))}."
            )
        reward_spec[self.reward_key] = Unbounded(shape=(*agent_shape, 1), device=reward_spec.device)
        return reward_spec
