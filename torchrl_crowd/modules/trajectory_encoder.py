"""The paper's f_β: per-step scan + internal-state embedding followed by a GRU (trajectory feature s_t)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.data import Composite, Unbounded
from torchrl.modules.tensordict_module.rnn import recurrent_mode

from torchrl_crowd.modules.row_chunks import map_row_chunks
from torchrl_crowd.modules.scan_encoder import ScanEncoder

__all__ = ["TrajectoryEncoder", "gru_with_resets"]


class TrajectoryEncoder(TensorDictModuleBase):
    """f_β(τ_t): ``ScanEncoder(scan) ⊕ state → FC → ReLU → GRU`` for every agent of a group.

    The agent dim is folded into the batch, so one CNN call and one GRU call serve all agents of
    all environments. TorchRL's recurrent conventions hold: the hidden state lives in the
    TensorDict at ``(group, "rnn_hidden")`` ``[..., n, 1, hidden_size]`` and is written to
    ``("next", group, "rnn_hidden")``; a root ``"is_init"`` (from :class:`torchrl.envs.InitTracker`)
    resets it; :func:`make_tensordict_primer` registers it in the env specs; and under
    ``torchrl.modules.set_recurrent_mode(True)`` the module runs over the time dim (the last root
    batch dim) in one GRU call, restarting the state wherever ``is_init`` is set. Sequence mode and
    step-by-step mode give the same features.

    Args:
        scan_encoder: the CNN for the scans.
        state_dim: size of the internal state ``(group, "observation", "state")``.
        hidden_size: GRU size = size of the trajectory feature.
        group: agent group whose entries are read and written.
        embed_dim: size of the per-step embedding fed to the GRU (default ``hidden_size``).
        scan_key: leaf under ``(group, "observation")`` holding the scans; default ``"scan"``
            when ``scan_encoder.n_stack == 1`` and ``"scan_stack"`` (from ``ScanStack``) otherwise.
        n_agents: agents in the group, if known: lets :meth:`make_tensordict_primer` (and
            TorchRL's collectors, which call it without arguments) build the primer.
        device: parameter device.

    Keys:
        reads ``(G, "observation", scan_key)``, ``(G, "observation", "state")``, ``"is_init"``
        (root ``[..., 1]``, or ``(G, "is_init")``) and ``(G, "rnn_hidden")`` (zeros when absent);
        writes ``(G, "feature")`` ``[..., n, hidden_size]`` and ``("next", G, "rnn_hidden")``.

    Examples:
        >>> enc = TrajectoryEncoder(ScanEncoder(n_rays=720), group="humans")
        >>> td = TensorDict({"humans": {"observation": {"scan": torch.rand(2, 5, 720),
        ...     "state": torch.zeros(2, 5, 6)}}, "is_init": torch.ones(2, 1, dtype=torch.bool)}, [2])
        >>> enc(td)["humans", "feature"].shape
        torch.Size([2, 5, 128])
    """

    recurrent = True

    def __init__(
        self,
        scan_encoder: ScanEncoder,
        state_dim: int = 6,
        hidden_size: int = 128,
        group: str = "humans",
        embed_dim: int | None = None,
        scan_key: str | None = None,
        n_agents: int | None = None,
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        self.n_agents = n_agents
        if state_dim < 0 or hidden_size < 1:
            raise ValueError(f"TrajectoryEncoder: state_dim ({state_dim}) must be >= 0, hidden_size ({hidden_size}) >= 1.")
        self.scan_encoder = scan_encoder
        self.group = group
        self.state_dim = int(state_dim)
        self.hidden_size = int(hidden_size)
        embed_dim = self.hidden_size if embed_dim is None else int(embed_dim)
        if scan_key is None:
            scan_key = "scan" if scan_encoder.n_stack == 1 else "scan_stack"
        self.scan_key = (group, "observation", scan_key)
        #: where a training loop puts scans already min-pooled by ``scan_encoder.pool`` (read instead of
        #: ``scan_key`` when present: pooled input is named, never guessed from the scan's width)
        self.pooled_scan_key = (group, "observation", f"{scan_key}_pooled")
        self.state_key = (group, "observation", "state")
        self.hidden_key = (group, "rnn_hidden")
        self.feature_key = (group, "feature")
        self.in_keys = [self.scan_key, self.state_key, "is_init", self.hidden_key]
        self.out_keys = [self.feature_key, ("next", *self.hidden_key)]
        self.embed = nn.Linear(scan_encoder.out_dim + self.state_dim, embed_dim, device=device)
        self.gru = nn.GRU(embed_dim, self.hidden_size, batch_first=True, device=device)

    # ------------------------------------------------------------------ helpers
    def embed_step(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Per-step input of the GRU, ``[..., n, embed_dim]`` (no recurrence)."""
        scan = tensordict.get(self.pooled_scan_key, None)
        pooled = scan is not None
        if not pooled:
            scan = tensordict.get(self.scan_key, None)
        state = tensordict.get(self.state_key, None)
        if scan is None or (state is None and self.state_dim):
            raise KeyError(
                f"TrajectoryEncoder: missing {self.scan_key if scan is None else self.state_key} in the "
                f"TensorDict (group {self.group!r}); for stacked scans add ScanStack to the env."
            )
        if self.state_dim and state.shape[-1] != self.state_dim:
            raise ValueError(f"TrajectoryEncoder: state has {state.shape[-1]} entries, expected {self.state_dim}.")
        lead = self.scan_encoder.leading_shape(scan, pooled)
        if self.state_dim and state.shape[:-1] != lead:
            raise ValueError(
                f"TrajectoryEncoder: scan {tuple(scan.shape)} and state {tuple(state.shape)} disagree on the "
                f"leading (batch, agent) dims {tuple(lead)} vs {tuple(state.shape[:-1])}."
            )
        # every step is independent before the GRU: run scan CNN + embedding in cache-sized chunks
        rows = [scan.reshape(lead.numel(), *scan.shape[len(lead):])]
        if self.state_dim:
            rows.append(state.reshape(lead.numel(), self.state_dim))
        embed = self._embed_pooled_rows if pooled else self._embed_rows
        x = map_row_chunks(embed, self.scan_encoder.chunk_rows, *rows)
        return x.reshape(*lead, x.shape[-1])

    def _embed_pooled_rows(self, scan: torch.Tensor, state: torch.Tensor | None = None) -> torch.Tensor:
        return self._embed_rows(scan, state, pooled=True)

    def _embed_rows(self, scan: torch.Tensor, state: torch.Tensor | None = None, pooled: bool = False) -> torch.Tensor:
        parts = [self.scan_encoder(scan, pooled=pooled)]
        if state is not None:
            parts.append(state)
        return F.relu(self.embed(torch.cat(parts, dim=-1)))

    def _is_init(self, tensordict: TensorDictBase, agent_batch: torch.Size) -> torch.Tensor:
        """``is_init`` broadcast to the group's batch ``[..., n]``."""
        is_init = tensordict.get("is_init", None)
        if is_init is None:
            is_init = tensordict.get((self.group, "is_init"), None)
            if is_init is None:
                raise KeyError(
                    "TrajectoryEncoder needs 'is_init' to reset its recurrent state: append "
                    "torchrl.envs.InitTracker() to the env."
                )
            return is_init.to(torch.bool).reshape(agent_batch)
        # root [..., 1] → [..., n]
        return is_init.to(torch.bool).expand(*agent_batch)

    def make_tensordict_primer(self, n_agents: int | None = None, reset_key="_reset"):
        """A :class:`torchrl.envs.TensorDictPrimer` declaring ``(G, "rnn_hidden")`` ``[n_agents, 1, H]``.

        Args:
            n_agents: number of agents in the group (the env's group batch size); defaults to the
                ``n_agents`` given at construction.
            reset_key: the env's reset flag that zeroes the state (envs with group-level reset
                keys, like CrowdEnv, have several; the root one marks an episode restart).
        """
        from torchrl.envs import TensorDictPrimer

        n_agents = self.n_agents if n_agents is None else n_agents
        if n_agents is None or n_agents < 1:
            raise ValueError(
                f"make_tensordict_primer: n_agents must be >= 1, got {n_agents}; pass it here or to the constructor."
            )
        # the group level must carry the agent dim, or the state spec gets a [B]-shaped group
        group_spec = Composite(
            {self.hidden_key[-1]: Unbounded(shape=(n_agents, 1, self.hidden_size))}, shape=(n_agents,)
        )
        return TensorDictPrimer(
            Composite({self.group: group_spec}),
            expand_specs=True,
            reset_key=reset_key,
        )

    def multiply_adds(self) -> int:
        """Multiply-adds of one forward step for one agent."""
        gru = 3 * self.hidden_size * (self.gru.input_size + self.hidden_size)
        return self.scan_encoder.multiply_adds() + self.embed.in_features * self.embed.out_features + gru

    # ------------------------------------------------------------------ forward
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        agent_batch = tensordict.get(self.group).batch_size
        x = self.embed_step(tensordict)
        is_init = self._is_init(tensordict, agent_batch)
        hidden = tensordict.get(self.hidden_key, None)
        if recurrent_mode():
            feature = self._sequence(x, is_init, hidden, agent_batch)
        else:
            feature = self._step(x, is_init, hidden, agent_batch)
        tensordict.set(self.feature_key, feature)
        tensordict.set(("next", *self.hidden_key), feature.unsqueeze(-2))
        return tensordict

    def _step(self, x, is_init, hidden, agent_batch) -> torch.Tensor:
        n_rows = agent_batch.numel()
        if hidden is None:
            h = x.new_zeros(n_rows, self.hidden_size)
        else:
            h = hidden.reshape(n_rows, self.hidden_size)
            h = torch.where(is_init.reshape(n_rows, 1), 0.0, h)
        out, _ = self.gru(x.reshape(n_rows, 1, -1), h.unsqueeze(0).contiguous())
        return out.reshape(*agent_batch, self.hidden_size)

    def _sequence(self, x, is_init, hidden, agent_batch) -> torch.Tensor:
        # group batch [*B, T, n]: time is the last root dim, the agent dim follows it
        if len(agent_batch) < 2:
            raise ValueError(
                "TrajectoryEncoder in recurrent mode needs a root batch with a time dim ([..., T]); "
                f"got group batch {tuple(agent_batch)}."
            )
        *lead, steps, n = agent_batch
        rows = n
        for size in lead:
            rows *= size
        seq = x.movedim(-2, -3).reshape(rows, steps, -1)  # [*B, n, T, E] → [rows, T, E]
        resets = is_init.movedim(-1, -2).reshape(rows, steps)
        if hidden is None:
            h0 = x.new_zeros(rows, self.hidden_size)
        else:
            h0 = hidden.select(-4, 0).reshape(rows, self.hidden_size)  # state entering t = 0
        out = gru_with_resets(self.gru, seq, resets, h0)
        return out.reshape(*lead, n, steps, self.hidden_size).movedim(-2, -3)


def gru_with_resets(gru: nn.GRU, inputs: torch.Tensor, resets: torch.Tensor, h0: torch.Tensor) -> torch.Tensor:
    """Run a one-layer batch-first GRU over sequences whose state restarts at ``resets``.

    The time axis is cut at every step where *some* row restarts; each piece runs in one GRU
    call over all rows, and between pieces the state of the restarting rows is zeroed (the
    scheme of HARL's recurrent layer). The number of calls is the number of distinct reset
    times + 1 — a loop over reset times, never over rows or steps — and there is no padding.

    Args:
        gru: ``nn.GRU(batch_first=True, num_layers=1)``.
        inputs: ``[rows, T, E]``.
        resets: bool ``[rows, T]``, true where the state restarts before the step.
        h0: ``[rows, H]`` state entering ``t = 0`` (ignored for rows with ``resets[:, 0]``).

    Returns:
        ``[rows, T, H]``: the state after each step (= the GRU output).
    """
    if gru.num_layers != 1 or not gru.batch_first or gru.bidirectional:
        raise ValueError("gru_with_resets supports one-layer, unidirectional, batch_first GRUs only.")
    steps = inputs.shape[1]
    hidden = torch.where(resets[:, :1], 0.0, h0)
    cuts = (resets[:, 1:].any(0).nonzero().squeeze(-1) + 1).tolist()
    bounds = [0, *cuts, steps]
    pieces = []
    for start, end in zip(bounds[:-1], bounds[1:]):
        if start > 0:
            hidden = torch.where(resets[:, start : start + 1], 0.0, hidden)
        out, last = gru(inputs[:, start:end], hidden.unsqueeze(0).contiguous())
        hidden = last[0]
        pieces.append(out)
    return pieces[0] if len(pieces) == 1 else torch.cat(pieces, dim=1)
