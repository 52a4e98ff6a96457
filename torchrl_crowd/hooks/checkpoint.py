"""Checkpointing for exact resume: module/optimizer/controller states plus every random-number state.

A checkpoint is one ``torch.save`` file holding a dict. :class:`Checkpointer` adds the global RNG
states (torch CPU and CUDA, Python ``random``, NumPy) so that resuming from iteration ``k``
replays iteration ``k + 1`` bit for bit; the caller adds what only it knows (env generator,
collector state, networks, optimizers, PI-Lagrangian, iteration counters).

Files: ``DIR/iter_000010.pt`` (the last ``keep`` are kept) and ``DIR/last.pt`` (always the newest).
Writes go to a temporary file first and are renamed, so an interrupted save never leaves a
truncated ``last.pt``. :meth:`Checkpointer.load_latest` resumes from the newest checkpoint that
loads: a damaged ``last.pt`` falls back to the newest readable ``iter_*.pt`` (with a warning naming
the file), and an ``iter_N.pt`` written just before a crash that left ``last.pt`` older is used.

Example:
    >>> import tempfile, torch
    >>> with tempfile.TemporaryDirectory() as d:
    ...     ckpt = Checkpointer(d, keep=2)
    ...     path = ckpt.save({"weights": torch.ones(2)}, iteration=1)
    ...     state = ckpt.load(path)
    ...     print(state["iteration"], state["weights"].tolist())
    1 [1.0, 1.0]
"""
from __future__ import annotations

import os
import random
import re
import warnings
from pathlib import Path
from typing import Any, Callable

import torch

__all__ = ["Checkpointer", "CheckpointError", "capture_rng_state", "restore_rng_state"]

_ITER_FILE = re.compile(r"iter_(\d+)\.pt$")


class CheckpointError(RuntimeError):
    """A checkpoint is missing or unreadable; the message names the file and the fix."""


def capture_rng_state() -> dict[str, Any]:
    """The global random states: torch (CPU, every CUDA device), Python ``random`` and NumPy."""
    state: dict[str, Any] = {"torch": torch.get_rng_state(), "python": random.getstate()}
    if torch.cuda.is_available():
        state["torch_cuda"] = torch.cuda.get_rng_state_all()
    try:
        import numpy as np

        state["numpy"] = np.random.get_state()
    except ImportError:  # pragma: no cover - numpy is a dependency
        pass
    return state


def restore_rng_state(state: dict[str, Any]) -> None:
    """Inverse of :func:`capture_rng_state`."""
    torch.set_rng_state(state["torch"])
    random.setstate(state["python"])
    if "torch_cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["torch_cuda"])
    if "numpy" in state:
        import numpy as np

        np.random.set_state(state["numpy"])


def _durable_replace(tmp: Path, target: Path) -> None:
    """``os.replace`` with the data and the directory entry flushed to disk (a power cut keeps either file whole)."""
    with open(tmp, "rb") as handle:
        os.fsync(handle.fileno())
    os.replace(tmp, target)
    try:
        directory = os.open(target.parent, os.O_RDONLY)
    except OSError:  # platforms without directory descriptors
        return
    try:
        os.fsync(directory)
    except OSError:
        pass
    finally:
        os.close(directory)


class Checkpointer:
    """Save and find checkpoints in one directory.

    Args:
        directory: where checkpoints go (created).
        every: :meth:`due` is true every this many iterations.
        keep: numbered checkpoints kept (older ones are deleted); ``last.pt`` is always kept.
    """

    def __init__(self, directory: str | os.PathLike, every: int = 10, keep: int = 3):
        if every < 1 or keep < 1:
            raise ValueError(f"Checkpointer: every={every} and keep={keep} must be >= 1.")
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.every = every
        self.keep = keep

    @property
    def last_path(self) -> Path:
        """``DIR/last.pt``."""
        return self.directory / "last.pt"

    def due(self, iteration: int) -> bool:
        """Whether iteration ``iteration`` (1-based) should be checkpointed."""
        return iteration % self.every == 0

    def save(self, state: dict[str, Any], iteration: int) -> Path:
        """Write ``state`` plus the RNG states and ``iteration``; return the ``last.pt`` path.

        Args:
            state: picklable dict (tensors, state_dicts, numbers).
            iteration: the number of completed iterations.
        """
        numbered = self._write(state, iteration, self.directory / f"iter_{iteration:06d}.pt")
        tmp_last = self.directory / f".tmp_last_{os.getpid()}.pt"
        try:
            # A copy rather than a link: a run directory copied elsewhere stays complete.
            with open(numbered, "rb") as src, open(tmp_last, "wb") as dst:
                dst.write(src.read())
            _durable_replace(tmp_last, self.last_path)
        finally:  # a failed copy (a full disk) leaves no partial file behind
            tmp_last.unlink(missing_ok=True)
        for old in self.numbered()[:-self.keep]:
            old.unlink()
        return self.last_path

    def save_named(self, state: dict[str, Any], iteration: int, name: str) -> Path:
        """Write ``state`` (plus RNG states and ``iteration``) as ``DIR/name``, outside the rotation.

        Used for ``best.pt``; the file is replaced atomically, so a crash never leaves half of it.
        """
        if not name.endswith(".pt") or "/" in name or _ITER_FILE.search(name) or name == self.last_path.name:
            raise ValueError(f"Checkpointer.save_named: {name!r} must be a plain '*.pt' name other than "
                             f"'last.pt' and 'iter_*.pt'.")
        return self._write(state, iteration, self.directory / name)

    @staticmethod
    def _write(state: dict[str, Any], iteration: int, target: Path) -> Path:
        """``state`` plus ``iteration`` and the RNG states, written atomically to ``target``."""
        payload = dict(state)
        payload["iteration"] = iteration
        payload["rng"] = capture_rng_state()
        tmp = target.with_name(f".tmp_{target.name}_{os.getpid()}")
        try:
            torch.save(payload, tmp)
            _durable_replace(tmp, target)
        finally:  # after a failed write (a full disk) no partial file is left to fill it further
            tmp.unlink(missing_ok=True)
        return target

    def remove_orphans(self) -> list[Path]:
        """Delete the temporary files a killed writer left behind (``.tmp_*``); returns what was removed.

        Call it only while holding the run directory (``train`` does, under its ``RunLock``).
        """
        orphans = sorted(self.directory.glob(".tmp_*"))
        for path in orphans:
            path.unlink(missing_ok=True)
        return orphans

    def load_latest(self, map_location: str | torch.device = "cpu",
                    warn: Callable[[str], None] | None = None) -> tuple[Path, dict]:
        """The newest checkpoint of the directory that loads, as ``(path, state)``.

        Candidates are ``last.pt`` and every ``iter_*.pt``, newest iteration first: a numbered file
        newer than ``last.pt`` (a crash between writing it and copying it to ``last.pt``) wins, and
        an unreadable file is skipped with a warning naming it and why.

        Args:
            map_location: device the tensors are loaded to.
            warn: where the warnings go (default :func:`warnings.warn`, ``RuntimeWarning``).

        Raises:
            CheckpointError: no checkpoint in the directory, or none of them loads (the message
                lists every file tried and why it failed).
        """
        warn = warn or (lambda message: warnings.warn(message, RuntimeWarning, stacklevel=3))
        failures: list[str] = []
        last = None
        if self.last_path.is_file():
            try:
                last = self.load(self.last_path, map_location=map_location)
            except CheckpointError as err:
                failures.append(str(err))
                warn(f"{err} Falling back to the newest readable iter_*.pt in {self.directory}.")
        numbered = self.numbered()
        for path in reversed(numbered):
            number = int(_ITER_FILE.search(path.name).group(1))
            if last is not None and number <= last["iteration"]:
                break  # last.pt is at least as new
            try:
                state = self.load(path, map_location=map_location)
            except CheckpointError as err:
                failures.append(str(err))
                warn(f"{err} Trying an older checkpoint.")
                continue
            if last is not None:
                warn(f"{path} (iteration {state['iteration']}) is newer than {self.last_path} (iteration "
                     f"{last['iteration']}): resuming from it.")
            return path, state
        if last is not None:
            return self.last_path, last
        if not failures:
            raise CheckpointError(f"{self.directory}: no checkpoint (no last.pt, no iter_*.pt).")
        raise CheckpointError(f"{self.directory}: no checkpoint loads: " + " | ".join(failures)
                              + " Fix: start a new run with --out NEW_DIR.")

    def numbered(self) -> list[Path]:
        """Numbered checkpoints, oldest first."""
        found = [(int(m.group(1)), p) for p in self.directory.glob("iter_*.pt") if (m := _ITER_FILE.search(p.name))]
        return [p for _, p in sorted(found)]

    @staticmethod
    def load(path: str | os.PathLike, map_location: str | torch.device = "cpu", restore_rng: bool = False) -> dict:
        """Read a checkpoint.

        Args:
            path: a checkpoint file.
            map_location: device the tensors are loaded to.
            restore_rng: also restore the global RNG states stored in it (for exact resume).

        Raises:
            CheckpointError: the file is missing or not a checkpoint.
        """
        path = Path(path)
        if not path.is_file():
            raise CheckpointError(f"checkpoint {str(path)!r}: no such file. Fix: give the path of a .pt file "
                                  f"written by `torchrl-crowd train` (RUN_DIR/checkpoints/last.pt).")
        try:
            state = torch.load(path, map_location=map_location, weights_only=False)
        except Exception as err:  # torch raises several types for corrupt files
            raise CheckpointError(f"checkpoint {str(path)!r}: unreadable ({err}). Fix: use another checkpoint.") from None
        if not isinstance(state, dict) or "iteration" not in state:
            raise CheckpointError(f"checkpoint {str(path)!r}: not a torchrl_crowd checkpoint (no 'iteration').")
        if restore_rng:
            restore_rng_state(state["rng"])
        return state
