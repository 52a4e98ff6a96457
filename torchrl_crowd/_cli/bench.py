"""``torchrl-crowd bench [env|crowds|train|profile] [ARGS ...]``: run one benchmark script of ``benchmarks/``.

Each benchmark is a script (``benchmarks/bench_<name>.py``) run in a fresh interpreter, so its
timings see no state of this process, with glibc's malloc tuned as the benchmarks assume (large
per-step temporaries reuse heap pages instead of fresh page-faulted mappings; an explicit setting
in the environment wins). Arguments after the benchmark name go to the script.
"""
from __future__ import annotations

import os
import subprocess
import sys

from torchrl_crowd.bench import BENCHMARKS, MALLOC_ENV, benchmarks_dir


def _usage() -> str:
    return ("usage: torchrl-crowd bench [" + "|".join(BENCHMARKS) + "] [ARGS ...]   (default: env; ARGS go to the "
            "script, e.g. --help)")


def main(argv: list[str] | None = None) -> int:
    """Runs one benchmark script and returns its exit status (2 for an unknown or missing benchmark)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    name = argv.pop(0) if argv and not argv[0].startswith("-") else "env"
    if name not in BENCHMARKS:
        print(f"torchrl-crowd bench: unknown benchmark {name!r}; choose one of {sorted(BENCHMARKS)}", file=sys.stderr)
        return 2
    script = benchmarks_dir() / BENCHMARKS[name]
    if not script.is_file():
        print(
            f"torchrl-crowd bench: {script} not found; the benchmarks ship with the source tree "
            "(run from a checkout, or set TORCHRL_CROWD_BENCHMARKS to its benchmarks/ folder)",
            file=sys.stderr,
        )
        return 2
    env = {**MALLOC_ENV, **os.environ}
    print(f"running {script} {' '.join(argv)}".rstrip(), flush=True)
    # cwd is the script's folder's parent so relative outputs land in the checkout; the script
    # is run by path, never imported (torchrl ships a top-level `benchmarks` package)
    return subprocess.run([sys.executable, str(script), *argv], env=env, cwd=script.parent.parent).returncode
