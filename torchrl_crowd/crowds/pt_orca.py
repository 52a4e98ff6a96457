"""PT-ORCA: ORCA humans with personality-dependent parameters (after Guy et al., SCA 2011).

Guy, Kim, Lin & Manocha ("Simulating heterogeneous crowd behaviors using personality trait
theory", SCA 2011) map ORCA's per-agent parameters — neighbour distance, number of neighbours,
planning horizon, radius and preferred speed — to perceived personality, and summarise the
personalities with Eysenck's three PEN factors (Psychoticism, Extraversion, Neuroticism). The
paper reproduced here uses 3 personalities. :data:`PERSONALITIES` holds the parameter set of each
factor; ``docs/crowds.md`` gives the table and where its values come from.

Each human gets one personality: drawn uniformly at random at the start of every episode
(detected from ``("world", "time") == 0``, so it works with plain ``env.rollout`` and inside
:class:`~torchrl_crowd.transforms.CrowdDriver`), or fixed by the caller.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from tensordict import TensorDictBase

from torchrl_crowd.crowds.base import check_positive, check_positive_int
from torchrl_crowd.crowds.orca import ORCA

#: Personality → ORCA parameters. ``radius_margin`` (m) is added to the human's physical radius
#: (the ORCA radius is a personal space, the env's radius the body); ``speed_factor`` scales the
#: human's ``v_pref`` (the action space caps speed at ``v_pref``, so no personality can be faster).
PERSONALITIES: dict[str, dict[str, float]] = {
    # aggressive / impulsive: few, close neighbours, short planning horizon, tight personal space
    "psychoticism": {"neighbor_dist": 5.0, "max_neighbors": 3, "time_horizon": 1.5,
                     "radius_margin": 0.01, "speed_factor": 1.0},
    # active / assertive: default-like range and horizon, fast
    "extraversion": {"neighbor_dist": 10.0, "max_neighbors": 10, "time_horizon": 3.0,
                     "radius_margin": 0.1, "speed_factor": 0.9},
    # shy / tense: many, far neighbours, long planning horizon, large personal space, slow
    "neuroticism": {"neighbor_dist": 15.0, "max_neighbors": 20, "time_horizon": 8.0,
                    "radius_margin": 0.3, "speed_factor": 0.7},
}

_PARAMETER_NAMES = ("neighbor_dist", "max_neighbors", "time_horizon", "radius_margin", "speed_factor")


def _check_table(table: Mapping[str, Mapping[str, float]]) -> dict[str, dict[str, float]]:
    if not table:
        raise ValueError("the personality table is empty; give at least one personality")
    checked = {}
    for name, params in table.items():
        missing = [p for p in _PARAMETER_NAMES if p not in params]
        if missing:
            raise ValueError(f"personality {name!r} lacks {missing}; each needs {_PARAMETER_NAMES}")
        checked[name] = {
            "neighbor_dist": check_positive(f"{name}.neighbor_dist", params["neighbor_dist"]),
            "max_neighbors": check_positive_int(f"{name}.max_neighbors", params["max_neighbors"], allow_zero=True),
            "time_horizon": check_positive(f"{name}.time_horizon", params["time_horizon"]),
            "radius_margin": check_positive(f"{name}.radius_margin", params["radius_margin"], allow_zero=True),
            "speed_factor": check_positive(f"{name}.speed_factor", params["speed_factor"]),
        }
        if checked[name]["speed_factor"] > 1:
            raise ValueError(
                f"{name}.speed_factor must be <= 1 (speed is capped at v_pref by the action space), "
                f"got {params['speed_factor']}"
            )
    return checked


class PTORCA(ORCA):
    """Personality-trait ORCA: per-human ORCA parameters from a personality table.

    Args:
        personality: ``None`` (default) draws each human's personality uniformly at random at the
            start of every episode; a name gives every human that personality; a sequence of ``H``
            names fixes the personality of each human index.
        table: personality → parameters (default :data:`PERSONALITIES`); each entry needs
            ``neighbor_dist`` (m), ``max_neighbors``, ``time_horizon`` (s), ``radius_margin`` (m)
            and ``speed_factor`` (in ``(0, 1]``).
        time_horizon_obst: s, wall horizon shared by all personalities.
        seed: seed of the personality draws.
        kinematics: ``"unicycle"`` or ``"holonomic"`` humans.
        compile_solver: ``"auto"``, ``True`` or ``False``, as for :class:`~torchrl_crowd.crowds.ORCA`.

    Attributes:
        personality_index: ``[B, H]`` long, the current personality of each human (index into
            :attr:`personality_names`), available after the first call.
    """

    def __init__(
        self,
        personality: str | Sequence[str] | None = None,
        table: Mapping[str, Mapping[str, float]] | None = None,
        time_horizon_obst: float = 5.0,
        seed: int = 0,
        kinematics: str = "unicycle",
        compile_solver: bool | str = "auto",
    ) -> None:
        super().__init__(time_horizon_obst=time_horizon_obst, safety_space=0.0, kinematics=kinematics,
                         compile_solver=compile_solver)
        self.in_keys = [*self.in_keys, ("world", "time")]  # episode starts trigger new draws
        self.table = _check_table(PERSONALITIES if table is None else table)
        self.personality_names = list(self.table)
        if personality is None:
            self.fixed = None
        else:
            names = [personality] if isinstance(personality, str) else list(personality)
            unknown = [n for n in names if n not in self.table]
            if unknown or not names:
                raise ValueError(f"unknown personality {unknown or names}; choose from {self.personality_names}")
            self.fixed = [self.personality_names.index(n) for n in names]
            self._broadcast_one = isinstance(personality, str)
        self.seed = int(seed)
        self._generator = None
        self.personality_index = None
        columns = {p: [self.table[n][p] for n in self.personality_names] for p in _PARAMETER_NAMES}
        self._columns = {p: torch.tensor(v, dtype=torch.float32) for p, v in columns.items()}

    def _assign(self, world: TensorDictBase, n_humans: int) -> torch.Tensor:
        batch = world.batch_size[0]
        device = world.device if world.device is not None else world.get("position").device
        if self.fixed is not None:
            index = torch.tensor(self.fixed, dtype=torch.long, device=device)
            if self._broadcast_one:
                index = index.expand(n_humans)
            elif index.numel() != n_humans:
                raise ValueError(f"{index.numel()} personalities given for {n_humans} humans")
            return index.expand(batch, n_humans)
        if self._generator is None or self._generator.device != torch.device(device):
            self._generator = torch.Generator(device=device)
            self._generator.manual_seed(self.seed)
        if self.personality_index is None or self.personality_index.shape != (batch, n_humans):
            self.personality_index = torch.zeros(batch, n_humans, dtype=torch.long, device=device)
            new_episode = torch.ones(batch, dtype=torch.bool, device=device)
        else:
            new_episode = world.get("time").reshape(batch) <= 0
        if bool(new_episode.any()):
            draw = torch.randint(len(self.personality_names), (batch, n_humans),
                                 generator=self._generator, device=device)
            self.personality_index = torch.where(new_episode.unsqueeze(-1), draw, self.personality_index)
        return self.personality_index

    def agent_parameters(self, world: TensorDictBase, n_humans: int) -> dict:
        """Per-human ORCA parameters ``[B, H]`` from each human's personality."""
        index = self._assign(world, n_humans)
        self.personality_index = index
        radius = world.get("radius")[..., :n_humans]
        pick = lambda name: self._columns[name].to(radius.device)[index]  # noqa: E731
        return {
            "neighbor_dist": pick("neighbor_dist"),
            "max_neighbors": pick("max_neighbors").long(),
            "time_horizon": pick("time_horizon"),
            "time_horizon_obst": torch.full_like(radius, self.time_horizon_obst),
            "radius": radius + pick("radius_margin"),
            "max_speed": world.get("v_pref")[..., :n_humans] * pick("speed_factor"),
        }
