"""Robot navigation networks on one flat input: DMCA (Fan et al., IJRR 2020) and DRL-VO (Xie & Dames, T-RO 2023).

:class:`~torchrl_crowd.objectives.HAPPOLoss` reads a single feature tensor ``("robot", "feature")``
per agent-step, so the robot's observation is packed once by the parameter-free
:class:`RobotInputs` and every tower (actor or critic) unpacks the same flat vector by a fixed
layout (:func:`robot_input_layout`). The actors return the mean and standard deviation of an
unbounded Gaussian over the env's normalized command (``v`` in ``(0, 1)``, ``ω`` in ``(−1, 1)``);
:func:`make_robot_actor` wraps one into a TorchRL :class:`~torchrl.modules.ProbabilisticActor`.
The critics return ``(V_main, V_aux)`` with ``V_aux ≡ 0``: the robot has no auxiliary reward.
"""

from __future__ import annotations

import inspect
import math
from typing import Callable, Sequence

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch import nn
from torchrl.modules import IndependentNormal, ProbabilisticActor

from torchrl_crowd.modules.row_chunks import map_row_chunks, resolve_chunk_rows

__all__ = [
    "RobotInputs",
    "DMCAActor",
    "DMCACritic",
    "DRLVOActor",
    "DRLVOCritic",
    "make_robot_actor",
    "robot_input_layout",
    "pool_scan_history",
    "subgoal_from_state",
    "DRLVO_GRID",
]

#: side of DRL-VO's square input image, and the number of pooled bins per scan
DRLVO_GRID = 80
#: size of ``(G, "observation", "state")``: d_g, h_g, vx, vy, v_pref, radius
STATE_DIM = 6
#: scans each network reads by default (the papers' values)
_DEFAULT_STACK = {"dmca": 3, "drl_vo": 10}
#: DRL-VO trunk presets: ``original`` follows the reference network, ``narrow`` is for 2 CPU cores
_DRLVO_VARIANTS = {
    "original": {"width": 1.0, "blocks": (2, 1, 1), "stem_stride": 1},
    "narrow": {"width": 0.25, "blocks": (1, 1, 1), "stem_stride": 2},
}


# ---------------------------------------------------------------------------------- pure functions
def robot_input_layout(network: str, n_stack: int | None = None, n_rays: int = 720) -> dict[str, tuple[int, ...]]:
    """Named pieces of the flat robot input, in order, with their per-sample shapes.

    ``dmca``: ``scan_stack (n_stack, n_rays)`` m, oldest first; ``goal (2,)`` = (d_g m, h_g rad);
    ``velocity (2,)`` = (vx, vy) m/s in the robot frame.

    ``drl_vo``: ``kinematic_map (2, 80, 80)`` pedestrian (vx, vy) m/s, channel-major;
    ``scan_pooled (2·n_stack, 80)`` m, rows ``2k`` / ``2k+1`` = min / mean of scan ``k`` (oldest
    first) over 80 equal sectors (:func:`pool_scan_history`); ``subgoal (2,)`` = (x, y) m in the
    robot frame (:func:`subgoal_from_state`).

    Raises:
        ValueError: unknown network, ``n_stack`` < 1, or (DRL-VO) ``n_rays`` not a multiple of 80 or
            ``2·n_stack`` > 80.
    """
    if network not in _DEFAULT_STACK:
        raise ValueError(f"robot_input_layout: unknown network {network!r}; choose one of {sorted(_DEFAULT_STACK)}.")
    n_stack = _DEFAULT_STACK[network] if n_stack is None else n_stack
    if isinstance(n_stack, bool) or not isinstance(n_stack, int) or n_stack < 1:
        raise ValueError(f"robot_input_layout: n_stack must be a positive int, got {n_stack!r}.")
    if isinstance(n_rays, bool) or not isinstance(n_rays, int) or n_rays < 1:
        raise ValueError(f"robot_input_layout: n_rays must be a positive int, got {n_rays!r}.")
    if network == "dmca":
        return {"scan_stack": (n_stack, n_rays), "goal": (2,), "velocity": (2,)}
    _check_drlvo_scans(n_stack, n_rays, "robot_input_layout")
    return {
        "kinematic_map": (2, DRLVO_GRID, DRLVO_GRID),
        "scan_pooled": (2 * n_stack, DRLVO_GRID),
        "subgoal": (2,),
    }


def _check_drlvo_scans(n_stack: int, n_rays: int | None, owner: str) -> None:
    if 2 * n_stack > DRLVO_GRID:
        raise ValueError(
            f"{owner}: DRL-VO stacks 2 pooled rows per scan into an {DRLVO_GRID}-row image, so n_stack must be "
            f"<= {DRLVO_GRID // 2}, got {n_stack}."
        )
    if n_rays is not None and n_rays % DRLVO_GRID:
        lower = math.floor(n_rays / DRLVO_GRID) * DRLVO_GRID
        upper = math.ceil(n_rays / DRLVO_GRID) * DRLVO_GRID
        nearest = [n for n in (lower, upper) if n > 0]
        raise ValueError(
            f"{owner}: DRL-VO pools each scan into {DRLVO_GRID} equal sectors, so n_rays must be a multiple of "
            f"{DRLVO_GRID}, got {n_rays}; use e.g. n_rays={' or '.join(map(str, nearest))}."
        )


def pool_scan_history(scan_stack: torch.Tensor, bins: int = DRLVO_GRID) -> torch.Tensor:
    """DRL-VO's lidar history: ``[..., n, n_rays]`` → ``[..., 2n, bins]`` (metres).

    Each scan is cut into ``bins`` sectors of ``n_rays / bins`` consecutive rays; row ``2k`` holds
    the minimum and row ``2k + 1`` the mean of scan ``k`` over every sector (the minimum keeps the
    nearest return, the mean how much of the sector is open).
    """
    n_rays = scan_stack.shape[-1]
    if scan_stack.ndim < 2 or n_rays % bins:
        raise ValueError(f"pool_scan_history: expected scans [..., n, k·{bins}], got {tuple(scan_stack.shape)}.")
    sectors = scan_stack.unflatten(-1, (bins, n_rays // bins))
    pooled = torch.stack((sectors.amin(-1), sectors.mean(-1)), dim=-2)  # [..., n, 2, bins]
    return pooled.flatten(-3, -2)


def subgoal_from_state(state: torch.Tensor, max_norm: float = 2.0) -> torch.Tensor:
    """The goal in the robot frame as Cartesian ``(x, y)`` m, its norm clipped to ``max_norm``.

    ``state[..., 0]`` is the goal distance d_g (m) and ``state[..., 1]`` the heading h_g (rad):
    the result is ``min(d_g, max_norm)·(cos h_g, sin h_g)``, a waypoint at most ``max_norm``
    ahead along the straight line to the goal (DRL-VO's pure-pursuit sub-goal sits 2 m ahead on
    the planned path; without a planner the straight line is the path).
    """
    distance = state[..., 0].clamp(0.0, max_norm)
    heading = state[..., 1]
    return torch.stack((distance * torch.cos(heading), distance * torch.sin(heading)), dim=-1)


def _split(flat: torch.Tensor, layout: dict[str, tuple[int, ...]]) -> list[torch.Tensor]:
    """``[N, D]`` → one ``[N, *shape]`` tensor per layout entry."""
    pieces, start = [], 0
    for shape in layout.values():
        size = math.prod(shape)
        pieces.append(flat[:, start : start + size].reshape(flat.shape[0], *shape))
        start += size
    return pieces


def _count_multiply_adds(module: nn.Module, input_dim: int) -> int:
    """Multiply-adds of the Linear and Conv layers of one forward pass on one sample (hooks)."""
    total = 0

    def count(layer: nn.Module, _inputs, output: torch.Tensor) -> None:
        nonlocal total
        if isinstance(layer, nn.Linear):
            total += layer.in_features * layer.out_features
        else:  # Conv1d / Conv2d: every output element reads (in / groups) · kernel inputs
            total += output.numel() * (layer.in_channels // layer.groups) * math.prod(layer.kernel_size)

    handles = [m.register_forward_hook(count) for m in module.modules() if isinstance(m, (nn.Linear, nn.Conv1d, nn.Conv2d))]
    try:
        parameter = next(module.parameters())
        with torch.no_grad():
            module(torch.zeros(1, input_dim, dtype=parameter.dtype, device=parameter.device))
    finally:
        for handle in handles:
            handle.remove()
    return total


def _positive_ints(values: Sequence[int], name: str, owner: str) -> tuple[int, ...]:
    values = tuple(values)
    if not values or any(isinstance(v, bool) or not isinstance(v, int) or v < 1 for v in values):
        raise ValueError(f"{owner}: {name} must be a non-empty sequence of positive ints, got {list(values)}.")
    return values


# ---------------------------------------------------------------------------------- input builder
class RobotInputs(TensorDictModuleBase):
    """Packs the robot's observation into the flat vector ``(G, "feature")`` both towers read.

    No parameters: it runs on the device and dtype of its inputs. HAPPOLoss takes it as its
    ``encoder`` (``recurrent = False``), so the flat vector is rebuilt from the stored
    observations whenever the loss needs it.

    Layout (:func:`robot_input_layout`, in this order, every piece flattened):

    * ``"dmca"``: ``scan_stack`` ``n_stack·n_rays`` (m) ⊕ ``(d_g, h_g)`` ⊕ ``(vx, vy)`` →
      ``input_dim = n_stack·n_rays + 4`` (2,164 for 3 × 720 rays).
    * ``"drl_vo"``: ``kinematic_map`` 2·80·80 (m/s) ⊕ ``scan_pooled`` 2·n_stack·80 (m, min/mean
      rows per scan, :func:`pool_scan_history`) ⊕ ``subgoal`` 2 (m, :func:`subgoal_from_state`)
      → ``input_dim = 12,800 + 160·n_stack + 2`` (14,402 for 10 scans). The pooled rows are not
      tiled to 80 × 80 here (that would store 4× more per step); the towers tile them.

    Values stay in physical units; each tower normalizes its own inputs.

    Args:
        network: ``"dmca"`` or ``"drl_vo"``.
        n_stack: scans in ``(G, "observation", "scan_stack")`` (default: DMCA 3, DRL-VO 10).
        n_rays: rays per scan (a multiple of 80 for DRL-VO: 720 gives 9-ray sectors).
        max_range: scan range (m); only checked here, the towers divide by it.
        group: agent group.
        subgoal_max: DRL-VO only: the sub-goal's norm is clipped to this (m; 2 m = the original's
            pure-pursuit look-ahead).

    Keys (G = group):
        reads ``(G, "observation", "scan_stack")`` ``[..., n_stack, n_rays]``,
        ``(G, "observation", "state")`` ``[..., 6]`` and, for DRL-VO,
        ``(G, "observation", "kinematic_map")`` ``[..., 2, 80, 80]``; writes ``(G, "feature")``
        ``[..., input_dim]`` (``[B, 1, input_dim]`` for the env's robot group, any leading dims).

    Examples:
        >>> inputs = RobotInputs("dmca", n_stack=3, n_rays=720)
        >>> td = TensorDict({"robot": {"observation": {"scan_stack": torch.rand(4, 1, 3, 720) * 6,
        ...     "state": torch.rand(4, 1, 6)}}}, [4])
        >>> inputs(td)["robot", "feature"].shape
        torch.Size([4, 1, 2164])
    """

    recurrent = False

    def __init__(
        self,
        network: str = "dmca",
        n_stack: int | None = None,
        n_rays: int = 720,
        max_range: float = 6.0,
        group: str = "robot",
        subgoal_max: float = 2.0,
    ) -> None:
        super().__init__()
        self.layout = robot_input_layout(network, n_stack, n_rays)
        if not max_range > 0:
            raise ValueError(f"RobotInputs: max_range must be > 0 metres, got {max_range}.")
        if not subgoal_max > 0 or math.isinf(subgoal_max):
            raise ValueError(f"RobotInputs: subgoal_max must be a finite distance > 0 m, got {subgoal_max}.")
        self.network = network
        self.n_stack = _DEFAULT_STACK[network] if n_stack is None else int(n_stack)
        self.n_rays = int(n_rays)
        self.max_range = float(max_range)
        self.subgoal_max = float(subgoal_max)
        self.group = group
        self.input_dim = sum(math.prod(shape) for shape in self.layout.values())
        self.scan_key = (group, "observation", "scan_stack")
        self.state_key = (group, "observation", "state")
        self.map_key = (group, "observation", "kinematic_map")
        self.feature_key = (group, "feature")
        self._expected = {self.scan_key: (self.n_stack, self.n_rays), self.state_key: (STATE_DIM,)}
        if network == "drl_vo":
            self._expected = {self.map_key: (2, DRLVO_GRID, DRLVO_GRID), **self._expected}
        self.in_keys = list(self._expected)
        self.out_keys = [self.feature_key]

    def _read(self, tensordict: TensorDictBase, key) -> torch.Tensor:
        value = tensordict.get(key, None)
        if value is None:
            fix = {self.scan_key: f"add ScanStack({self.n_stack}, group={self.group!r}) to the env",
                   self.map_key: f"add KinematicMap(group={self.group!r}) to the env"}.get(key, "check the env")
            raise KeyError(f"RobotInputs({self.network!r}): {key} is missing; {fix}.")
        expected = self._expected[key]
        if tuple(value.shape[value.ndim - len(expected):]) != expected or value.ndim < len(expected):
            raise ValueError(
                f"RobotInputs({self.network!r}): {key} must be [..., {', '.join(map(str, expected))}], "
                f"got {tuple(value.shape)}."
            )
        return value

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        values = {key: self._read(tensordict, key) for key in self.in_keys}
        leads = {key: tuple(v.shape[: v.ndim - len(self._expected[key])]) for key, v in values.items()}
        if len(set(leads.values())) > 1:
            raise ValueError(f"RobotInputs({self.network!r}): the inputs disagree on the leading dims: {leads}.")
        flat = self.pack(values[self.scan_key], values[self.state_key], values.get(self.map_key))
        tensordict.set(self.feature_key, flat)
        return tensordict

    def pack(self, scan_stack: torch.Tensor, state: torch.Tensor,
             kinematic_map: torch.Tensor | None = None) -> torch.Tensor:
        """The flat input from plain tensors (no checks; what :meth:`forward` and exported actors run).

        Args:
            scan_stack: ``[..., n_stack, n_rays]`` ranges (m), oldest first.
            state: ``[..., 6]`` robot state (d_g, h_g, vx, vy, v_pref, radius); only the first four are read.
            kinematic_map: ``[..., 2, 80, 80]`` (DRL-VO only).

        Returns:
            ``[..., input_dim]``.
        """
        lead = scan_stack.shape[:-2]
        state = state.to(scan_stack.dtype)
        if self.network == "dmca":
            parts = [scan_stack.reshape(*lead, -1), state[..., 0:2], state[..., 2:4]]
        else:
            parts = [
                kinematic_map.to(scan_stack.dtype).reshape(*lead, -1),
                pool_scan_history(scan_stack).reshape(*lead, -1),
                subgoal_from_state(state, self.subgoal_max),
            ]
        return torch.cat(parts, dim=-1)


# ---------------------------------------------------------------------------------- shared plumbing
class _FlatInputNet(nn.Module):
    """Checks the flat input, folds the leading dims into rows and runs ``fn`` in row chunks."""

    input_dim: int
    chunk_rows: int | str | None

    def _rows(self, inputs: torch.Tensor, fn: Callable[[torch.Tensor], torch.Tensor]) -> torch.Tensor:
        tracing = torch.jit.is_tracing()
        if not tracing and (inputs.ndim < 1 or inputs.shape[-1] != self.input_dim):
            raise ValueError(
                f"{type(self).__name__}: expected the flat robot input [..., {self.input_dim}] (layout "
                f"{self.layout}), got {tuple(inputs.shape)}; build it with a matching RobotInputs."
            )
        lead = inputs.shape[:-1]
        rows = inputs.reshape(-1, self.input_dim)
        # a trace records one pass, valid for any batch size (chunking would freeze the split sizes)
        out = fn(rows) if tracing else map_row_chunks(fn, self.chunk_rows, rows)
        return out.reshape(*lead, out.shape[-1])

    def multiply_adds(self) -> int:
        """Multiply-adds of one forward pass for one sample (Linear and Conv layers only)."""
        return _count_multiply_adds(self, self.input_dim)


class _GaussianActor(_FlatInputNet):
    """``tower → MLP(hidden, Tanh) → Linear(2)`` → ``(sigmoid v, tanh ω)``, free log-std."""

    def _build_head(self, tower_dim: int, hidden: Sequence[int], init_log_std: float | Sequence[float],
                    goal_steer: float, init_speed: float | None, device) -> None:
        values = [init_log_std] if isinstance(init_log_std, (int, float)) else list(init_log_std)
        if len(values) not in (1, 2) or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            raise ValueError(f"{type(self).__name__}: init_log_std must be one finite number or a finite "
                             f"(speed, turn) pair, got {init_log_std!r}.")
        if isinstance(goal_steer, bool) or not isinstance(goal_steer, (int, float)) or not (
                math.isfinite(goal_steer) and goal_steer >= 0):
            raise ValueError(f"{type(self).__name__}: goal_steer must be a finite gain >= 0 (0: no steering prior), "
                             f"got {goal_steer!r}.")
        self.goal_steer = float(goal_steer)
        names = list(self.layout)
        goal_key = "goal" if "goal" in self.layout else "subgoal"
        self._goal_column = sum(math.prod(self.layout[name]) for name in names[: names.index(goal_key)])
        if init_speed is not None and (isinstance(init_speed, bool) or not isinstance(init_speed, (int, float))
                                       or not 0.0 < init_speed < 1.0):
            raise ValueError(f"{type(self).__name__}: init_speed must be a normalized speed in (0, 1) (None: 0.5), "
                             f"got {init_speed!r}.")
        self.mlp = _tanh_mlp(tower_dim, hidden, device)
        self.mean_head = nn.Linear(hidden[-1] if hidden else tower_dim, 2, device=device)
        # near-zero means at the start: v ≈ 0.5, ω ≈ 0 whatever the input (SB3's action-net gain)
        nn.init.orthogonal_(self.mean_head.weight, gain=0.01)
        nn.init.zeros_(self.mean_head.bias)
        if init_speed is not None:  # the speed's bias at logit(init_speed): v ≈ init_speed whatever the input
            with torch.no_grad():
                self.mean_head.bias[0] = math.log(init_speed / (1.0 - init_speed))
        self.log_std = nn.Parameter(torch.tensor([float(v) for v in values], device=device).expand(2).clone())

    def _goal_heading(self, flat: torch.Tensor) -> torch.Tensor:
        """``[N, D]`` flat input → ``[N, 1]`` bearing of the goal in the robot frame (rad, + = left): DMCA's
        ``h_g`` itself, DRL-VO's sub-goal angle."""
        goal = flat[:, self._goal_column : self._goal_column + 2]
        if "goal" in self.layout:  # (d_g, h_g)
            return goal[:, 1:2]
        return torch.atan2(goal[:, 1:2], goal[:, 0:1])  # the sub-goal (x, y)

    def _loc_rows(self, flat: torch.Tensor) -> torch.Tensor:
        raw = self.mean_head(self.mlp(self.tower(flat)))
        turn = raw[:, 1:2]
        if self.goal_steer:
            # steering prior: with the learned term at zero the mean turn is tanh(k·h_g), a pure-pursuit
            # controller towards the goal; the network learns the departures from it
            turn = turn + self.goal_steer * self._goal_heading(flat)
        return torch.cat((torch.sigmoid(raw[:, 0:1]), torch.tanh(turn)), dim=-1)

    def forward(self, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc = self._rows(inputs, self._loc_rows)
        return loc, self.log_std.exp().expand_as(loc)


class _ValueCritic(_FlatInputNet):
    """``tower → MLP(hidden, Tanh) → Linear(1)``; returns ``(V_main, V_aux ≡ 0)``."""

    def _build_head(self, tower_dim: int, hidden: Sequence[int], device) -> None:
        self.mlp = _tanh_mlp(tower_dim, hidden, device)
        self.value_head = nn.Linear(hidden[-1] if hidden else tower_dim, 1, device=device)
        nn.init.orthogonal_(self.value_head.weight, gain=1.0)
        nn.init.zeros_(self.value_head.bias)

    def _value_rows(self, flat: torch.Tensor) -> torch.Tensor:
        return self.value_head(self.mlp(self.tower(flat)))

    def forward(self, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        value = self._rows(inputs, self._value_rows)
        return value, torch.zeros_like(value)


def _tanh_mlp(in_dim: int, hidden: Sequence[int], device) -> nn.Sequential:
    layers: list[nn.Module] = []
    for size in hidden:
        layers += [nn.Linear(in_dim, size, device=device), nn.Tanh()]
        in_dim = size
    return nn.Sequential(*layers)


# ---------------------------------------------------------------------------------- DMCA
class _DMCATower(nn.Module):
    """``[N, D]`` flat DMCA input → ``[N, hidden]``: the 1-D scan CNN, FC, then the goal/velocity join."""

    def __init__(self, n_rays, n_stack, max_range, channels, kernels, strides, fc_dim, hidden, device, owner):
        super().__init__()
        channels = _positive_ints(channels, "channels", owner)
        kernels = _positive_ints(kernels, "kernels", owner)
        strides = _positive_ints(strides, "strides", owner)
        if not len(channels) == len(kernels) == len(strides):
            raise ValueError(
                f"{owner}: channels {list(channels)}, kernels {list(kernels)} and strides {list(strides)} must have "
                "one entry per convolution."
            )
        if isinstance(fc_dim, bool) or not isinstance(fc_dim, int) or fc_dim < 1 or not isinstance(hidden, int) or hidden < 1:
            raise ValueError(f"{owner}: fc_dim ({fc_dim}) and hidden ({hidden}) must be positive ints.")
        if not max_range > 0:
            raise ValueError(f"{owner}: max_range must be > 0 metres, got {max_range}.")
        self.layout = robot_input_layout("dmca", n_stack, n_rays)
        self.max_range = float(max_range)
        convs, length, in_channels = [], n_rays, n_stack
        for out_channels, kernel, stride in zip(channels, kernels, strides):
            if length < kernel:
                raise ValueError(
                    f"{owner}: a Conv1d with kernel {kernel} needs at least {kernel} inputs, but gets {length} "
                    f"(n_rays={n_rays}, kernels {list(kernels)}, strides {list(strides)}); use more rays or smaller kernels."
                )
            convs.append(nn.Conv1d(in_channels, out_channels, kernel_size=kernel, stride=stride, device=device))
            length, in_channels = (length - kernel) // stride + 1, out_channels
        self.convs = nn.ModuleList(convs)
        self.scan_fc = nn.Linear(in_channels * length, fc_dim, device=device)
        self.join_fc = nn.Linear(fc_dim + 4, hidden, device=device)
        self.out_dim = hidden

    def forward(self, flat: torch.Tensor) -> torch.Tensor:
        scan, goal, velocity = _split(flat, self.layout)
        x = scan * (1.0 / self.max_range)
        for conv in self.convs:
            x = F.relu(conv(x))
        x = F.relu(self.scan_fc(x.flatten(1)))
        return F.relu(self.join_fc(torch.cat((x, goal, velocity), dim=-1)))


class DMCAActor(_GaussianActor):
    """DMCA policy (Fan et al., IJRR 2020, the paper's [24]) on the flat ``"dmca"`` robot input.

    ``scan_stack / max_range → Conv1d(n_stack, 32, k5, s2) → ReLU → Conv1d(32, 32, k3, s2) → ReLU →
    flatten → FC 256 → ReLU``; ``⊕ [(d_g, h_g), (vx, vy)] → FC 128 → ReLU → Linear(2)`` →
    ``loc = (sigmoid v, tanh ω)``; ``scale = exp(log_std)`` with a free, state-independent
    ``log_std`` (as in DMCA). The original read 512 rays; this one reads the env's ``n_rays``
    (720 by default: the first FC is then 32·178 → 256, and of the 2.2 M multiply-adds per sample
    1.5 M are in it). Public implementations of this network pad the convolutions by 1; this one
    follows the paper (no padding).

    Args:
        n_rays: rays per scan.
        n_stack: scans stacked as input channels (DMCA: 3).
        max_range: scan range (m); scans are divided by it.
        channels, kernels, strides: one entry per Conv1d (paper: (32, 32), (5, 3), (2, 2)).
        fc_dim: width of the FC after the convolutions (paper: 256).
        hidden: width of the FC after the goal/velocity join (paper: 128).
        init_log_std: initial log standard deviation of both action dims, or a ``(speed, turn)`` pair
            of them. Default −0.5 (σ ≈ 0.61, 60 % of the v interval: broad exploration that the
            clipped env box still makes useful); public implementations start at 0 (σ = 1).
        goal_steer: gain k of a steering prior, not in DMCA: the mean turn becomes ``tanh(raw_ω + k·h_g)``
            (h_g the goal's bearing in the robot frame, rad), so an untrained actor turns towards its goal
            like a pure-pursuit controller and training learns the departures from it. 0 (default): DMCA's
            head, ``tanh(raw_ω)``.
        init_speed: the normalized speed the untrained actor commands, v ≈ ``init_speed`` whatever the input
            (the speed output's bias starts at its logit). None (default): 0.5, the sigmoid of the near-zero
            initial output.
        chunk_rows: rows per chunk of a large batch (see :func:`~torchrl_crowd.modules.row_chunks.map_row_chunks`);
            the output does not depend on it. A ``torch.jit.trace`` runs one unchunked pass: the
            traced net takes any batch size with the traced number of leading dims.
        device: parameter device.

    Shapes:
        ``forward(inputs [..., input_dim])`` → ``(loc [..., 2], scale [..., 2])``, ``input_dim =
        n_stack·n_rays + 4``; ``loc[..., 0]`` ∈ (0, 1) is the normalized speed, ``loc[..., 1]`` ∈
        (−1, 1) the normalized turn rate.

    Examples:
        >>> actor = DMCAActor(n_rays=720, n_stack=3)
        >>> loc, scale = actor(torch.rand(8, 1, actor.input_dim))
        >>> loc.shape, scale.shape
        (torch.Size([8, 1, 2]), torch.Size([8, 1, 2]))
    """

    def __init__(
        self,
        n_rays: int = 720,
        n_stack: int = 3,
        max_range: float = 6.0,
        channels: Sequence[int] = (32, 32),
        kernels: Sequence[int] = (5, 3),
        strides: Sequence[int] = (2, 2),
        fc_dim: int = 256,
        hidden: int = 128,
        init_log_std: float | Sequence[float] = -0.5,
        goal_steer: float = 0.0,
        init_speed: float | None = None,
        chunk_rows: int | str | None = "auto",
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        self.chunk_rows = resolve_chunk_rows(chunk_rows, "DMCAActor")
        self.tower = _DMCATower(n_rays, n_stack, max_range, channels, kernels, strides, fc_dim, hidden, device, "DMCAActor")
        self.layout = self.tower.layout
        self.input_dim = sum(math.prod(s) for s in self.layout.values())
        self._build_head(self.tower.out_dim, (), init_log_std, goal_steer, init_speed, device)


class DMCACritic(_ValueCritic):
    """DMCA value network: a separate tower shaped like :class:`DMCAActor`'s, ending in ``Linear(1)``.

    Use it as ``TensorDictModule(critic, in_keys=[("robot", "feature")], out_keys=[("robot",
    "state_value_main"), ("robot", "state_value_aux")])``: HAPPOLoss trains both heads, and the
    robot has no auxiliary reward, so the second output is identically zero (its target is zero
    too, so it adds nothing to the loss).

    Args:
        chunk_rows: as in :class:`DMCAActor`.
        device: parameter device.
        **tower: the tower's keyword arguments, as in :class:`DMCAActor` (``n_rays``, ``n_stack``,
            ``max_range``, ``channels``, ``kernels``, ``strides``, ``fc_dim``, ``hidden``; same defaults).

    Shapes:
        ``forward(inputs [..., input_dim])`` → ``(value [..., 1], zeros [..., 1])`` (return units).
    """

    def __init__(self, chunk_rows: int | str | None = "auto", device: torch.device | str | None = None,
                 **tower) -> None:
        super().__init__()
        options = _tower_options(tower, _DMCA_TOWER_DEFAULTS, "DMCACritic")
        self.chunk_rows = resolve_chunk_rows(chunk_rows, "DMCACritic")
        self.tower = _DMCATower(**options, device=device, owner="DMCACritic")
        self.layout = self.tower.layout
        self.input_dim = sum(math.prod(s) for s in self.layout.values())
        self._build_head(self.tower.out_dim, (), device)


def _tower_options(given: dict, defaults: dict, owner: str) -> dict:
    """The actor's tower defaults with ``given`` on top; an unknown name is a TypeError naming the accepted ones."""
    unknown = sorted(set(given) - set(defaults))
    if unknown:
        raise TypeError(f"{owner}: unknown argument(s) {unknown}; the tower takes {sorted(defaults)}.")
    return {**defaults, **given}


def _signature_defaults(function, names: Sequence[str]) -> dict:
    """``{name: default}`` of ``function``'s parameters ``names``."""
    return {name: p.default for name, p in inspect.signature(function).parameters.items() if name in names}


#: DMCAActor's tower arguments and defaults (DMCACritic's tower takes the same)
_DMCA_TOWER_DEFAULTS = _signature_defaults(
    DMCAActor.__init__, ("n_rays", "n_stack", "max_range", "channels", "kernels", "strides", "fc_dim", "hidden"))



# ---------------------------------------------------------------------------------- DRL-VO
def _norm(kind: str, channels: int, device) -> nn.Module:
    if kind == "none":
        return nn.Identity()
    # groups of 8 channels at most; gcd keeps it a divisor of any width
    return nn.GroupNorm(math.gcd(channels, 8), channels, device=device)


class _Bottleneck(nn.Module):
    """ResNet v1.5 bottleneck with expansion 2: ``1×1 → 3×3 (stride) → 1×1``, norm + ReLU, residual."""

    def __init__(self, in_channels: int, planes: int, stride: int, norm: str, device) -> None:
        super().__init__()
        out_channels, bias = 2 * planes, norm == "none"
        self.conv1 = nn.Conv2d(in_channels, planes, 1, bias=bias, device=device)
        self.norm1 = _norm(norm, planes, device)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride=stride, padding=1, bias=bias, device=device)
        self.norm2 = _norm(norm, planes, device)
        self.conv3 = nn.Conv2d(planes, out_channels, 1, bias=bias, device=device)
        self.norm3 = _norm(norm, out_channels, device)
        self.shortcut = None
        if stride != 1 or in_channels != out_channels:
            self.shortcut = nn.Sequential(
                nn.Conv2d(in_channels, out_channels, 1, stride=stride, bias=bias, device=device),
                _norm(norm, out_channels, device),
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = F.relu(self.norm1(self.conv1(x)))
        out = F.relu(self.norm2(self.conv2(out)))
        out = self.norm3(self.conv3(out))
        identity = x if self.shortcut is None else self.shortcut(x)
        return F.relu(out + identity)


def _fuse_branch(channels: int, norm: str, device) -> nn.Sequential:
    """DRL-VO's extra residual branch after a stage: ``1×1 (C→C/2) → 3×3 → 1×1 (→C)``, with biases."""
    mid = max(1, channels // 2)
    return nn.Sequential(
        nn.Conv2d(channels, mid, 1, device=device), _norm(norm, mid, device), nn.ReLU(),
        nn.Conv2d(mid, mid, 3, padding=1, device=device), _norm(norm, mid, device), nn.ReLU(),
        nn.Conv2d(mid, channels, 1, device=device), _norm(norm, channels, device),
    )


class _DRLVOTower(nn.Module):
    """``[N, D]`` flat DRL-VO input → ``[N, fc_dim]``: 3-channel 80×80 image → ResNet trunk → ⊕ sub-goal → FC."""

    def __init__(self, n_stack, max_range, variant, width, blocks, stem_stride, norm, zero_init_residual,
                 fc_dim, max_ped_speed, goal_scale, device, owner):
        super().__init__()
        if variant not in _DRLVO_VARIANTS:
            raise ValueError(f"{owner}: unknown variant {variant!r}; choose one of {sorted(_DRLVO_VARIANTS)}.")
        preset = _DRLVO_VARIANTS[variant]
        width = preset["width"] if width is None else width
        blocks = _positive_ints(preset["blocks"] if blocks is None else blocks, "blocks", owner)
        stem_stride = preset["stem_stride"] if stem_stride is None else stem_stride
        if len(blocks) != 3:
            raise ValueError(f"{owner}: blocks must give the bottleneck count of the 3 stages, got {list(blocks)}.")
        if not (isinstance(width, (int, float)) and width > 0 and round(16 * width) >= 1):
            raise ValueError(f"{owner}: width must be a channel multiplier >= 1/16, got {width!r}.")
        if stem_stride not in (1, 2):
            raise ValueError(f"{owner}: stem_stride must be 1 (original) or 2, got {stem_stride!r}.")
        if norm not in ("group", "none"):
            raise ValueError(f"{owner}: norm must be 'group' or 'none', got {norm!r}.")
        if isinstance(fc_dim, bool) or not isinstance(fc_dim, int) or fc_dim < 1:
            raise ValueError(f"{owner}: fc_dim must be a positive int, got {fc_dim!r}.")
        for name, value in (("max_range", max_range), ("max_ped_speed", max_ped_speed), ("goal_scale", goal_scale)):
            if not value > 0 or math.isinf(value):
                raise ValueError(f"{owner}: {name} must be finite and > 0, got {value}.")
        self.layout = robot_input_layout("drl_vo", n_stack)
        self.n_stack = int(n_stack)
        self.max_range, self.max_ped_speed, self.goal_scale = float(max_range), float(max_ped_speed), float(goal_scale)
        self.variant, self.width, self.blocks, self.stem_stride = variant, float(width), blocks, int(stem_stride)
        self._tiles = math.ceil(DRLVO_GRID / (2 * self.n_stack))
        base = max(1, round(64 * self.width))
        self.stem = nn.Conv2d(3, base, 3, stride=self.stem_stride, padding=1, bias=norm == "none", device=device)
        self.stem_norm = _norm(norm, base, device)
        stages, in_channels = [], base
        for index, (count, stride) in enumerate(zip(blocks, (1, 2, 2))):
            planes = base * 2**index
            layers = [_Bottleneck(in_channels, planes, stride, norm, device)]
            layers += [_Bottleneck(2 * planes, planes, 1, norm, device) for _ in range(count - 1)]
            stages.append(nn.Sequential(*layers))
            in_channels = 2 * planes
        self.stage1, self.stage2, self.stage3 = stages
        c1, c2, c3 = 2 * base, 4 * base, 8 * base
        # long skips of the reference network: stem → after stage 3, stage 1 → after stage 2
        self.skip_mid = nn.Sequential(nn.Conv2d(c1, c2, 1, stride=2, device=device), _norm(norm, c2, device))
        self.skip_long = nn.Sequential(nn.Conv2d(base, c3, 1, stride=4, device=device), _norm(norm, c3, device))
        self.fuse_mid = _fuse_branch(c2, norm, device)
        self.fuse_top = _fuse_branch(c3, norm, device)
        self.goal_fc = nn.Linear(c3 + 2, fc_dim, device=device)
        self.out_dim = fc_dim
        for module in self.modules():
            if isinstance(module, nn.Conv2d):
                nn.init.kaiming_normal_(module.weight, mode="fan_out", nonlinearity="relu")
                if module.bias is not None:
                    nn.init.zeros_(module.bias)
        nn.init.xavier_normal_(self.goal_fc.weight)
        nn.init.zeros_(self.goal_fc.bias)
        if zero_init_residual and norm != "none":
            # every bottleneck starts as the identity (as in the reference network)
            for module in self.modules():
                if isinstance(module, _Bottleneck):
                    nn.init.zeros_(module.norm3.weight)

    def image(self, flat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``[N, D]`` → the normalized ``[N, 3, 80, 80]`` image (scan, ped vx, ped vy) and ``[N, 2]`` sub-goal."""
        kinematic_map, scan_pooled, subgoal = _split(flat, self.layout)
        # the reference maps every input into [-1, 1]: scans over [0, range], speeds over ±2 m/s
        scan = scan_pooled * (2.0 / self.max_range) - 1.0
        scan = scan.repeat(1, self._tiles, 1)[:, :DRLVO_GRID].unsqueeze(1)
        image = torch.cat((scan, kinematic_map * (1.0 / self.max_ped_speed)), dim=1)
        return image, subgoal * (1.0 / self.goal_scale)

    def forward(self, flat: torch.Tensor) -> torch.Tensor:
        image, goal = self.image(flat)
        x = F.relu(self.stem_norm(self.stem(image)))
        x = F.max_pool2d(x, kernel_size=3, stride=1, padding=1)
        long_identity = self.skip_long(x)
        x = self.stage1(x)
        mid_identity = self.skip_mid(x)
        x = self.stage2(x)
        x = F.relu(self.fuse_mid(x) + mid_identity)
        x = self.stage3(x)
        x = F.relu(self.fuse_top(x) + long_identity)
        x = x.mean(dim=(-2, -1))
        return F.relu(self.goal_fc(torch.cat((x, goal), dim=-1)))


class DRLVOActor(_GaussianActor):
    """DRL-VO policy (Xie & Dames, T-RO 2023, the paper's [4]) on the flat ``"drl_vo"`` robot input.

    What follows the reference network (``drl_vo_nav``, ``custom_cnn_full.py`` + its SB3 policy
    ``net_arch=[dict(pi=[256], vf=[128])]``):

    * input image ``[scan, ped vx, ped vy]`` 3 × 80 × 80: the pooled history (min/mean rows,
      :func:`pool_scan_history`) tiled 4× down the rows (``ceil(80 / 2n)`` tiles, cropped to 80);
      all inputs mapped to about [−1, 1];
    * stem ``Conv 3×3 (64) → norm → ReLU → MaxPool 3×3 stride 1``; three stages of bottlenecks
      (expansion 2, stride on the 3×3) with 2, 1, 1 blocks and 64, 128, 256 planes (outputs 128,
      256, 512 channels at 80², 40², 20²);
    * two extra residual branches ``1×1 (C→C/2) → 3×3 → 1×1 (→C)``: after stage 2 added to a
      stride-2 1×1 projection of stage 1's output, after stage 3 added to a stride-4 1×1
      projection of the stem's output;
    * global average pool (512) ⊕ sub-goal (2) → FC 256 → ReLU; policy MLP 256 (Tanh) →
      ``Linear(2)``; Kaiming (fan-out) convolutions, Xavier FC.

    What differs: GroupNorm instead of BatchNorm (see ``norm``); separate actor and critic
    trunks (the SB3 policy shared one); bounded means ``(sigmoid v, tanh ω)`` with a free
    log-std like DMCA (the reference emits an unbounded mean in [−1, 1]-scaled units).

    Args:
        n_stack: scans in the pooled lidar history (DRL-VO: 10; ``2·n_stack`` ≤ 80 rows).
        max_range: scan range (m); pooled scans are mapped to ``2·s/max_range − 1`` ∈ [−1, 1].
        variant: ``"original"`` (width 1, blocks (2, 1, 1), stem stride 1: the reference trunk) or
            ``"narrow"`` (width 1/4, blocks (1, 1, 1), stem stride 2: for 2 CPU cores).
        width, blocks, stem_stride: override the variant's channel multiplier (stem 64·width
            channels; stages 2×, 4×, 8× that), bottlenecks per stage and stem stride.
        norm: ``"group"`` (GroupNorm with ≤ 8 channels per group) or ``"none"``. The reference
            uses BatchNorm; GroupNorm keeps every sample's output independent of its minibatch
            (PPO's ratio needs the same numbers at collection and update).
        zero_init_residual: zero the last norm scale of each bottleneck (reference behaviour):
            the block starts as the identity, and its inner convolutions get gradients after the
            first optimizer step.
        fc_dim: width of the FC after the sub-goal join (reference: 256).
        max_ped_speed: kinematic-map speeds are divided by it (m/s; reference: 2).
        goal_scale: the sub-goal is divided by it (m; 2 = :class:`RobotInputs`' ``subgoal_max``).
        chunk_rows: rows per chunk of a large batch; the output does not depend on it.
        device: parameter device.
        hidden: policy MLP widths after the FC (reference: (256,)).
        init_log_std: initial log standard deviation (see :class:`DMCAActor`).
        goal_steer: steering-prior gain on the sub-goal's bearing (see :class:`DMCAActor`; 0: none).
        init_speed: the untrained actor's normalized speed (see :class:`DMCAActor`; None: 0.5).

    Shapes:
        ``forward(inputs [..., input_dim])`` → ``(loc [..., 2], scale [..., 2])``,
        ``input_dim = 12,800 + 160·n_stack + 2`` (14,402 for 10 scans).

    Speed (forward + backward of the actor, batch 256, 1 CPU thread on this repository's 2-core
    machine shared with other jobs, median of 3 passes after a warm-up, default GroupNorm):

    =========  =================  ==============================  ===========================
    variant    multiply-adds      samples/s                       peak memory (process)
    =========  =================  ==============================  ===========================
    original   2.36 G / sample    3.7 (as 8 × 32: one pass of     3.6 GB at 32 rows; 25-30 GB
                                  256 does not fit in 23 GB)      extrapolated for 256
    narrow     32 M / sample      115 (one pass), 138 (8 × 32)    2.0 GB (one pass of 256)
    =========  =================  ==============================  ===========================

    (DMCA, same snippet with ``DMCAActor()``: ~3,300 samples/s.) Snippet::

        torch.set_num_threads(1)
        net = DRLVOActor(variant=variant)
        x = torch.rand(256, net.input_dim)
        for _ in range(4):  # the first pass is a warm-up
            start = time.perf_counter()
            for part in x.split(micro):  # micro = 256 (one pass) or 32
                loc, scale = net(part)
                (loc.sum() + scale.sum()).backward()
            print(256 / (time.perf_counter() - start), "samples/s")
    """

    def __init__(
        self,
        n_stack: int = 10,
        max_range: float = 6.0,
        variant: str = "original",
        width: float | None = None,
        blocks: Sequence[int] | None = None,
        stem_stride: int | None = None,
        norm: str = "group",
        zero_init_residual: bool = True,
        fc_dim: int = 256,
        max_ped_speed: float = 2.0,
        goal_scale: float = 2.0,
        hidden: Sequence[int] = (256,),
        init_log_std: float | Sequence[float] = -0.5,
        goal_steer: float = 0.0,
        init_speed: float | None = None,
        chunk_rows: int | str | None = "auto",
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        self.chunk_rows = resolve_chunk_rows(chunk_rows, "DRLVOActor")
        hidden = _positive_ints(hidden, "hidden", "DRLVOActor") if len(hidden) else ()
        self.tower = _DRLVOTower(n_stack, max_range, variant, width, blocks, stem_stride, norm, zero_init_residual,
                                 fc_dim, max_ped_speed, goal_scale, device, "DRLVOActor")
        self.layout = self.tower.layout
        self.input_dim = sum(math.prod(s) for s in self.layout.values())
        self._build_head(self.tower.out_dim, hidden, init_log_std, goal_steer, init_speed, device)


class DRLVOCritic(_ValueCritic):
    """DRL-VO value network: a trunk shaped like :class:`DRLVOActor`'s (own parameters) → MLP → ``Linear(1)``.

    Returns ``(value, zeros_like(value))`` like :class:`DMCACritic` (no auxiliary reward).

    Args:
        hidden: value MLP widths after the FC (reference: (128,), Tanh).
        chunk_rows: as in :class:`DRLVOActor`.
        device: parameter device.
        **trunk: the trunk's keyword arguments, as in :class:`DRLVOActor` (``n_stack``, ``max_range``,
            ``variant``, ``width``, ``blocks``, ``stem_stride``, ``norm``, ``zero_init_residual``,
            ``fc_dim``, ``max_ped_speed``, ``goal_scale``; same defaults).

    Shapes:
        ``forward(inputs [..., input_dim])`` → ``(value [..., 1], zeros [..., 1])``.
    """

    def __init__(self, hidden: Sequence[int] = (128,), chunk_rows: int | str | None = "auto",
                 device: torch.device | str | None = None, **trunk) -> None:
        super().__init__()
        options = _tower_options(trunk, _DRLVO_TRUNK_DEFAULTS, "DRLVOCritic")
        self.chunk_rows = resolve_chunk_rows(chunk_rows, "DRLVOCritic")
        hidden = _positive_ints(hidden, "hidden", "DRLVOCritic") if len(hidden) else ()
        self.tower = _DRLVOTower(**options, device=device, owner="DRLVOCritic")
        self.layout = self.tower.layout
        self.input_dim = sum(math.prod(s) for s in self.layout.values())
        self._build_head(self.tower.out_dim, hidden, device)


#: DRLVOActor's trunk arguments and defaults, in _DRLVOTower's order (the critic's trunk takes the same)
_DRLVO_TRUNK_DEFAULTS = _signature_defaults(
    DRLVOActor.__init__, ("n_stack", "max_range", "variant", "width", "blocks", "stem_stride", "norm",
                          "zero_init_residual", "fc_dim", "max_ped_speed", "goal_scale"))


# ---------------------------------------------------------------------------------- TorchRL actor
def make_robot_actor(actor_net: nn.Module, group: str = "robot") -> ProbabilisticActor:
    """A ProbabilisticActor around a robot actor net: ``(G, "feature")`` → ``(G, "action")``.

    The net writes ``(G, "loc")`` and ``(G, "scale")``; actions are drawn from an unbounded
    :class:`~torchrl.modules.IndependentNormal` around the bounded means (as DMCA did: the env
    clips them to its box, and the log-probability stays that of the unclipped sample). It also
    writes ``(G, "action_log_prob")``; under ``ExplorationType.DETERMINISTIC`` the action is
    ``loc``. Put a :class:`RobotInputs` before it (``TensorDictSequential(inputs, actor)``) to act
    from the env's observations.
    """
    head = TensorDictModule(actor_net, in_keys=[(group, "feature")], out_keys=[(group, "loc"), (group, "scale")])
    return ProbabilisticActor(
        head,
        in_keys={"loc": (group, "loc"), "scale": (group, "scale")},
        out_keys=[(group, "action")],
        distribution_class=IndependentNormal,
        return_log_prob=True,
        log_prob_key=(group, "action_log_prob"),
    )
