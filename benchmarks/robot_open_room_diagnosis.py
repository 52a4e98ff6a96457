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
"""
from __future__ import annotations

import argparse
import time

import torch

#: (label, OpenRoom keyword arguments): the same starts and goals (half-side 1.45 m) in every row
ROOMS = (
    ("open (no walls), size 3.5", {"size": 3.5, "inset": 0.3}),
    ("walls 0.8 m beyond starts, size 4.5", {"size": 4.5, "inset": 0.8, "walls": True}),
    ("walls 1.55 m beyond starts, size 6.0", {"size": 6.0, "inset": 1.55, "walls": True}),
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("robots", nargs="+", help="robot zoo names (e.g. dmca/sfm_c) or checkpoint paths")
    parser.add_argument("--crowd", default="sfm_a", help="crowd moving the humans (a name or zoo model)")
    parser.add_argument("--n-humans", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--num-envs", type=int, default=50)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from torchrl_crowd.eval.runner import evaluate_robot
    from torchrl_crowd.robots.policy import RobotPolicy
    from torchrl_crowd.scenarios.open_room import OpenRoom

    print(f"crowd {args.crowd}, {args.n_humans} humans, {args.episodes} episodes per row, deterministic robot actions\n")
    print("| robot | room | SR | collision | timeout | NT [s] |")
    print("|---|---|---|---|---|---|")
    for name in args.robots:
        policy = RobotPolicy.load(name)
        for label, room in ROOMS:
            tic = time.perf_counter()
            env = policy.make_env(scenario=OpenRoom(**room), crowd=args.crowd, n_humans=args.n_humans,
                                  num_envs=args.num_envs, seed=0)
            torch.manual_seed(0)  # a sampling crowd draws from the global RNG
            summary = evaluate_robot(env, policy, args.episodes)
            env.close()
            timeout = 1.0 - summary.success_rate - summary.collision_rate
            nt = summary.navigation_time_mean
            nt_text = f"{nt:.2f}" if nt == nt else "—"  # NaN: no episode reached its goal
            print(f"| {name} | {label} | {summary.success_rate:.3f} | {summary.collision_rate:.3f} | {timeout:.3f} | "
                  f"{nt_text} |  <!-- {time.perf_counter() - tic:.0f} s -->", flush=True)


if __name__ == "__main__":
    main()
