"""RobotNetworks: every trainable piece of a robot policy a recipe names, in one module (one ``state_dict``)."""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import torch
from torch import nn

__all__ = ["RobotNetworks"]

_G = "robot"


class RobotNetworks(nn.Module):
    """Input builder, actor and a separate critic tower of a DMCA or DRL-VO robot.

    The robot learner is :class:`~torchrl_crowd.objectives.HAPPOLoss` with one agent (exactly
    clipped PPO): its ``encoder`` is the parameter-free :class:`~torchrl_crowd.modules.RobotInputs`,
    which writes the flat input ``("robot", "feature")`` that both towers read; the critic's
    auxiliary head is identically zero (the robot has no auxiliary reward).

    Args:
        network: ``"dmca"`` or ``"drl_vo"``.
        n_rays, max_range: the env's scan size and range (m).
        n_stack: scans per input (DMCA 3, DRL-VO 10).
        variant: ``"original"`` widths or ``"narrow"`` (DRL-VO only: a lighter trunk for CPUs).
        init_log_std: initial log-std of the Gaussian policy: one value for both action dims, or a
            ``(speed, turn)`` pair.
        goal_steer: gain of the actor's steering prior towards the goal (0: none; see
            :class:`~torchrl_crowd.modules.DMCAActor`).
        init_speed: normalized speed the untrained actor commands (None: 0.5).
        device: parameter device.

    Attributes:
        inputs: :class:`~torchrl_crowd.modules.RobotInputs` (the loss's ``encoder``).
        actor_net / critic_net: the towers (``nn.Module`` on ``[..., input_dim]``).
        actor: ``ProbabilisticActor`` writing ``("robot", "action")`` and its log-probability.
        critic: ``TensorDictModule`` writing ``("robot", "state_value_main" | "state_value_aux")``.
        policy: ``TensorDictSequential(inputs, actor)``, the collection policy.
    """

    def __init__(self, network: str = "dmca", n_rays: int = 720, max_range: float = 6.0, n_stack: int = 3,
                 variant: str = "original", init_log_std: float | Sequence[float] = -0.5, device: Any = None,
                 goal_steer: float = 0.0, init_speed: float | None = None):
        super().__init__()
        from tensordict.nn import TensorDictModule, TensorDictSequential

        from torchrl_crowd.modules import (
            DMCAActor, DMCACritic, DRLVOActor, DRLVOCritic, RobotInputs, make_robot_actor,
        )

        if network not in ("dmca", "drl_vo"):
            raise ValueError(f"RobotNetworks: unknown network {network!r}; choose 'dmca' or 'drl_vo'.")
        if variant not in ("original", "narrow"):
            raise ValueError(f"RobotNetworks: unknown variant {variant!r}; choose 'original' or 'narrow'.")
        if network == "dmca" and variant != "original":
            raise ValueError("RobotNetworks: DMCA has one size; variant='narrow' applies to drl_vo only.")
        self.network, self.variant = network, variant
        self.n_rays, self.max_range, self.n_stack = int(n_rays), float(max_range), int(n_stack)
        self.inputs = RobotInputs(network=network, n_stack=n_stack, n_rays=n_rays, max_range=max_range, group=_G)
        if network == "dmca":
            self.actor_net = DMCAActor(n_rays=n_rays, n_stack=n_stack, max_range=max_range,
                                       init_log_std=init_log_std, goal_steer=goal_steer,
                                       init_speed=init_speed, device=device)
            self.critic_net = DMCACritic(n_rays=n_rays, n_stack=n_stack, max_range=max_range, device=device)
        else:
            self.actor_net = DRLVOActor(variant=variant, n_stack=n_stack, max_range=max_range,
                                        init_log_std=init_log_std, goal_steer=goal_steer,
                                        init_speed=init_speed, device=device)
            self.critic_net = DRLVOCritic(variant=variant, n_stack=n_stack, max_range=max_range, device=device)
        self.actor = make_robot_actor(self.actor_net, group=_G)
        self.critic = TensorDictModule(self.critic_net, in_keys=[(_G, "feature")],
                                       out_keys=[(_G, "state_value_main"), (_G, "state_value_aux")])
        self.policy = TensorDictSequential(self.inputs, self.actor)

    @property
    def encoder(self) -> nn.Module:
        """The loss's f: the parameter-free input builder."""
        return self.inputs

    @classmethod
    def from_recipe(cls, recipe, device: Any = None) -> "RobotNetworks":
        """Networks of a ``run.learner=robot`` recipe (its ``env``, ``model.n_stack`` and ``robot`` sections)."""
        cfg: Mapping[str, Any] = recipe.to_dict()
        device = torch.device(cfg["run"]["device"] if device is None else device)
        robot = cfg["robot"]
        log_std = robot["init_log_std"]
        if robot["init_speed_log_std"] is not None:
            log_std = (robot["init_speed_log_std"], log_std)
        return cls(robot["network"], cfg["env"]["n_rays"], cfg["env"]["max_range"], cfg["model"]["n_stack"],
                   robot["variant"], log_std, device, goal_steer=robot["goal_steer"], init_speed=robot["init_speed"])
