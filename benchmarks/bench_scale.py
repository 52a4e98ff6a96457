"""Scaling of training across worker processes: agent-transitions/s of collection and of the whole iteration.

Trains the same recipe, one configuration after the other in one run on the same machine state, with

* ``collector.kind=rollout`` (the in-process loop, "1 worker": the learner's process steps the envs),
* ``collector.kind=multi_sync`` with 1 and 2 worker processes (TorchRL's ``MultiSyncCollector``),
* ``collector.kind=ray`` with 1 and 2 Ray actors on a local cluster (TorchRL's ``RayCollector``; skipped
  with a note when Ray is not installed),
* with ``--overlap``, also each worker configuration with ``collector.overlap=true`` (the workers collect the
  next batch during the update; its collection column is then the learner's wait for the batch),

and reads the per-iteration timings the training loop writes to ``metrics.csv``
(``collect_agent_steps_per_s``, ``update_agent_steps_per_s``, ``agent_steps_per_s``). The first
``--warmup`` iterations are dropped (compilation, first allocations); worker start-up is not counted
(it happens before the first iteration). The median over the remaining iterations is reported.

Default workload: the DMCA robot among SFM-C humans (``recipes/robot/dmca_sfm_c.yaml``): every env
step moves a rule-based crowd and casts the robot's scans. As shipped, its iteration is dominated by
the PPO update (720-ray network, 4 epochs x 4 minibatches); ``optim.ppo_epochs=1
optim.num_minibatches=1`` gives collection a larger share. ``--rounds N`` runs every configuration N
times, round-robin, and pools the iterations, so a drifting machine load hits every configuration
alike. Run it as a script, never import it (torchrl installs a top-level package named
``benchmarks``):

    python benchmarks/bench_scale.py                                   # dmca_sfm_c, 1 and 2 workers
    python benchmarks/bench_scale.py --recipe recipes/crowd/proposed_3c.yaml env.n_humans=10 lagrangian.v_star=5
    python benchmarks/bench_scale.py --workers 1 2 4 --kinds multi_sync ray --out runs/bench/scale
    python benchmarks/bench_scale.py --recipe recipes/crowd/proposed_3c.yaml --kinds rollout multi_sync --workers 1 --overlap
"""
from __future__ import annotations

import argparse
import csv
import json
import statistics
import tempfile
from pathlib import Path

KINDS = ("rollout", "multi_sync", "ray")
COLUMNS = ("collect_agent_steps_per_s", "update_agent_steps_per_s", "agent_steps_per_s")


def run_config(recipe_path: str, overrides: list[str], kind: str, workers: int, iterations: int, warmup: int,
               out: Path, overlap: bool = False) -> list[dict]:
    """Train ``warmup + iterations`` iterations of one configuration; its timed ``metrics.csv`` rows."""
    from torchrl_crowd.recipes import load_recipe
    from torchrl_crowd.train import train

    settings = [f"collector.kind={kind}", f"collector.num_workers={workers}", f"collector.overlap={overlap}",
                "run.target_success=null",
                f"run.max_iterations={warmup + iterations}", "logging.progress_bar=false",
                "checkpoint.best_min_success=null", f"checkpoint.every={warmup + iterations}"]
    recipe = load_recipe(recipe_path, [*overrides, *settings])
    run_dir = Path(tempfile.mkdtemp(prefix=f"{label(kind, overlap)}-{workers}-", dir=out))
    train(recipe, run_dir, echo=lambda *_: None)
    with open(run_dir / "metrics.csv", newline="") as handle:
        return list(csv.DictReader(handle))[warmup:]


def label(kind: str, overlap: bool) -> str:
    """The configuration's name in the tables: the collector kind, ``+overlap`` with ``collector.overlap``."""
    return kind + ("+overlap" if overlap else "")


def summarize(kind: str, workers: int, rows: list[dict]) -> dict:
    """Medians of the timed iterations of one configuration (all rounds pooled)."""
    result = {"kind": kind, "workers": workers, "iterations": len(rows),
              "agent_transitions_per_iteration": int(float(rows[0]["agent_transitions"]) / float(rows[0]["iteration"]))}
    for column in COLUMNS:
        result[column] = statistics.median(float(r[column]) for r in rows)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("overrides", nargs="*", help="recipe overrides key=value")
    parser.add_argument("--recipe", default="recipes/robot/dmca_sfm_c.yaml")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker counts of multi_sync / ray")
    parser.add_argument("--kinds", nargs="+", default=list(KINDS), choices=KINDS)
    parser.add_argument("--iterations", type=int, default=4, help="timed iterations per configuration")
    parser.add_argument("--warmup", type=int, default=1, help="iterations dropped before timing")
    parser.add_argument("--overlap", action="store_true",
                        help="also run every multi_sync / ray configuration with collector.overlap=true")
    parser.add_argument("--rounds", type=int, default=1,
                        help="times every configuration is run, in turn (round-robin evens out a drifting machine load)")
    parser.add_argument("--out", default=None, help="folder of the runs and scale.json (default: a temporary one)")
    args = parser.parse_args()
    from torchrl_crowd.collectors import ray_available

    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_scale_"))
    out.mkdir(parents=True, exist_ok=True)
    configs = [("rollout", 1, False)] if "rollout" in args.kinds else []
    overlaps = (False, True) if args.overlap else (False,)
    configs += [(kind, w, o) for kind in ("multi_sync", "ray") if kind in args.kinds for w in args.workers
                for o in overlaps]
    notes = []
    if "ray" in args.kinds and not ray_available():
        notes.append("ray: not installed (pip install 'torchrl_crowd[distributed]'), skipped")
        configs = [config for config in configs if config[0] != "ray"]
    timed: dict[tuple[str, int, bool], list[dict]] = {config: [] for config in configs}
    for round_index in range(args.rounds):
        for kind, workers, overlap in configs:
            rows = run_config(args.recipe, args.overrides, kind, workers, args.iterations, args.warmup, out, overlap)
            timed[(kind, workers, overlap)] += rows
            now = summarize(label(kind, overlap), workers, rows)
            print(f"round {round_index + 1} {now['kind']:<18} workers {workers}: collect "
                  f"{now['collect_agent_steps_per_s']:9.0f}  update {now['update_agent_steps_per_s']:9.0f}  "
                  f"iteration {now['agent_steps_per_s']:9.0f} agent-transitions/s", flush=True)
    results = [summarize(label(kind, overlap), workers, rows) for (kind, workers, overlap), rows in timed.items()]
    base = next((r for r in results if r["kind"] == "rollout"), results[0] if results else None)
    print(f"\nrecipe {args.recipe} {' '.join(args.overrides)}; medians of {args.rounds} x {args.iterations} "
          f"iterations after {args.warmup} warm-up each; x: relative to {base['kind']} with {base['workers']} "
          f"worker(s)\n")
    print("| collector.kind | workers | collection (agent-transitions/s) | x | whole iteration (agent-transitions/s) | x |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in results:
        print(f"| {r['kind']} | {r['workers']} | {r['collect_agent_steps_per_s']:,.0f} | "
              f"{r['collect_agent_steps_per_s'] / base['collect_agent_steps_per_s']:.2f} | "
              f"{r['agent_steps_per_s']:,.0f} | {r['agent_steps_per_s'] / base['agent_steps_per_s']:.2f} |")
    for note in notes:
        print(note)
    (out / "scale.json").write_text(json.dumps({"recipe": args.recipe, "overrides": args.overrides,
                                                "rounds": args.rounds, "results": results, "notes": notes}, indent=2))
    print(f"\nwrote {out / 'scale.json'}")


if __name__ == "__main__":
    main()
