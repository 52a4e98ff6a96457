"""Position-level diversity of trained crowd runs, one row per run, grouped by arm (mean ± std over seeds).

For every ``RUN_DIR`` (a crowd training run with latent codes) this measures, on positions only:

* ``success`` — :func:`torchrl_crowd.eval.crowd_success` in the run's own scenario, and from the same
  episodes ``path_ratio`` (walked path over the distance closed to the goal, successes only: 1 is
  straight);
* ``motion_accuracy`` — held-out code accuracy of a classifier on per-episode motion features
  (:func:`torchrl_crowd.eval.latent_identifiability`), next to ``step_accuracy`` on the crowd's own f_β;
* ``side_spread`` / ``clearance_spread`` / ``speed`` — the head-on 2-human crossing of
  :func:`torchrl_crowd.eval.head_on_diversity` per code: max − min over codes of the share of
  crossings passed on the right, of the mean clearance (m), and the median speed / v_pref;
* ``speed_ms`` — the median walking speed in those crossings (m/s).

Arms are named by the run directory's name without its ``-s<seed>`` suffix::

    python benchmarks/diversity_ablation.py runs/div/A-s0 runs/div/B-s0 ... --json runs/div/ablation.json
    python benchmarks/diversity_ablation.py --tabulate runs/div/eval_*.json   # the table of saved measurements
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import time
from pathlib import Path

import torch


def measure(run_dir: Path, episodes: int, identifiability_episodes: int, samples: int, checkpoint: str) -> dict:
    from torchrl_crowd.crowds import LearnedCrowd
    from torchrl_crowd.eval import crowd_success, head_on_diversity, latent_identifiability

    path = run_dir / "checkpoints" / checkpoint
    crowd = LearnedCrowd.load(path, seed=0)
    env = crowd.recipe["env"]
    start = time.perf_counter()
    own_room = crowd_success(crowd, env["scenario"], env["n_humans"], episodes=episodes, seed=0)
    ident = latent_identifiability(crowd, env["scenario"], env["n_humans"], episodes=identifiability_episodes, seed=0)
    head_on = head_on_diversity(LearnedCrowd.load(path, seed=0), samples=samples, seed=0)
    rows = head_on["per_condition"].values()
    return {
        "run": str(run_dir), "checkpoint": checkpoint, "success": own_room["success"],
        "path_ratio": own_room["path_ratio"],
        "motion_accuracy": ident["motion_accuracy"], "step_accuracy": ident["step_accuracy"],
        "chance": ident["chance"], "side_spread": head_on["side_spread"],
        "clearance_spread": head_on["clearance_spread"],
        "right_fraction": [row["right_fraction"] for row in rows],
        "speed_ratio": statistics.median(row["speed_ratio_median"] for row in rows),
        "speed_ms": statistics.median(row["speed_median"] for row in rows),
        "wall_s": time.perf_counter() - start,
    }


def summarize(rows: list[dict]) -> dict[str, dict]:
    arms: dict[str, list[dict]] = {}
    for row in rows:
        arms.setdefault(re.sub(r"-s\d+$", "", Path(row["run"]).name), []).append(row)
    out = {}
    for arm, members in arms.items():
        out[arm] = {"seeds": len(members)}
        for key in ("success", "motion_accuracy", "step_accuracy", "side_spread", "clearance_spread", "speed_ratio",
                    "speed_ms", "path_ratio"):
            values = [m.get(key, float("nan")) for m in members]  # rows saved before path_ratio existed: NaN
            out[arm][key] = (statistics.mean(values), statistics.stdev(values) if len(values) > 1 else 0.0)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="*", type=Path)
    parser.add_argument("--tabulate", nargs="+", type=Path, default=None,
                        help="JSON files written by --json: print their table, measure nothing")
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--identifiability-episodes", type=int, default=100)
    parser.add_argument("--samples", type=int, default=32, help="head-on crossings per code")
    parser.add_argument("--checkpoint", default="last.pt")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = []
    if args.tabulate:
        rows = [row for path in args.tabulate for row in json.loads(path.read_text())["rows"]]
        args.runs = []
    elif not args.runs:
        parser.error("give RUN_DIR ... to measure, or --tabulate JSON ... to print saved measurements")
    for run in args.runs:
        row = measure(run, args.episodes, args.identifiability_episodes, args.samples, args.checkpoint)
        rows.append(row)
        print(f"{run}: success {row['success']:.3f}  path ratio {row['path_ratio']:.3f}  motion acc {row['motion_accuracy']:.2f} (f_beta "
              f"{row['step_accuracy']:.2f}, chance {row['chance']:.2f})  side spread {row['side_spread']:.2f} "
              f"right {[round(r, 2) for r in row['right_fraction']]}  clearance spread {row['clearance_spread']:.2f} m  "
              f"speed/v_pref {row['speed_ratio']:.2f} ({row['speed_ms']:.2f} m/s)  [{row['wall_s']:.0f} s]", flush=True)
    print("\narm | seeds | success | motion acc | side spread | clearance spread (m) | speed/v_pref | speed (m/s) | path ratio")
    print("---|---|---|---|---|---|---|---|---")
    for arm, s in summarize(rows).items():
        cells = " | ".join(f"{s[k][0]:.3f} ± {s[k][1]:.3f}" for k in
                           ("success", "motion_accuracy", "side_spread", "clearance_spread", "speed_ratio", "speed_ms",
                            "path_ratio"))
        print(f"{arm} | {s['seeds']} | {cells}")
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "arms": summarize(rows)}, indent=1))


if __name__ == "__main__":
    main()
