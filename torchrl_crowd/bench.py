"""The speed benchmarks in ``benchmarks/``: their names, where they are and the malloc settings they run with.

``torchrl-crowd bench [env|crowds|train|profile|soak] [ARGS ...]`` (:mod:`torchrl_crowd._cli.bench`) runs
one of them in a fresh interpreter.
"""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ["BENCHMARKS", "MALLOC_ENV", "benchmarks_dir"]

#: benchmark name -> script in benchmarks/
BENCHMARKS = {"env": "bench_env.py", "crowds": "bench_crowds.py", "train": "bench_train.py",
              "profile": "profile_train.py", "soak": "soak.py"}

#: malloc settings every benchmark runs with (see docs/benchmarks.md)
MALLOC_ENV = {"MALLOC_MMAP_THRESHOLD_": "33554432", "MALLOC_TRIM_THRESHOLD_": "17179869184"}


def benchmarks_dir() -> Path:
    """The ``benchmarks/`` folder of the source tree (or ``$TORCHRL_CROWD_BENCHMARKS``)."""
    override = os.environ.get("TORCHRL_CROWD_BENCHMARKS")
    return Path(override) if override else Path(__file__).resolve().parent.parent / "benchmarks"


def __getattr__(name: str):
    # the command is torchrl_crowd._cli.bench; `torchrl_crowd.bench.main` still imports
    if name == "main":
        from torchrl_crowd._cli.bench import main

        return main
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
