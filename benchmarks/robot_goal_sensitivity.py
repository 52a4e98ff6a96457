"""Does a robot policy read where its goal is? The turn command's response to the goal direction.

For each robot (zoo name, run directory or checkpoint), ``--states`` start states of a scenario
(deterministic actions; env seed 0): the goal-heading input ``h_goal`` of the observation is set to
``-1`` and ``+1`` rad, everything else (scans, distance, velocity) kept, and the normalized turn
command ω ∈ [-1, 1] is read. A policy that steers towards its goal turns left for a goal on its left:
``dω/dh_goal`` clearly positive. Reported in the plain room and with no wall in scan range
(``RoomJitter(open_fraction=1)``), where the walls cannot stand in for the goal::

    python benchmarks/robot_goal_sensitivity.py dmca/sfm_c dmca/proposed_3c --scenario square_cross
"""
from __future__ import annotations

import argparse

import torch


def sensitivity(policy, scenario, states: int) -> dict[str, float]:
    """Mean and spread over ``states`` start states of ``(ω(+1) - ω(-1)) / 2`` per radian of goal heading."""
    env = policy.make_env(scenario=scenario, num_envs=states, seed=0)
    td = env.reset()
    turns = []
    for h_goal in (-1.0, 1.0):
        probe = td.clone()
        state = probe.get(("robot", "observation", "state")).clone()
        state[..., 1] = h_goal
        probe.set(("robot", "observation", "state"), state)
        turns.append(policy(probe).get(("robot", "action"))[:, 0, 1])
    slope = (turns[1] - turns[0]) / 2.0
    return {"slope_mean": float(slope.mean()), "slope_std": float(slope.std()), "omega_mean": float(turns[0].add(turns[1]).mean() / 2)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("robots", nargs="+", help="robot zoo names, run directories or checkpoints")
    parser.add_argument("--scenario", default="square_cross")
    parser.add_argument("--states", type=int, default=64)
    args = parser.parse_args()
    torch.set_num_threads(1)

    from torchrl_crowd import scenarios
    from torchrl_crowd.robots import RobotPolicy

    print(f"{args.states} start states of {args.scenario}; ω per rad of goal heading (a goal-seeking turn is > 0)\n")
    print("| robot | room | dω/dh_goal (mean ± std over states) | ω at h_goal = 0 ± 1 (mean) |")
    print("|---|---|---|---|")
    with torch.no_grad():
        for name in args.robots:
            policy = RobotPolicy.load(name)
            for label, scenario in (("plain", scenarios.get(args.scenario)),
                                    ("no wall in range", scenarios.RoomJitter(scenarios.get(args.scenario), 0.0, 1.0))):
                r = sensitivity(policy, scenario, args.states)
                print(f"| {name} | {label} | {r['slope_mean']:+.3f} ± {r['slope_std']:.3f} | {r['omega_mean']:+.3f} |", flush=True)


if __name__ == "__main__":
    main()
