"""Why robots trained in the walled square_cross room fail in the open workspace: walls or no walls.

Evaluates each robot (zoo name or checkpoint) in the same open_room start/goal geometry with and
without a surrounding wall, and with the wall farther away — only the scan's wall returns change
between the rows, the starts, goals, crowd and episodes do not:

    python benchmarks/robot_open_room_diagnosis.py dmca/sfm_c dmca/proposed_3c --episodes 200

Rows: ``OpenRoom(size=3.5, inset=0.3)`` (the robustness suite's open_room, no walls), the same
starts and goals inside walls 0.8 m beyond them (``size=4.5, inset=0.8, walls=True``), and walls
1.55 m beyond them (``size=6.0, inset=1.55, walls=True``). Starts and goals lie on the square of
half-side 1.45 m in all three. The crowd is SFM-A by default (``--crowd``), deterministic robot
actions, env seed 0 for every row.

``--transfer`` prints instead one row per robot over three Table II-style cells — square_cross among
SFM-C (4 humans), circle_cross among SFM-A (4 humans), the open room among SFM-A (3 humans) — a
quick probe of how a robot does outside its training room:

    python benchmarks/robot_open_room_diagnosis.py --transfer runs/robot/dmca_proposed_3c_heading-s0 --episodes 100

Every cell is Table II's own cell evaluation (env, seeding and summary of ``torchrl-crowd eval
recipes/eval/table2.yaml``), on fewer episodes.
"""
from __future__ import annotations

import argparse

import torch

#: (label, OpenRoom keyword arguments): the same starts and goals (half-side 1.45 m) in every row
ROOMS = (
    ("open (no walls), size 3.5", {"size": 3.5, "inset": 0.3}),
    ("walls 0.8 m beyond starts, size 4.5", {"size": 4.5, "inset": 0.8, "walls": True}),
    ("walls 1.55 m beyond starts, size 6.0", {"size": 6.0, "inset": 1.55, "walls": True}),
)
#: --transfer cells: (label, scenario, crowd, humans)
TRANSFER = (("sc_sfm_c", "square_cross", "sfm_c", 4), ("cc_sfm_a", "circle_cross", "sfm_a", 4),
            ("or_sfm_a", "open_room", "sfm_a", 3))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("robots", nargs="+", help="robot zoo names (e.g. dmca/sfm_c) or checkpoint paths")
    parser.add_argument("--transfer", action="store_true", help="the three transfer cells instead of the open-room rows")
    parser.add_argument("--crowd", default="sfm_a", help="crowd moving the humans in the open-room rows")
    parser.add_argument("--n-humans", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--num-envs", type=int, default=50)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from torchrl_crowd.eval.table2 import _evaluate_cell  # one Table II cell: env, seeding, evaluation
    from torchrl_crowd.robots.policy import RobotPolicy
    from torchrl_crowd.scenarios.open_room import OpenRoom

    def cell(policy, name, scenario, crowd, n_humans, label):
        return _evaluate_cell(policy, {"scenario": scenario, "n_humans": n_humans}, crowd, args.num_envs, 0, "cpu",
                              args.episodes, where=f"{name} in {label}")

    if args.transfer:
        print(f"{args.episodes} episodes per cell, deterministic robot actions, env seed 0\n")
        print("| robot | " + " | ".join(f"{label} SR [timeout]" for label, *_ in TRANSFER) + " |")
        print("|---|" + "---|" * len(TRANSFER))
        for name in args.robots:
            policy = RobotPolicy.load(name)
            cells = [cell(policy, name, scenario, crowd, n, label)[0] for label, scenario, crowd, n in TRANSFER]
            print(f"| {name} | " + " | ".join(f"{s.success_rate:.3f} [{s.timeout_rate:.2f}]" for s in cells) + " |",
                  flush=True)
        return
    print(f"crowd {args.crowd}, {args.n_humans} humans, {args.episodes} episodes per row, deterministic robot actions\n")
    print("| robot | room | SR | collision | timeout | NT [s] |")
    print("|---|---|---|---|---|---|")
    for name in args.robots:
        policy = RobotPolicy.load(name)
        for label, room in ROOMS:
            summary, seconds = cell(policy, name, OpenRoom(**room), args.crowd, args.n_humans, label)
            nt = summary.navigation_time_mean
            nt_text = f"{nt:.2f}" if nt == nt else "—"  # NaN: no episode reached its goal
            print(f"| {name} | {label} | {summary.success_rate:.3f} | {summary.collision_rate:.3f} | "
                  f"{summary.timeout_rate:.3f} | {nt_text} |  <!-- {seconds:.0f} s -->", flush=True)


if __name__ == "__main__":
    main()
