"""CrowdDriver: a crowd model moves the humans inside the env, so only the robot is left to learn."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.transforms import Transform

__all__ = ["CrowdDriver"]

_HUMANS = "humans"
_ROBOT = "robot"
_DONE_KEYS = ("done", "terminated", "truncated")


class CrowdDriver(Transform):
    """Drives the ``"humans"`` group of a :class:`~torchrl_crowd.envs.CrowdEnv` with a crowd model.

    ``TransformedEnv(CrowdEnv(..., robot=True), CrowdDriver(ORCA()))`` is an env whose only agent
    group is ``"robot"``: the humans' entries leave the action, reward, done and observation
    specs (the privileged ``"world"`` state stays in the observation), and before every base step
    the humans' action ``("humans", "action")`` is computed by the crowd model from the current
    state. The root ``done`` / ``terminated`` / ``truncated`` become the robot's (its goal, its
    collision, or the time limit), whatever the base env's ``learning_groups``.

    Stateful crowd models (see :class:`~torchrl_crowd.crowds.base.CrowdModel`): the driver keeps
    one ``[B]`` TensorDict, ``crowd_state``, with the humans' latest env outputs (observations,
    info, done flags — what a learned crowd reads, including entries added by transforms placed
    before this one, such as stacked scans or a latent code) and the model's
    ``state_keys``. Before each step the model reads it together with the current ``"world"``
    entries and updates its state keys in place; after each (partial) reset the driver calls
    ``crowd_model.reset(crowd_state, reset_mask)`` with the ``[B]`` mask of the envs starting a new
    episode. Rule-based models ignore all of it.

    The crowd state lives in the transform, not in the TensorDicts the env returns, so the robot's
    learner never sees it; an env with a stateful driver must therefore be reset before stepping,
    as any TorchRL env.

    Args:
        crowd_model: a TensorDict policy writing ``("humans", "action")`` ``[B, H, 2]`` (any
            :mod:`torchrl_crowd.crowds` model).

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_crowd.crowds import ORCA
        >>> from torchrl_crowd.envs import CrowdEnv
        >>> env = TransformedEnv(CrowdEnv("square_cross", num_envs=8, n_humans=4, robot=True),
        ...                      CrowdDriver(ORCA()))
        >>> list(env.action_spec.keys())
        ['robot']
        >>> rollout = env.rollout(20)
    """

    def __init__(self, crowd_model: torch.nn.Module) -> None:
        if not callable(crowd_model) or not hasattr(crowd_model, "out_keys"):
            raise TypeError(
                "CrowdDriver needs a TensorDict policy with in_keys/out_keys writing ('humans', 'action') "
                f"(e.g. torchrl_crowd.crowds.ORCA()), got {type(crowd_model).__name__}"
            )
        super().__init__(in_keys=[], out_keys=[])
        self.crowd_model = crowd_model
        self.crowd_state: TensorDictBase | None = None

    # ---------------------------------------------------------------------------- specs
    def _check_parent(self, spec) -> None:
        if _ROBOT not in spec.keys():
            raise ValueError(
                "CrowdDriver needs an env with a robot (CrowdEnv(..., robot=True)): without it no agent "
                "group would be left; roll a robot-free crowd out with env.rollout(T, policy=model) instead"
            )

    @staticmethod
    def _without_humans(spec):
        spec = spec.clone()
        if _HUMANS in spec.keys():
            del spec[_HUMANS]
        return spec

    def transform_observation_spec(self, observation_spec):
        return self._without_humans(observation_spec)

    def transform_reward_spec(self, reward_spec):
        self._check_parent(reward_spec)
        return self._without_humans(reward_spec)

    def transform_done_spec(self, done_spec):
        self._check_parent(done_spec)
        return self._without_humans(done_spec)

    def transform_action_spec(self, action_spec):
        self._check_parent(action_spec)
        return self._without_humans(action_spec)

    def transform_state_spec(self, state_spec):
        return self._without_humans(state_spec)

    # ------------------------------------------------------------------------- stepping
    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Adds the humans' action, computed from ``tensordict["world"]``, before the base step."""
        if "world" not in tensordict.keys():
            # TransformedEnv.reset runs the inverse transforms too, without any state yet.
            return tensordict
        if self.crowd_state is None:
            raise RuntimeError("CrowdDriver: the env must be reset before its first step")
        model_input = self.crowd_state
        model_input.set("world", tensordict.get("world"))
        model_input = self.crowd_model(model_input)
        tensordict.set((_HUMANS, "action"), model_input.get((_HUMANS, "action")))
        return tensordict

    def _state_keys(self) -> list:
        return list(getattr(self.crowd_model, "state_keys", ()))

    def _keep_and_strip(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Caches the humans' outputs for the crowd model, removes them, sets the root done."""
        self._check_parent(tensordict)  # a robot-free env reaches here before any spec is transformed
        saved = {}
        if self.crowd_state is not None and self.crowd_state.batch_size == tensordict.batch_size:
            # The model's own state keys survive the refresh of the humans' outputs.
            present = set(self.crowd_state.keys(include_nested=True))
            saved = {key: self.crowd_state.get(key) for key in self._state_keys() if key in present}
        else:
            self.crowd_state = TensorDict({}, batch_size=tensordict.batch_size, device=tensordict.device)
        self.crowd_state.set(_HUMANS, tensordict.get(_HUMANS).exclude("action").clone(False))
        for key, value in saved.items():
            self.crowd_state.set(key, value)
        tensordict = tensordict.exclude(_HUMANS)
        robot = tensordict.get(_ROBOT)
        for key in _DONE_KEYS:
            # [B, 1, 1] → [B, 1]: the episode is the robot's.
            tensordict.set(key, robot.get(key).any(-2))
        return tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._keep_and_strip(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        mask = self._reset_mask(tensordict, tensordict_reset.batch_size, tensordict_reset.device)
        tensordict_reset = self._keep_and_strip(tensordict_reset)
        self.crowd_state.set("world", tensordict_reset.get("world"))
        reset_hook = getattr(self.crowd_model, "reset", None)
        if reset_hook is not None:
            updated = reset_hook(self.crowd_state, mask)
            if updated is not None:
                self.crowd_state = updated
        return tensordict_reset

    def _post_step_mdp_hooks(self, tensordict: TensorDictBase, tensordict_: TensorDictBase):
        """Drops TorchRL's per-group partial-step bookkeeping from the stored step.

        ``rollout(..., break_when_all_done=True)`` writes ``(group, "_neg_step")`` next to every done
        key of the caller's TensorDict; the base env removes it from what it receives, but a
        transformed env hands the base env a copy, so it is removed here from the step that is stored.
        """
        for group in (_ROBOT, _HUMANS):
            for key in ("_neg_step", "_step"):
                tensordict.pop((group, key), None)
        return tensordict, tensordict_

    @staticmethod
    def _reset_mask(tensordict: TensorDictBase | None, batch_size, device) -> torch.Tensor:
        """``[B]`` bool: envs whose episode restarts (all of them without any ``"_reset"`` flag)."""
        mask = None
        if tensordict is not None:
            for key in ("_reset", (_ROBOT, "_reset"), (_HUMANS, "_reset")):
                flag = tensordict.get(key, None)
                if flag is None:
                    continue
                flag = flag.to(torch.bool).reshape(batch_size[0], -1).any(-1)
                mask = flag if mask is None else mask | flag
        if mask is None:
            mask = torch.ones(batch_size, dtype=torch.bool, device=device)
        return mask.to(device)
