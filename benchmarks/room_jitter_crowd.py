"""Does a crowd still walk when its room is randomized? Success of a crowd in ``scenarios.RoomJitter`` rooms.

A robot trained with ``env.wall_shift`` / ``env.open_fraction`` walks among its crowd in rooms the
crowd may never have seen; this measures the crowd's own success there (no robot):

    python benchmarks/room_jitter_crowd.py proposed_3c/square_cross --n-humans 4 --episodes 200

Rows: the plain room, every wall moved out by ``U(0, --wall-shift)`` m, and no wall within scan
range (``open_fraction=1``). Env seed 0 in every row; actions as the crowd samples them.
"""
from __future__ import annotations

import argparse

import torch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("crowd", help="a crowd-zoo name (e.g. proposed_3c/square_cross) or checkpoint path")
    parser.add_argument("--scenario", default=None, help="scenario name (default: the crowd's training scenario)")
    parser.add_argument("--n-humans", type=int, default=None)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--wall-shift", type=float, default=2.5)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from torchrl_crowd import scenarios
    from torchrl_crowd.crowds import LearnedCrowd
    from torchrl_crowd.eval.learned_crowd import crowd_success

    crowd = LearnedCrowd.load(args.crowd)
    name = args.scenario or crowd.recipe["env"]["scenario"]
    rows = (("plain room", scenarios.get(name)),
            (f"walls out U(0, {args.wall_shift:g}) m", scenarios.RoomJitter(scenarios.get(name), args.wall_shift, 0.0)),
            ("no wall in scan range", scenarios.RoomJitter(scenarios.get(name), 0.0, 1.0)))
    print(f"{args.crowd} in {name}, {args.episodes} episodes per row\n")
    print("| room | success | collision | timeout | time to goal [s] |")
    print("|---|---|---|---|---|")
    for label, scenario in rows:
        r = crowd_success(crowd, scenario=scenario, n_humans=args.n_humans, episodes=args.episodes, seed=0)
        print(f"| {label} | {r['success']:.3f} | {r['collision']:.3f} | {r['timeout']:.3f} | "
              f"{r['mean_time_to_goal_s']:.2f} |  <!-- {r['wall_s']:.0f} s -->", flush=True)


if __name__ == "__main__":
    main()
