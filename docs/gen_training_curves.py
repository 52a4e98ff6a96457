"""Training curves (success rate, λ, discriminator accuracy vs frames) from run directories' metrics.csv.

    python docs/gen_training_curves.py OUT.png LABEL=RUN_DIR [LABEL=RUN_DIR ...]
    python docs/gen_training_curves.py --panels success_rate,timeout_rate,lambda,v_main OUT.png LABEL=RUN_DIR ...
    python docs/gen_training_curves.py OUT.png "LABEL=SEED0_DIR,SEED1_DIR,SEED2_DIR" ...

Panels are metrics.csv columns (default: success_rate, lambda, discriminator_accuracy). A label
with several comma-separated run directories (seeds of one arm) is drawn as the mean over the
runs with a ± one standard deviation band, over the iterations all of them reached. After the
figure, a table per label is printed: per seed, the mean of each panel's column over the last 10
logged iterations, the median λ over the run and the first frame count at which the windowed
success rate reached 0.9.
"""
from __future__ import annotations

import csv
import statistics
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

TITLES = {"success_rate": "success rate (training window)", "lambda": "λ (PI Lagrangian)",
          "discriminator_accuracy": "discriminator accuracy", "timeout_rate": "timeout rate (training window)",
          "collision_rate": "collision rate (training window)", "v_main": "V_main (constraint states)",
          "v_star": "V* (constraint states)"}
DEFAULT_PANELS = ("success_rate", "lambda", "discriminator_accuracy")
RATES = {"success_rate", "timeout_rate", "collision_rate", "discriminator_accuracy"}


def read_metrics(run_dir: Path) -> dict[str, list[float]]:
    """Columns of ``RUN_DIR/metrics.csv`` as float lists (empty cells → NaN)."""
    path = run_dir / "metrics.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: pass run directories written by `torchrl-crowd train`")
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    return {key: [float(row[key]) if row.get(key) not in (None, "") else float("nan") for row in rows] for key in rows[0]}


def seed_band(runs: list[dict[str, list[float]]], key: str) -> tuple[list[float], list[float], list[float]]:
    """Frames, mean and standard deviation of column ``key`` over runs, on the rows all runs have.

    Runs of one arm at equal budgets share their frames column row by row; a row whose frames differ
    between runs means the runs are not comparable and raises ``ValueError``.
    """
    length = min(len(run["frames"]) for run in runs)
    frames = runs[0]["frames"][:length]
    for run in runs[1:]:
        if run["frames"][:length] != frames:
            raise ValueError("seed runs of one label must log the same frames per row (equal rollout sizes)")
    means, stds = [], []
    for row in range(length):
        values = [run[key][row] for run in runs if run[key][row] == run[key][row]]  # skip NaN
        mean = sum(values) / len(values) if values else float("nan")
        var = sum((v - mean) ** 2 for v in values) / (len(values) - 1) if len(values) > 1 else 0.0
        means.append(mean)
        stds.append(var ** 0.5)
    return frames, means, stds


def summary_rows(label: str, run_dirs: list[str], runs: list[dict[str, list[float]]], panels, tail: int = 10):
    """One Markdown row per seed run: label, run, last-``tail``-rows means of ``panels``, median λ, first frames ≥ 0.9."""
    rows = []
    for run_dir, metrics in zip(run_dirs, runs):
        cells = [label, run_dir]
        for key in panels:
            values = [v for v in metrics[key][-tail:] if v == v]
            cells.append(f"{sum(values) / len(values):.3f}" if values else "—")
        lam = [v for v in metrics.get("lambda", []) if v == v]
        cells.append(f"{statistics.median(lam):.2f}" if lam else "—")
        first = next((f for f, s in zip(metrics["frames"], metrics.get("success_rate", [])) if s >= 0.9), None)
        cells.append(f"{first:,.0f}" if first is not None else "never")
        rows.append("| " + " | ".join(cells) + " |")
    return rows


def main(argv: list[str]) -> int:
    panels = DEFAULT_PANELS
    if argv[:1] == ["--panels"] and len(argv) > 1:
        panels, argv = tuple(argv[1].split(",")), argv[2:]
    if len(argv) < 2 or any("=" not in a for a in argv[1:]):
        print(__doc__, file=sys.stderr)
        return 2
    out = Path(argv[0])
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4), squeeze=False)
    axes = axes[0]
    table = ["| label | run | " + " | ".join(f"{key} (last 10)" for key in panels) + " | median λ | first frames at success ≥ 0.9 |",
             "|" + "---|" * (len(panels) + 4)]
    for spec in argv[1:]:
        label, joined = spec.rsplit("=", 1)
        run_dirs = joined.split(",")
        runs = []
        for run_dir in run_dirs:
            metrics = read_metrics(Path(run_dir))
            missing = [key for key in panels if key not in metrics]
            if missing:
                print(f"{run_dir}/metrics.csv has no column(s) {missing}; columns: {sorted(metrics)}", file=sys.stderr)
                return 2
            runs.append(metrics)
        table += summary_rows(label, run_dirs, runs, panels)
        if len(runs) > 1:
            label = f"{label} (mean ± std, {len(runs)} seeds)"
        for ax, key in zip(axes, panels):
            frames, mean, std = seed_band(runs, key)
            frames = [f / 1e6 for f in frames]
            (line,) = ax.plot(frames, mean, label=label, linewidth=1.4)
            if len(runs) > 1:
                ax.fill_between(frames, [m - s for m, s in zip(mean, std)], [m + s for m, s in zip(mean, std)],
                                color=line.get_color(), alpha=0.2, linewidth=0)
    for ax, key in zip(axes, panels):
        ax.set_title(TITLES.get(key, key), fontsize=10)
        ax.set_xlabel("env frames [millions]")
        ax.grid(alpha=0.3)
        if key in RATES:
            ax.set_ylim(0, 1.02)
    handles, labels = axes[0].get_legend_handles_labels()
    if len(labels) <= 3:
        axes[0].legend(fontsize=8)
        fig.tight_layout()
    else:  # many arms: one legend under the panels, where it hides no curve
        rows = -(-len(labels) // 3)
        fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=8, frameon=False)
        fig.tight_layout(rect=(0, 0.06 * rows + 0.02, 1, 1))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    print(f"wrote {out}")
    print("\n".join(table))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
