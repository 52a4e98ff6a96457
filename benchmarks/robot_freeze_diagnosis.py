"""Why a robot run "freezes" (times out): does it stop, or does it move without getting anywhere?

For each robot run (or zoo name), one batched rollout in its training env (deterministic actions,
``--envs`` episodes of the full time limit) and, over the steps before each episode ends:
mean commanded speed v (normalized, 0..1), share of steps with v < 0.1 (standing), share of steps
whose distance to the goal grows (retreating), the outcome shares, and the mean closest distance to
a human::

    python benchmarks/robot_freeze_diagnosis.py runs/robot/dmca_proposed_3c-s2 runs/robot/dmca_proposed_3c-s0
"""

from __future__ import annotations

import argparse

import torch


def diagnose(name: str, envs: int, seed: int) -> dict:
    from torchrl_crowd.robots import RobotPolicy

    policy = RobotPolicy.load(name)
    env = policy.make_env(num_envs=envs, seed=seed)
    steps = int(round(policy.recipe.env.time_limit / policy.recipe.env.dt))
    rollout = env.rollout(steps, policy, break_when_any_done=False)
    robot = rollout["robot"]
    nxt = rollout["next", "robot"]
    live = ~robot["done"][..., 0, 0].to(torch.bool)                          # [B, T] steps inside the episode
    v = robot["action"][..., 0, 0]
    d_goal = robot["observation", "state"][..., 0, 0]
    d_next = nxt["observation", "state"][..., 0, 0]
    reached = nxt["info", "reached_goal"][..., 0, 0].any(-1)
    collided = nxt["info", "collided"][..., 0, 0].any(-1)
    separation = nxt["info", "min_separation"][..., 0, 0]
    w = live.to(torch.float32)
    return {
        "run": name, "success": float((reached & ~collided).float().mean()), "collision": float(collided.float().mean()),
        "timeout": float((~reached & ~collided).float().mean()),
        "v_mean": float((v * w).sum() / w.sum()), "standing": float(((v < 0.1).float() * w).sum() / w.sum()),
        "retreating": float(((d_next > d_goal + 1e-4).float() * w).sum() / w.sum()),
        "closest_human_m": float((separation * w).sum() / w.sum()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print("run | success | collision | timeout | mean v | standing (v<0.1) | retreating | mean separation (m)")
    print("---|---|---|---|---|---|---|---")
    for name in args.runs:
        r = diagnose(name, args.envs, args.seed)
        print(f"{r['run']} | {r['success']:.2f} | {r['collision']:.2f} | {r['timeout']:.2f} | {r['v_mean']:.2f} | "
              f"{r['standing']:.2f} | {r['retreating']:.2f} | {r['closest_human_m']:.2f}", flush=True)


if __name__ == "__main__":
    main()
