"""How a robot's success in its training room and in unseen ones evolve over training.

Evaluates the numbered checkpoints of robot runs (``RUN_DIR/checkpoints/iter_*.pt``) in cells of the
Table II recipe (``recipes/eval/table2.yaml``: its 7 test scenarios and its robustness suite, by name,
e.g. ``sc_sfm_c`` the training room among another crowd, ``cc_proposed`` circle_cross among
Proposed(3C) with CrowdNav's south start) and in a validation room that is no test scenario
(``walls_out_sfm_c``: square_cross with its walls moved out), with deterministic actions; prints SR
per checkpoint. Several run directories of one arm (training seeds) give mean ± std; several arms
are compared in one figure.

    python benchmarks/robot_transfer_curve.py "pi/8=runs/robot/dmca_proposed_3c_heading22-s0,runs/robot/dmca_proposed_3c_heading22-s1" \\
        --iterations 20 40 60 80 100 120 --episodes 100 --figure docs/assets/robots/transfer_curve.png

Each cell is one Table II cell evaluation (``torchrl_crowd.eval.table2``: env seed 0, the same episodes
for every checkpoint), so a number here equals that checkpoint's cell in a Table II run with as many
episodes.
"""
from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import torch

#: the Table II recipe whose cells (``scenarios`` and ``robustness``, by ``name``) can be evaluated
TABLE2_RECIPE = Path(__file__).resolve().parents[1] / "recipes" / "eval" / "table2.yaml"
#: a validation room that is no test scenario: square_cross with each wall moved out by U(0, 2.5) m
VALIDATION_CELL = "walls_out_sfm_c"


def table2_cells(recipe: Path = TABLE2_RECIPE) -> dict[str, dict]:
    """Cell name → Table II scenario entry (``scenario``, ``scenario_options``, ``crowd``, ``n_humans``); the
    validation room's ``scenario`` is a :class:`~torchrl_crowd.scenarios.RoomJitter` object."""
    from torchrl_crowd.eval.table2 import load_table2_recipe
    from torchrl_crowd.scenarios import RoomJitter, SquareCross

    table2, _ = load_table2_recipe(recipe)
    cells = {entry["name"]: entry for entry in table2["scenarios"] + table2["robustness"]}
    cells[VALIDATION_CELL] = {"name": VALIDATION_CELL, "scenario": RoomJitter(SquareCross(), 2.5, 0.0),
                              "crowd": "sfm_c", "n_humans": 4}
    return cells


def parse_arm(text: str) -> tuple[str, list[Path]]:
    """``"LABEL=DIR[,DIR...]"`` (or a bare ``DIR``, labelled by its name) → label and run directories."""
    label, _, dirs = text.rpartition("=")
    paths = [Path(d) for d in dirs.split(",") if d]
    if not paths:
        raise SystemExit(f"{text!r}: give LABEL=RUN_DIR[,RUN_DIR...]")
    for path in paths:
        if not (path / "checkpoints").is_dir():
            raise SystemExit(f"{path}: no checkpoints/ folder; pass robot run directories written by torchrl-crowd train")
    return label or paths[0].name, paths


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("arms", nargs="+", help='"LABEL=RUN_DIR[,RUN_DIR...]" (run directories: seeds of one arm)')
    parser.add_argument("--iterations", type=int, nargs="+", required=True, help="checkpoint iterations to evaluate")
    parser.add_argument("--episodes", type=int, default=100, help="episodes per cell and checkpoint")
    parser.add_argument("--num-envs", type=int, default=50)
    parser.add_argument("--cells", nargs="+", default=["sc_sfm_c", "cc_sfm_a"],
                        help=f"cells of {TABLE2_RECIPE.name} by name, or {VALIDATION_CELL}")
    parser.add_argument("--figure", type=Path, default=None, help="write SR vs iteration (mean ± std) here")
    args = parser.parse_args()
    if args.episodes < 1 or any(i < 1 for i in args.iterations):
        parser.error("--episodes and --iterations must be positive")
    torch.set_num_threads(1)

    from torchrl_crowd.eval.table2 import _evaluate_cell  # one Table II cell: env, seeding, evaluation
    from torchrl_crowd.robots.policy import RobotPolicy

    known = table2_cells()
    unknown = [label for label in args.cells if label not in known]
    if unknown:
        parser.error(f"--cells: unknown {unknown}; choose from {sorted(known)}")
    cells = [(label, known[label]) for label in args.cells]
    arms = [parse_arm(text) for text in args.arms]
    for _, paths in arms:
        for path in paths:
            missing = [i for i in args.iterations if not (path / "checkpoints" / f"iter_{i:06d}.pt").is_file()]
            if missing:
                raise SystemExit(f"{path}: no checkpoint for iterations {missing} (checkpoint.every / checkpoint.keep)")

    print(f"{args.episodes} episodes per cell, deterministic robot actions, env seed 0\n")
    print("| arm | run | iteration | " + " | ".join(f"{label} SR [timeout]" for label, _ in cells) + " |")
    print("|---|---|---|" + "---|" * len(cells))
    results: dict[str, dict[str, dict[int, list[float]]]] = {}
    for label, paths in arms:
        per_cell = results.setdefault(label, {cell[0]: {} for cell in cells})
        for path in paths:
            for iteration in args.iterations:
                checkpoint = path / "checkpoints" / f"iter_{iteration:06d}.pt"
                policy = RobotPolicy.load(checkpoint)
                row = []
                for cell, entry in cells:
                    summary, _ = _evaluate_cell(policy, entry, entry["crowd"], args.num_envs, 0, "cpu", args.episodes,
                                                where=f"{checkpoint} in {cell}")
                    per_cell[cell].setdefault(iteration, []).append(summary.success_rate)
                    row.append(f"{summary.success_rate:.3f} [{summary.timeout_rate:.2f}]")
                print(f"| {label} | {path.name} | {iteration} | " + " | ".join(row) + " |", flush=True)

    print("\nmean ± std over the runs of each arm\n")
    print("| arm | iteration | " + " | ".join(f"{label} SR" for label, _ in cells) + " |")
    print("|---|---|" + "---|" * len(cells))
    for label, per_cell in results.items():
        for iteration in args.iterations:
            rates = [per_cell[cell][iteration] for cell, _ in cells]
            print(f"| {label} | {iteration} | " + " | ".join(
                f"{statistics.fmean(v):.3f} ± {statistics.pstdev(v):.3f}" for v in rates) + " |")
    if args.figure is not None:
        plot(results, args.iterations, cells, args.figure)
        print(f"\nfigure: {args.figure}")


def plot(results, iterations, cells, path: Path) -> None:
    """One panel per cell: SR vs checkpoint iteration, a line (mean) and band (± std) per arm."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(cells), figsize=(4.2 * len(cells), 3.2), sharey=True, squeeze=False)
    axes = axes[0]
    for axis, (cell, entry) in zip(axes, cells):
        for label, per_cell in results.items():
            mean = [statistics.fmean(per_cell[cell][i]) for i in iterations]
            std = [statistics.pstdev(per_cell[cell][i]) for i in iterations]
            runs = len(per_cell[cell][iterations[0]])
            axis.plot(iterations, mean, marker="o", label=f"{label} ({runs} run{'s' * (runs > 1)})")
            axis.fill_between(iterations, [max(m - s, 0.0) for m, s in zip(mean, std)],
                              [min(m + s, 1.0) for m, s in zip(mean, std)], alpha=0.2)  # a rate stays in [0, 1]
        crowd = entry["crowd"].split("/")[0]
        axis.set_title(f"{cell} among {crowd.upper().replace('_', '-')}", fontsize=10)
        axis.set_xlabel("training iteration (2,048 frames each)")
        axis.set_ylim(0, 1)
        axis.grid(alpha=0.3)
    axes[0].set_ylabel("success rate (deterministic)")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
