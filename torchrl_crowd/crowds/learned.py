"""LearnedCrowd: a trained conditioned human policy (a ``torchrl-crowd train`` checkpoint) as a crowd model.

It honours the same contract as the rule-based models (:class:`~torchrl_crowd.crowds.base.CrowdModel`):
it reads the env's TensorDict and writes ``("humans", "action")`` ``[B, H, 2]``, so

* ``env.rollout(T, policy=LearnedCrowd.load(path))`` runs a robot-free learned crowd, and
* ``TransformedEnv(CrowdEnv(..., robot=True), CrowdDriver(LearnedCrowd.load(path)))`` moves the
  humans around a learning robot.

Unlike the rule-based models it reads the humans' own observations (``("humans", "observation",
"scan" / "state")``), never the privileged ``"world"`` state except to know who is done. It carries
its per-episode state in the TensorDict under :attr:`LearnedCrowd.state_keys`: the GRU state of
f_β, the latent code z of every human, its other condition vectors (CCP's reward weights, P-RL's
speeds: ``("humans", "crowd_condition", name)``), the stacked scans (when the policy was trained on
stacked scans) and a per-episode step counter.

Conditions (DESIGN §7) are sampled from the distribution the policy was trained on at every
episode start, or fixed: ``LearnedCrowd.load(name, condition={"reward_weights": [w_g, w_ca]})``,
``condition={"speed": [v_pref, v_max]}``, ``condition={"latent": 2}`` (the same as ``z=2``); a value
per human is a ``[H, K]`` row block. :meth:`reset` starts new episodes for the masked envs;
when the model is used directly as a rollout policy (no :class:`CrowdDriver` to call
:meth:`reset`), an env whose ``("world", "time")`` is back to 0 after steps of this model is
recognised as a new episode and reset on the spot.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping

import torch
from tensordict import TensorDict, TensorDictBase

from torchrl_crowd.crowds.base import CrowdModel, EnvMismatchError

__all__ = ["LearnedCrowd"]

_H = "humans"
ZOO = Path(__file__).resolve().parent.parent / "zoo"


class LearnedCrowd(CrowdModel):
    """A trained crowd policy π(a | f_β(τ), c) with its own recurrent state and per-human conditions c.

    Build it with :meth:`load`. The networks are the :class:`~torchrl_crowd.recipes.CrowdNetworks`
    of the checkpoint's recipe; only the encoder f_β and the actor are used.

    Args:
        networks: the trained :class:`~torchrl_crowd.recipes.CrowdNetworks`.
        recipe: the checkpoint's resolved recipe (a dict).
        z: ``None`` draws z ~ U{0..N−1} per human at every episode start; an ``int`` gives every
            human that code; a ``LongTensor [H]`` one code per human.
        sample: sample actions from the policy distribution (``True``, as in training) or take
            its deterministic mode (``False``).
        seed: seed of the z and condition draws and of the sampled actions' noise, so a seeded
            rollout repeats exactly (``None``: all from the global RNG).
        skip_finished: run the networks only for the humans still walking (active and not done); the
            others get a zero action anyway and keep their last GRU state. ``False`` runs them on every
            row. Either way the walking humans get the same actions: a sampled action's noise is drawn
            for all ``[B, H]`` rows, as TorchRL's ``TanhNormal.sample`` draws it.
        condition: ``{name: value}`` fixing conditions (the others are sampled per human and episode from
            the training distribution): ``"latent"`` (as ``z``), ``"reward_weights"`` ``[w_g, w_ca]`` (CCP),
            ``"speed"`` ``[v_pref, v_max]`` m/s (P-RL); a value is ``[K]`` for every human or ``[H, K]``.
            A fixed P-RL ``v_max`` that differs from the env's per-human ``v_pref`` (the env's action scale)
            is emulated: the policy sees ``v_max`` in its state and its speed command is converted to the
            env's scale (saturated at the env's ``v_pref``).

    Raises:
        ValueError: z out of ``[0, N)`` or not integer, z given to a policy trained without latent codes, or a
            condition the policy does not read, of the wrong length, NaN or outside its training range (the
            message names it).
        EnvMismatchError: on a step, the env differs from the one the policy was trained in: human kinematics,
            ray count, scan range or human field of view (the message names both values).
    """

    trained = True

    state_keys = (
        (_H, "crowd_hidden"),
        (_H, "crowd_latent"),
        (_H, "crowd_scan_stack"),
        (_H, "crowd_steps"),
    )

    def __init__(self, networks, recipe: dict, z: int | torch.Tensor | None = None, sample: bool = True,
                 seed: int | None = None, condition: Mapping[str, Any] | None = None, skip_finished: bool = True):
        super().__init__(kinematics=recipe["env"]["human_kinematics"])
        self.networks = networks.eval().requires_grad_(False)
        self.recipe = recipe
        self.n_codes = int(recipe["latent"]["n_codes"])
        self.n_stack = int(recipe["model"]["n_stack"])
        self.n_rays = int(recipe["env"]["n_rays"])
        self.hidden_size = int(recipe["model"]["hidden_size"])
        self.sample = bool(sample)
        self.skip_finished = bool(skip_finished)
        self.action_dim = int(networks.actor_net.action_dim)
        self.device = next(networks.parameters()).device
        self.spaces = {space.name: space for space in getattr(networks, "conditions", ())}
        condition = dict(condition or {})
        if "latent" in condition:
            if z is not None:
                raise ValueError("LearnedCrowd: give the code either as z or as condition['latent'], not both.")
            z = condition.pop("latent")
        unknown = sorted(set(condition) - set(self.spaces))
        if unknown:
            known = (["latent"] if self.n_codes else []) + sorted(self.spaces)
            raise ValueError(f"LearnedCrowd: condition {unknown[0]!r} is not an input of this policy; it reads {known}.")
        self.fixed_condition = {name: self.spaces[name].check(value).to(self.device) for name, value in condition.items()}
        self.fixed_z = self._check_z(z)
        # z / condition draws and the sampled actions' noise: two streams, so fixing z leaves the noise as it was
        self.generator = self.noise_generator = None
        if seed is not None:
            self.generator = torch.Generator(device=self.device).manual_seed(int(seed))
            self.noise_generator = torch.Generator(device=self.device).manual_seed(int(seed))
        self.state_keys = type(self).state_keys + tuple((_H, "crowd_condition", name) for name in self.spaces)
        if self.n_stack == 1:  # no stack to keep
            self.state_keys = tuple(k for k in self.state_keys if k[1] != "crowd_scan_stack")
        self.in_keys = [(_H, "observation", "scan"), (_H, "observation", "state"), ("world", "time"),
                        ("world", "active"), ("world", "done")]
        self.out_keys = [(_H, "action"), *self.state_keys]

    def _check_z(self, z):
        if z is None:
            return None
        if self.n_codes == 0:
            raise ValueError("LearnedCrowd: this policy was trained without latent codes (latent.n_codes=0); pass z=None.")
        integral = (isinstance(z, int) and not isinstance(z, bool)) or (
            isinstance(z, torch.Tensor) and not z.is_floating_point() and z.dtype != torch.bool) or (
            isinstance(z, (list, tuple)) and all(isinstance(v, int) and not isinstance(v, bool) for v in z))
        if not integral:
            raise ValueError(f"LearnedCrowd: z must be an int or a 1-D tensor of codes in [0, {self.n_codes - 1}], "
                             f"got {z!r} ({type(z).__name__}).")
        code = torch.as_tensor(z, dtype=torch.long, device=self.device)
        if code.ndim > 1 or bool((code < 0).any()) or bool((code >= self.n_codes).any()):
            raise ValueError(f"LearnedCrowd: z must be an int or a 1-D tensor of codes in [0, {self.n_codes - 1}], got {z!r}.")
        return code

    # ------------------------------------------------------------------ loading
    @classmethod
    def load(cls, name_or_path: str | os.PathLike, z: int | torch.Tensor | None = None, device="cpu",
             sample: bool = True, seed: int | None = None, condition: Mapping[str, Any] | None = None,
             skip_finished: bool = True) -> "LearnedCrowd":
        """A crowd model from a checkpoint file, a run directory, or a name in the package zoo.

        Args:
            name_or_path: ``RUN_DIR/checkpoints/last.pt``, ``RUN_DIR`` (its ``checkpoints/last.pt``),
                or a name ``NAME`` of ``torchrl_crowd/zoo/NAME.pt`` / ``zoo/NAME/last.pt`` (names may be
                nested: ``"proposed_3c/circle_cross"``; fp16 zoo weights are loaded as fp32).
            z: the latent code(s), see the class docstring.
            device: device of the networks (the env's device).
            sample: sample actions (default) or take the distribution's mode.
            seed: seed of the z and condition draws.
            condition: conditions to fix, see the class docstring (e.g. ``{"reward_weights": [1.0, 0.2]}``).
            skip_finished: run the networks for the walking humans only (see the class docstring).

        Raises:
            FileNotFoundError: nothing found (the message lists the zoo's names).
        """
        from torchrl_crowd.hooks.checkpoint import Checkpointer
        from torchrl_crowd.recipes import build_networks, load_recipe_dict

        path = cls._find(name_or_path)
        try:
            device = torch.device(device)
        except (RuntimeError, TypeError) as err:
            raise ValueError(f"LearnedCrowd.load: device={device!r} is not a torch device ({err}). "
                             "Fix: use 'cpu', 'cuda' or 'cuda:N'.") from None
        if device.type == "cuda" and not torch.cuda.is_available():
            raise ValueError(f"LearnedCrowd.load: device={str(device)!r}, but CUDA is not available on this "
                             "machine. Fix: use device='cpu'.")
        state = Checkpointer.load(path, map_location=device)
        if "recipe" not in state or "model" not in state:
            raise ValueError(f"LearnedCrowd.load: {path} is not a training checkpoint (no recipe / model).")
        recipe = load_recipe_dict(state["recipe"], source=str(path))
        networks = build_networks(recipe, device=device)
        # zoo files store floating weights in fp16 (torchrl_crowd.crowds.zoo): the networks run in fp32
        networks.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in state["model"].items()})
        return cls(networks, recipe.to_dict(), z=z, sample=sample, seed=seed, condition=condition,
                   skip_finished=skip_finished)

    @staticmethod
    def _find(name_or_path) -> Path:
        path = Path(name_or_path)
        # a zoo name may be nested ("proposed_3c/circle_cross" -> zoo/proposed_3c/circle_cross.pt)
        candidates = [path, path / "checkpoints" / "last.pt", ZOO / f"{path.as_posix()}.pt", ZOO / path / "last.pt"]
        for candidate in candidates:
            if candidate.is_file():
                return candidate
        names = sorted(p.relative_to(ZOO).with_suffix("").as_posix() for p in ZOO.rglob("*.pt")) if ZOO.is_dir() else []
        raise FileNotFoundError(
            f"LearnedCrowd.load: no checkpoint at {str(name_or_path)!r} (tried a file, RUN_DIR/checkpoints/last.pt "
            f"and the zoo {names}). Fix: train one with `torchrl-crowd train recipes/crowd/proposed_3c.yaml` and "
            f"pass its run directory."
        )

    # ------------------------------------------------------------------ checks against the env
    def check_env(self, tensordict: TensorDictBase) -> None:
        """Refuses an env the policy was not trained for, naming both values.

        Checks, from the env's TensorDict: the humans' scans exist with the trained ray count
        ``[B, H, n_rays]``; the scan range ``("world", "max_range")`` and the humans' field of view
        ``("world", "fov_deg")`` equal the training recipe's; the kinematics (:meth:`check_world`).

        Raises:
            KeyError: no scans or no ``"world"`` entries.
            EnvMismatchError: any of the values differs.
        """
        scan = tensordict.get((_H, "observation", "scan"), None)
        if scan is None:
            raise KeyError(
                "LearnedCrowd needs the humans' scans ('humans', 'observation', 'scan'): build the env with "
                "CrowdEnv(..., scans=True) and the n_rays the policy was trained with "
                f"({self.n_rays})."
            )
        if scan.shape[-1] != self.n_rays:
            raise EnvMismatchError(
                f"LearnedCrowd was trained with env.n_rays={self.n_rays}, this env casts {scan.shape[-1]} rays per "
                f"scan. Fix: build the env with n_rays={self.n_rays}, or use a crowd trained at n_rays={scan.shape[-1]}."
            )
        world = tensordict.get("world", None)
        H = scan.shape[-2]
        self.check_world(world, H)
        trained = self.recipe["env"]
        settings = (("max_range", float(trained["max_range"]), world.get("max_range", None)),
                    ("human_fov_deg", float(trained.get("kwargs", {}).get("human_fov_deg", 110.0)),
                     None if world.get("fov_deg", None) is None else world.get("fov_deg")[..., :H]))
        for key, crowd_value, env_values in settings:
            if env_values is None:  # a hand-built world without the entry
                continue
            if bool((env_values != crowd_value).any()):
                env_value = float(env_values[env_values != crowd_value][0])
                raise EnvMismatchError(
                    f"LearnedCrowd was trained with {key}={crowd_value:g}, this env has {key}={env_value:g}: its "
                    f"scans would mean other distances or directions. Fix: build the env with {key}={crowd_value:g}, "
                    f"or use a crowd trained at {key}={env_value:g}."
                )

    # ------------------------------------------------------------------ episode state
    def _draw_z(self, shape: torch.Size) -> torch.Tensor:
        if self.fixed_z is not None:
            if self.fixed_z.ndim == 1 and self.fixed_z.shape[0] != shape[-1]:
                raise ValueError(f"LearnedCrowd: z has {self.fixed_z.shape[0]} codes for {shape[-1]} humans.")
            return self.fixed_z.expand(shape).clone()
        if self.n_codes == 0:
            return torch.zeros(shape, dtype=torch.long, device=self.device)
        return torch.randint(self.n_codes, shape, generator=self.generator, device=self.device)

    def _draw_condition(self, name: str, tensordict: TensorDictBase, shape: torch.Size) -> torch.Tensor:
        """``[B, H, K]``: the fixed value of condition ``name``, or a draw from its training distribution."""
        fixed = self.fixed_condition.get(name)
        if fixed is not None:
            if fixed.ndim == 2 and fixed.shape[0] != shape[-1]:
                raise ValueError(f"LearnedCrowd: condition {name!r} has {fixed.shape[0]} rows for {shape[-1]} humans.")
            return fixed.expand(*shape, fixed.shape[-1]).clone()
        return self.spaces[name].sample(tensordict, _H, shape, self.generator, self.device)

    def reset(self, tensordict: TensorDictBase, reset_mask: torch.Tensor) -> TensorDictBase:
        """Fresh GRU state, z, scan stack and step counter for the envs where ``reset_mask`` ``[B]`` is true."""
        self.check_env(tensordict)
        scan = tensordict.get((_H, "observation", "scan"))
        B, H = scan.shape[:2]
        fresh = {
            (_H, "crowd_hidden"): torch.zeros(B, H, 1, self.hidden_size, device=scan.device),
            (_H, "crowd_latent"): self._draw_z(torch.Size([B, H])),
            (_H, "crowd_steps"): torch.zeros(B, H, dtype=torch.long, device=scan.device),
            **{(_H, "crowd_condition", name): self._draw_condition(name, tensordict, torch.Size([B, H]))
               for name in self.spaces},
        }
        if self.n_stack > 1:
            # as ScanStack: a new episode's stack holds copies of its first scan
            fresh[(_H, "crowd_scan_stack")] = scan.unsqueeze(-2).expand(B, H, self.n_stack, scan.shape[-1]).clone()
        present = set(tensordict.keys(include_nested=True))
        for key, value in fresh.items():
            if key in present:
                mask = reset_mask.view(B, *([1] * (value.ndim - 1)))
                value = torch.where(mask, value, tensordict.get(key))
            tensordict.set(key, value)
        return tensordict

    # ------------------------------------------------------------------ the policy
    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes ``("humans", "action")`` ``[B, H, 2]`` and updates the state keys.

        Args:
            tensordict: batch ``[B]`` with the humans' observations and ``"world"`` (an env
                TensorDict, or a :class:`CrowdDriver`'s crowd state).
        """
        if (_H, "crowd_steps") not in tensordict.keys(include_nested=True):
            self.reset(tensordict, torch.ones(tensordict.batch_size[0], dtype=torch.bool, device=self.device))
        else:
            self.check_env(tensordict)
        world = tensordict.get("world")
        # Used directly as a rollout policy nobody calls reset(): an env whose clock restarted after
        # this model has acted in it began a new episode.
        restarted = (world.get("time").squeeze(-1) <= 0) & (tensordict.get((_H, "crowd_steps"))[:, 0] > 0)
        if bool(restarted.any()):
            self.reset(tensordict, restarted)
        observation = tensordict.get((_H, "observation"))
        scan, state = observation.get("scan"), observation.get("state")
        B, H = scan.shape[:2]
        inputs = {"state": state}
        if self.n_stack > 1:
            stack = tensordict.get((_H, "crowd_scan_stack"))
            # the first step of an episode already holds its scan (reset); later steps push the new one
            started = (tensordict.get((_H, "crowd_steps")) > 0).view(B, H, 1, 1)
            stack = torch.where(started, torch.cat([stack[..., 1:, :], scan.unsqueeze(-2)], dim=-2), stack)
            tensordict.set((_H, "crowd_scan_stack"), stack)
            inputs["scan_stack"] = stack
        else:
            inputs["scan"] = scan
        code = tensordict.get((_H, "crowd_latent"))
        if self.n_codes:
            inputs["latent"] = torch.nn.functional.one_hot(code, self.n_codes).to(torch.float32)
            inputs["latent_index"] = code
        conditions = {name: tensordict.get((_H, "crowd_condition", name)) for name in self.spaces}
        speed_scale = None
        if "speed" in self.fixed_condition:
            # P-RL was trained with v_max = the env's v_pref (its action scale): show the policy the
            # fixed v_max in its state and convert its speed command to this env's scale.
            v_max = conditions["speed"][..., 1]
            speed_scale = v_max / state[..., 4].clamp_min(1e-9)
            inputs["state"] = torch.cat([state[..., :4], v_max.unsqueeze(-1), state[..., 5:]], dim=-1)
        moving = world.get("active")[..., :H] & ~world.get("done")[..., :H]
        hidden = tensordict.get((_H, "crowd_hidden"))
        # The noise of a [B, H] TorchRL sample, drawn whichever rows run: skipping finished humans
        # leaves the walking ones with the same draws (and the same actions) as running every row.
        noise = (torch.randn(B, H, self.action_dim, device=scan.device, generator=self.noise_generator)
                 if self.sample else None)
        if not self.skip_finished or bool(moving.all()):
            action, hidden = self._act(inputs, conditions, hidden, noise)
        elif not bool(moving.any()):
            action = scan.new_zeros(B, H, self.action_dim)
        else:
            rows = lambda value: None if value is None else value[moving]  # noqa: E731  [N, ...] walking humans
            action_rows, hidden_rows = self._act({k: rows(v) for k, v in inputs.items()},
                                                 {k: rows(v) for k, v in conditions.items()}, rows(hidden), rows(noise))
            action = scan.new_zeros(B, H, self.action_dim)
            action[moving] = action_rows
            hidden = hidden.clone()
            hidden[moving] = hidden_rows
        if speed_scale is not None:
            speed_dims = slice(0, 2) if self.kinematics == "holonomic" else slice(0, 1)
            scaled = action[..., speed_dims] * speed_scale.unsqueeze(-1)
            action = torch.cat([scaled.clamp(-1.0, 1.0), action[..., speed_dims.stop:]], dim=-1)
        action = torch.where(moving.unsqueeze(-1), action, torch.zeros_like(action))
        tensordict.set((_H, "action"), action)
        tensordict.set((_H, "crowd_hidden"), hidden)
        tensordict.set((_H, "crowd_steps"), tensordict.get((_H, "crowd_steps")) + 1)
        return tensordict

    def _act(self, inputs: dict, conditions: dict, hidden: torch.Tensor, noise: torch.Tensor | None):
        """The policy on rows ``[*lead]`` (``[B, H]``, or ``[N]`` selected humans): ``(action [*lead, A], hidden)``.

        ``noise`` ``[*lead, A]`` is the standard-normal draw of a sampled action (``None``: the
        deterministic action), mapped as TorchRL's ``TanhNormal.sample`` maps its own draw.
        """
        lead = hidden.shape[:-2]
        if len(lead) == 1:  # selected rows: one human per env row
            inputs = {k: v.unsqueeze(1) for k, v in inputs.items()}
            conditions = {k: v.unsqueeze(1) for k, v in conditions.items()}
            hidden, noise = hidden.unsqueeze(1), None if noise is None else noise.unsqueeze(1)
        rows = hidden.shape[:2]  # [B, H]
        group = {"observation": TensorDict._new_unsafe(inputs, batch_size=rows), "rnn_hidden": hidden}
        if conditions:
            group["condition"] = TensorDict._new_unsafe(conditions, batch_size=rows)
        policy_input = TensorDict._new_unsafe(
            {_H: TensorDict._new_unsafe(group, batch_size=rows),
             # a fresh episode's hidden state is already zero
             "is_init": torch.zeros(rows[0], 1, dtype=torch.bool, device=hidden.device)},
            batch_size=rows[:1],
        )
        self.networks.encoder(policy_input)
        dist = self.networks.actor.get_dist(policy_input)
        if noise is None:
            action = dist.deterministic_sample
        else:
            base = dist.root_dist
            action = noise * base.scale + base.loc  # = torch.normal(loc, scale) for this noise
            for transform in dist.transforms:
                action = transform(action)
        hidden = policy_input.get(("next", _H, "rnn_hidden"))
        if len(lead) == 1:
            action, hidden = action.squeeze(1), hidden.squeeze(1)
        return action, hidden
