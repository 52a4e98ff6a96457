"""RobotPolicy: a trained robot navigation policy (a ``run.learner=robot`` checkpoint or a robot-zoo model).

>>> policy = RobotPolicy.load("dmca/sfm_c")                                   # doctest: +SKIP
>>> env = policy.make_env(scenario="circle_cross", crowd="sfm_a", num_envs=8)  # doctest: +SKIP
>>> rollout = env.rollout(250, policy)                                         # doctest: +SKIP
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

__all__ = ["RobotPolicy", "ROBOT_ZOO", "list_robot_zoo", "initialize_from"]

#: where shipped robot policies live: ``ROBOT_ZOO/<network>/<crowd>.pt`` + ``.json`` card
ROBOT_ZOO = Path(__file__).resolve().parent.parent / "robot_zoo"
#: prefix of a robot name that means a recipe's networks before training (:meth:`RobotPolicy.untrained`)
UNTRAINED = "untrained:"
_G = "robot"


def list_robot_zoo() -> list[str]:
    """Names of the shipped robot policies (``"dmca/sfm_c"`` …), sorted."""
    from torchrl_crowd.crowds.zoo import list_zoo

    return list_zoo(ROBOT_ZOO)


class RobotPolicy(TensorDictModuleBase):
    """A trained robot policy as a TensorDict policy writing ``("robot", "action")``.

    It reads what its network needs from the env (:meth:`make_env` builds a matching env): the
    stacked scans ``("robot", "observation", "scan_stack")``, the internal state and, for
    DRL-VO, the kinematic map.

    Args:
        networks: trained :class:`~torchrl_crowd.robots.RobotNetworks`.
        recipe: the checkpoint's resolved recipe (a :class:`~torchrl_crowd.recipes.Recipe`).
        sample: sample from the Gaussian (as in training) instead of taking its mean (default).
    """

    def __init__(self, networks, recipe, sample: bool = False):
        super().__init__()
        self.networks = networks.eval().requires_grad_(False)
        self.recipe = recipe
        self.sample = bool(sample)
        self.in_keys = list(networks.inputs.in_keys)
        self.out_keys = [(_G, "action")]

    @classmethod
    def load(cls, name_or_path: str | os.PathLike, device: Any = "cpu", sample: bool = False) -> "RobotPolicy":
        """A robot policy from a robot-zoo name (``"dmca/sfm_c"``), a run directory or a checkpoint file.

        ``"untrained:RECIPE"`` gives :meth:`untrained` of that robot recipe: the reference every
        trained robot must beat, by name wherever a robot is named (Table II, the benchmarks).

        Raises:
            FileNotFoundError: nothing found (the message lists the robot zoo).
            ValueError: the checkpoint trained the crowd, not a robot.
        """
        from torchrl_crowd.robots.networks import RobotNetworks

        if str(name_or_path).startswith(UNTRAINED):
            return cls.untrained(str(name_or_path)[len(UNTRAINED):], device=device, sample=sample)
        recipe, weights = _read_robot_checkpoint(name_or_path, device, "RobotPolicy.load")
        networks = RobotNetworks.from_recipe(recipe, device=device)
        networks.load_state_dict(weights)
        return cls(networks, recipe, sample=sample)

    @classmethod
    def untrained(cls, recipe, device: Any = "cpu", sample: bool = False, seed: int = 0) -> "RobotPolicy":
        """A robot recipe's networks as training starts them (drawn under torch seed ``seed``), before any update.

        ``recipe`` is a recipe path or name, or a loaded :class:`~torchrl_crowd.recipes.Recipe` (overrides applied).

        The initial mean head is near zero, so with deterministic actions this robot drives straight ahead at
        half its preferred speed (``robot.init_speed`` when the recipe sets it), and turns towards its goal when
        the recipe sets ``robot.goal_steer`` > 0. The caller's random streams are left as they were.

        Raises:
            ValueError: the recipe trains the crowd (``run.learner`` is not ``robot``).
        """
        from torchrl_crowd.recipes import Recipe, load_recipe
        from torchrl_crowd.robots.networks import RobotNetworks

        loaded = recipe if isinstance(recipe, Recipe) else load_recipe(recipe)
        if loaded.run.learner != "robot":
            raise ValueError(f"RobotPolicy.untrained: {str(recipe)!r} trains the {loaded.run.learner!r} group. Fix: name "
                             "a robot recipe (run.learner: robot), e.g. untrained:recipes/robot/dmca_sfm_c.yaml.")
        where = torch.device(device)
        with torch.random.fork_rng(devices=[where] if where.type == "cuda" else []):
            torch.manual_seed(seed)
            networks = RobotNetworks.from_recipe(loaded, device=where)
        return cls(networks, loaded, sample=sample)

    @staticmethod
    def _find(name_or_path) -> Path:
        path = Path(name_or_path)
        candidates = [path, path / "checkpoints" / "last.pt", ROBOT_ZOO / f"{path.as_posix()}.pt"]
        for candidate in candidates:
            if candidate.is_file():
                return candidate
        from torchrl_crowd.crowds.learned import ZOO

        if (ZOO / f"{path.as_posix()}.pt").is_file():
            raise ValueError(f"RobotPolicy.load: {str(name_or_path)!r} is a crowd model of the zoo, not a robot. "
                             "Fix: load it with torchrl_crowd.crowds.LearnedCrowd.load instead.")
        raise FileNotFoundError(
            f"RobotPolicy.load: no checkpoint at {str(name_or_path)!r} (tried a file, RUN_DIR/checkpoints/last.pt "
            f"and the robot zoo {list_robot_zoo()}). Fix: train one with `torchrl-crowd train "
            f"recipes/robot/dmca_sfm_c.yaml` and pass its run directory."
        )

    @property
    def network(self) -> str:
        return self.networks.network

    def make_env(self, scenario: str | None = None, crowd: str | None = None, n_humans: int | None = None,
                 num_envs: int = 32, seed: int = 0, device: Any = None):
        """An env this policy can act in: its training env's scans and inputs, any scenario and crowd.

        Defaults are the training recipe's scenario, crowd and crowd size.
        """
        from torchrl_crowd.recipes import build_robot_env

        device = next(self.networks.parameters()).device if device is None else device
        return build_robot_env(self.recipe, num_envs=num_envs, seed=seed, device=device, scenario=scenario,
                               crowd=crowd, n_humans=n_humans)

    def make_demo_env(self, scenario: str | None = None, n_humans: int | None = None, num_envs: int = 1,
                      seed: int = 0, device: Any = None):
        """A ``CrowdEnv`` with both groups (humans moved by the caller) plus this policy's robot inputs.

        For demos and figures that drive the humans themselves and need their entries in the
        rollout (:func:`torchrl_crowd.demo.run_episode`); :meth:`make_env` hides the humans instead.
        """
        from torchrl.envs import TransformedEnv

        from torchrl_crowd.envs import CrowdEnv
        from torchrl_crowd.recipes import without_scenario_options
        from torchrl_crowd.transforms import ScanStack

        cfg = self.recipe.to_dict()
        env_cfg = cfg["env"]
        env_kwargs = env_cfg["kwargs"] if scenario is None else without_scenario_options(env_cfg["kwargs"])
        device = next(self.networks.parameters()).device if device is None else device
        base = CrowdEnv(scenario=env_cfg["scenario"] if scenario is None else scenario, num_envs=num_envs,
                        n_humans=env_cfg["n_humans"] if n_humans is None else n_humans, robot=True, device=device,
                        seed=seed, n_rays=env_cfg["n_rays"], max_range=env_cfg["max_range"], dt=env_cfg["dt"],
                        time_limit=env_cfg["time_limit"], human_kinematics=env_cfg["human_kinematics"],
                        robot_v_pref=cfg["robot"]["v_pref"], **env_kwargs)
        env = TransformedEnv(base, ScanStack(self.networks.n_stack, group=_G))
        if self.network == "drl_vo":
            from torchrl_crowd.transforms import KinematicMap

            env.append_transform(KinematicMap(group=_G))
        return env

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes ``("robot", "action")`` ``[B, 1, 2]`` (normalized ``v ∈ [0, 1]``, ``ω ∈ [−1, 1]``)."""
        mode = ExplorationType.RANDOM if self.sample else ExplorationType.DETERMINISTIC
        with set_exploration_type(mode):
            out = self.networks.policy(tensordict.clone(False))
        action = out.get((_G, "action"))
        # the env clips a sampled command to its box; do it here so callers see what is executed
        low = torch.tensor([0.0, -1.0], device=action.device)
        tensordict.set((_G, "action"), torch.maximum(torch.minimum(action, torch.ones_like(action)), low))
        return tensordict


#: the settings two robot networks must share for one's weights to fit the other: (attribute, recipe key)
_ARCHITECTURE = (("network", "robot.network"), ("variant", "robot.variant"), ("n_rays", "env.n_rays"),
                 ("max_range", "env.max_range"), ("n_stack", "model.n_stack"))


def _read_robot_checkpoint(name_or_path, device: Any, caller: str):
    """``(recipe, float32 weights)`` of a robot-zoo name, a robot run directory or a checkpoint file."""
    from torchrl_crowd.hooks.checkpoint import Checkpointer
    from torchrl_crowd.recipes import load_recipe_dict

    path = RobotPolicy._find(name_or_path)
    state = Checkpointer.load(path, map_location=device)
    if "recipe" not in state or "model" not in state:
        raise ValueError(f"{caller}: {path} is not a training checkpoint (no recipe / model).")
    recipe = load_recipe_dict(state["recipe"], source=str(path))
    if recipe.run.learner != "robot":
        raise ValueError(f"{caller}: {path} trained the {recipe.run.learner!r} group, not a robot. "
                         "Fix: load it with torchrl_crowd.crowds.LearnedCrowd.load instead.")
    return recipe, {k: v.float() if v.is_floating_point() else v for k, v in state["model"].items()}


def initialize_from(networks, name_or_path, device: Any = None):
    """Copy a trained robot's weights (actor, critic, log-std) into ``networks``, e.g. to fine-tune it.

    Args:
        networks: the :class:`~torchrl_crowd.robots.RobotNetworks` to overwrite in place.
        name_or_path: a robot-zoo name (``"dmca/sfm_c"``), a robot run directory or a checkpoint file.
        device: where the checkpoint is read to (default: the networks' device).

    Returns:
        The source's resolved recipe (a :class:`~torchrl_crowd.recipes.Recipe`).

    Raises:
        FileNotFoundError: nothing found at ``name_or_path``.
        ValueError: not a robot checkpoint, or trained with another network, variant, ray count, range or
            scan stack (the message names the setting and both values).
    """
    device = next(networks.parameters()).device if device is None else device
    recipe, weights = _read_robot_checkpoint(name_or_path, device, "initialize_from")
    source = recipe.to_dict()
    for attribute, key in _ARCHITECTURE:
        section, name = key.split(".")
        theirs, ours = source[section][name], getattr(networks, attribute)
        if theirs != ours:
            raise ValueError(f"initialize_from: {str(name_or_path)!r} was trained with {key}={theirs!r}, these networks "
                             f"have {ours!r}. Fix: set {key}={theirs!r}, or start from a robot trained with {ours!r}.")
    networks.load_state_dict(weights)
    return recipe
