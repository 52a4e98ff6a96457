"""Run loggers: CSV (default), wandb (offline unless configured), TensorBoard and any TorchRL ``Logger``,
behind one ``log`` call.

``RunLogger`` writes one row per training iteration. The CSV file is the record a run directory
always has, with flat column names; wandb and TensorBoard (TorchRL's ``WandbLogger`` and
``TensorboardLogger``) and any other TorchRL logger are optional mirrors that get the names grouped
as BenchMARL and TorchRL's trainers log them (:func:`grouped_name`). On ``--resume`` the CSV keeps the rows up to
the checkpoint's iteration and drops later ones (they belong to the interrupted attempt), so a
resumed run's ``metrics.csv`` reads like an uninterrupted one.

Example:
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     logger = RunLogger(d, backends=["csv"])
    ...     logger.log(1, {"frames": 64, "success_rate": 0.5})
    ...     logger.close()
    ...     print(open(f"{d}/metrics.csv").read().splitlines()[0])
    iteration,frames,success_rate
"""
from __future__ import annotations

import csv
import math
import os
import warnings
import uuid
from pathlib import Path
from typing import Any, Mapping, Sequence

__all__ = ["LoggerError", "RunLogger", "CSVLogger", "TorchRLMirror", "grouped_name", "grouped_metrics", "BACKENDS"]

BACKENDS = ("csv", "wandb", "tensorboard")


class LoggerError(RuntimeError):
    """A selected logging backend cannot be used; the message says how to fix it."""


class CSVLogger:
    """One CSV row per ``log`` call; columns grow when a new metric appears.

    Args:
        path: the CSV file.
        resume_from_iteration: keep only rows with ``iteration <= this`` of an existing file and append
            after them; ``None`` starts a fresh file.
    """

    def __init__(self, path: str | os.PathLike, resume_from_iteration: int | None = None):
        self.path = Path(path)
        self.rows: list[dict[str, Any]] = []
        self.columns: list[str] = ["iteration"]
        if resume_from_iteration is not None and self.path.is_file():
            with self.path.open(newline="") as handle:
                reader = csv.DictReader(handle)
                self.columns = list(reader.fieldnames or ["iteration"])
                for line, row in enumerate(reader, start=2):
                    try:
                        iteration = int(row["iteration"])
                    except (TypeError, ValueError):  # a torn last line of a killed run, or an edited file
                        warnings.warn(f"{self.path}:{line}: unparsable metrics row {row.get('iteration')!r} "
                                      f"skipped on resume", stacklevel=2)
                        continue
                    if iteration <= resume_from_iteration:
                        self.rows.append(row)
        self._rewrite()

    def _rewrite(self) -> None:
        tmp = self.path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=self.columns)
            writer.writeheader()
            writer.writerows(self.rows)
        os.replace(tmp, self.path)

    def log(self, iteration: int, metrics: Mapping[str, float]) -> None:
        row = {"iteration": iteration, **{k: _format(v) for k, v in metrics.items()}}
        new_columns = [k for k in row if k not in self.columns]
        self.rows.append(row)
        if new_columns:
            # A metric that appears late (e.g. the first finished episode) needs a wider header.
            self.columns += new_columns
            self._rewrite()
            return
        with self.path.open("a", newline="") as handle:
            csv.DictWriter(handle, fieldnames=self.columns).writerow(row)

    def close(self) -> None:
        pass


def _format(value: Any) -> Any:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return value


#: metric names of a training iteration that are not ``train/<group>/...`` in the mirrors
_COUNTERS = ("frames", "agent_transitions")
_COLLECTION = ("success_rate", "collision_rate", "timeout_rate", "episodes_finished", "episode_return", "reward_aux")
_TIMERS = ("wall_time_s", "collect_agent_steps_per_s", "update_agent_steps_per_s", "agent_steps_per_s")


def grouped_name(name: str, group: str) -> str:
    """The name a mirror logs a flat ``metrics.csv`` column under (BenchMARL / TorchRL style).

    ``counters/<name>`` (frames, agent transitions), ``collection/<group>/<name>`` (the windowed
    episode outcomes of the learning group and its auxiliary reward), ``timers/<name>`` (wall-clock
    and throughput) and ``train/<group>/<name>`` for everything the update reports (losses, gradient
    norms, entropy, KL, λ, values, discriminator figures). A name holding a ``/`` is kept as given.

    Example:
        >>> grouped_name("success_rate", "humans"), grouped_name("loss_objective", "robot")
        ('collection/humans/success_rate', 'train/robot/loss_objective')
    """
    if "/" in name:
        return name
    if name in _COUNTERS:
        return f"counters/{name}"
    if name in _COLLECTION:
        return f"collection/{group}/{name}"
    if name in _TIMERS:
        return f"timers/{name}"
    return f"train/{group}/{name}"


def grouped_metrics(metrics: Mapping[str, Any], group: str) -> dict[str, float]:
    """``metrics`` renamed by :func:`grouped_name`, keeping finite numbers only (NaN means "not measured")."""
    return {grouped_name(key, group): float(value) for key, value in metrics.items()
            if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)}


class TorchRLMirror:
    """Mirror the rows onto a TorchRL :class:`~torchrl.record.loggers.Logger` (wandb, TensorBoard,
    MLflow, CSV …) under grouped names (:func:`grouped_metrics`), one ``log_metrics`` per iteration.

    Args:
        logger: a started TorchRL logger.
        group: the learning group (``"humans"`` or ``"robot"``) in the names.
    """

    def __init__(self, logger: Any, group: str):
        if not callable(getattr(logger, "log_metrics", None)):
            raise LoggerError(f"loggers: {type(logger).__name__} has no log_metrics(metrics, step); pass a "
                              f"torchrl.record.loggers.Logger (WandbLogger, TensorboardLogger, MLFlowLogger, CSVLogger).")
        self.logger, self.group = logger, group

    def log(self, iteration: int, metrics: Mapping[str, float]) -> None:
        self.logger.log_metrics(grouped_metrics(metrics, self.group), step=iteration)

    def close(self) -> None:
        close = getattr(self.logger, "close", None)
        if callable(close):
            close()


def _wandb_logger(out_dir: Path, project: str, mode: str, config: Mapping[str, Any] | None, resume: bool):
    """TorchRL's ``WandbLogger`` writing into ``out_dir/wandb`` (offline unless ``mode="online"``), resumable by id."""
    from torchrl.record.loggers.wandb import WandbLogger, _has_wandb

    if not _has_wandb:
        raise LoggerError(
            "logging.backends: 'wandb' needs the wandb package. Fix: pip install wandb, or remove 'wandb' "
            "from logging.backends."
        )
    id_file = out_dir / "wandb_run_id"
    run_id = id_file.read_text().strip() if resume and id_file.is_file() else uuid.uuid4().hex[:8]
    id_file.write_text(run_id)
    # mode goes to wandb.init; TorchRL's own `offline=True` would set WANDB_MODE for the whole process
    return WandbLogger(exp_name=out_dir.name, save_dir=str(out_dir), id=run_id, project=project, mode=mode,
                       config=dict(config or {}), log_env_packages=False)


def _tensorboard_logger(out_dir: Path):
    """TorchRL's ``TensorboardLogger`` writing event files into ``out_dir/tensorboard``."""
    from torchrl.record.loggers.tensorboard import TensorboardLogger, _has_tb

    if not _has_tb:
        raise LoggerError(
            "logging.backends: 'tensorboard' needs the tensorboard package, which is not installed. "
            "Fix: pip install tensorboard, or remove 'tensorboard' from logging.backends "
            "(e.g. logging.backends=[csv])."
        )
    return TensorboardLogger(exp_name="tensorboard", log_dir=str(out_dir))


class RunLogger:
    """Fan one metrics dict out to the selected backends.

    ``metrics.csv`` keeps the flat names (one column per metric, what ``--resume``,
    ``docs/gen_training_curves.py`` and ``benchmarks/robot_training_curve.py`` read); the mirrors —
    wandb and TensorBoard through TorchRL's loggers, and any TorchRL ``Logger`` passed in
    ``loggers`` — get grouped names (:func:`grouped_name`: ``collection/<group>/success_rate``,
    ``train/<group>/loss_objective``, ``timers/...``, ``counters/...``).

    Args:
        out_dir: the run directory (``metrics.csv``, ``wandb/``, ``tensorboard/`` go there).
        backends: any of ``"csv"``, ``"wandb"``, ``"tensorboard"``.
        wandb_project: wandb project name.
        wandb_mode: ``"offline"`` (default: nothing leaves the machine), ``"online"`` or ``"disabled"``.
        config: the resolved recipe, stored with the wandb run; its ``run.learner`` names the group.
        resume_from_iteration: on resume, the checkpoint's iteration (later CSV rows are dropped).
        loggers: more TorchRL loggers (``torchrl.record.loggers.MLFlowLogger(...)`` …) to mirror onto.
        group: the learning group in the grouped names (default: ``config["run"]["learner"]``, else
            ``"humans"``).

    Raises:
        LoggerError: an unknown backend, a backend whose package is missing, or a logger without
            ``log_metrics``.

    Example:
        >>> import tempfile
        >>> from torchrl.record.loggers import CSVLogger as TorchRLCSV
        >>> with tempfile.TemporaryDirectory() as d:
        ...     extra = TorchRLCSV(exp_name="mirror", log_dir=d)
        ...     logger = RunLogger(d, loggers=[extra], group="robot")
        ...     logger.log(1, {"frames": 64, "success_rate": 0.5})
        ...     logger.close()
    """

    def __init__(
        self,
        out_dir: str | os.PathLike,
        backends: Sequence[str] = ("csv",),
        wandb_project: str = "torchrl_crowd",
        wandb_mode: str = "offline",
        config: Mapping[str, Any] | None = None,
        resume_from_iteration: int | None = None,
        loggers: Sequence[Any] = (),
        group: str | None = None,
    ):
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        unknown = [b for b in backends if b not in BACKENDS]
        if unknown:
            raise LoggerError(f"logging.backends: unknown backend(s) {unknown}. Fix: choose from {list(BACKENDS)}.")
        if group is None:
            group = ((config or {}).get("run") or {}).get("learner", "humans")
        self.group = group
        self._loggers: list[Any] = []
        if "csv" in backends:
            self._loggers.append(CSVLogger(out / "metrics.csv", resume_from_iteration))
        if "tensorboard" in backends:
            self._loggers.append(TorchRLMirror(_tensorboard_logger(out), group))
        if "wandb" in backends:
            wandb = _wandb_logger(out, wandb_project, wandb_mode, config, resume=resume_from_iteration is not None)
            self._loggers.append(TorchRLMirror(wandb, group))
        self._loggers += [TorchRLMirror(logger, group) for logger in loggers]

    def log(self, iteration: int, metrics: Mapping[str, float]) -> None:
        """Record ``metrics`` (floats/ints) for training iteration ``iteration``."""
        for logger in self._loggers:
            logger.log(iteration, metrics)

    def close(self) -> None:
        """Flush and close every backend."""
        for logger in self._loggers:
            logger.close()
