"""Soak test: a long run of random robot actions among a rule-based crowd, watching for NaN/inf
and for resident-memory growth.

Scene: ``CrowdEnv`` (default ``circle_cross``, 5 humans + a robot, the robot's 360° scan) wrapped
in ``CrowdDriver`` around a crowd model (default SFM-C); the robot acts uniformly at random over
its action box; finished envs are reset by ``step_and_maybe_reset``, so episodes of every length
and ending (goal, collision, time limit) follow each other for the whole run.

Checks, reported at the end:

* every floating-point entry of every step's output (observations, rewards, ``"world"``) is
  finite — the count of non-finite values is accumulated on the device and read at each sample;
* resident memory (``VmRSS`` of ``/proc/self/status``) sampled ``--samples`` times along the run
  stays within ``--rss-tolerance`` (5 %) of its value at the end of the warm-up
  (``--warmup``, the first 10 % of the steps) at every later sample.

The LAST line is ``PASS`` or ``FAIL`` with the numbers; the exit status is 0 on PASS, 1 on FAIL.

Run (full length, 1 M env-steps; the malloc settings are the runner's, see docs/benchmarks.md)::

    MALLOC_MMAP_THRESHOLD_=33554432 MALLOC_TRIM_THRESHOLD_=17179869184 \\
        python benchmarks/soak.py --steps 1000000 --num-envs 1024

This file is a script, not a module: torchrl ships a top-level ``benchmarks`` package, so never
``import benchmarks``.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import torch


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=1_000_000, help="env-steps in total (steps of the batch × batch size)")
    parser.add_argument("--num-envs", type=int, default=1024, help="parallel envs B")
    parser.add_argument("--scenario", default="circle_cross")
    parser.add_argument("--n-humans", type=int, default=5)
    parser.add_argument("--crowd", default="sfm_c", help="rule-based crowd model (torchrl_crowd.crowds.get name)")
    parser.add_argument("--n-rays", type=int, default=720, help="rays of the robot's scan")
    parser.add_argument("--dt", type=float, default=0.1, help="env step, s")
    parser.add_argument("--samples", type=int, default=20, help="RSS / non-finite samples along the run")
    parser.add_argument("--warmup", type=float, default=0.1, help="part of the run before the RSS reference sample")
    parser.add_argument("--rss-tolerance", type=float, default=0.05, help="allowed relative RSS change after warm-up")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch intra-op threads (default 1: the step's kernels are small; 0 = torch's choice)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="also write the numbers to this JSON file")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.num_envs < 1 or args.samples < 2 or args.n_rays < 1:
        parser.error(f"--steps, --num-envs, --n-rays must be >= 1 and --samples >= 2, got --steps {args.steps} "
                     f"--num-envs {args.num_envs} --n-rays {args.n_rays} --samples {args.samples}")
    if not 0 <= args.warmup < 1:
        parser.error(f"--warmup is a fraction of the run in [0, 1), got {args.warmup}")
    if args.rss_tolerance <= 0:
        parser.error(f"--rss-tolerance must be > 0, got {args.rss_tolerance}")
    return args


def rss_kib() -> int:
    """Resident set size of this process (``VmRSS``, KiB)."""
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError("/proc/self/status has no VmRSS line (this check needs Linux)")


def float_leaves(td):
    """Every floating-point tensor of a TensorDict, nested keys included."""
    for value in td.values(include_nested=True, leaves_only=True):
        if torch.is_floating_point(value):
            yield value


def build_env(args: argparse.Namespace):
    from torchrl.envs import TransformedEnv

    from torchrl_crowd.crowds import get
    from torchrl_crowd.envs import CrowdEnv
    from torchrl_crowd.transforms import CrowdDriver

    base = CrowdEnv(args.scenario, num_envs=args.num_envs, n_humans=args.n_humans, robot=True, device=args.device,
                    seed=args.seed, n_rays=args.n_rays, dt=args.dt, scans=("robot",))
    return TransformedEnv(base, CrowdDriver(get(args.crowd)))


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    env = build_env(args)
    batch_steps = -(-args.steps // args.num_envs)  # ceil: at least --steps env-steps
    sample_at = sorted({round(batch_steps * k / (args.samples - 1)) for k in range(args.samples)} | {batch_steps})
    warmup_step = round(batch_steps * args.warmup)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, device {args.device}, "
          f"malloc settings { {k: v for k, v in os.environ.items() if k.startswith('MALLOC_')} }")
    print(f"soak: {args.scenario}, {args.n_humans} humans ({args.crowd}) + random robot ({args.n_rays} rays), dt {args.dt} s, "
          f"B = {args.num_envs}, {batch_steps} batch steps = {batch_steps * args.num_envs:,} env-steps")

    td = env.reset()
    non_finite = torch.zeros((), dtype=torch.long, device=args.device)
    episodes = torch.zeros((), dtype=torch.long, device=args.device)
    collisions = torch.zeros((), dtype=torch.long, device=args.device)
    samples: list[dict] = []
    start = time.perf_counter()
    for step in range(batch_steps + 1):
        if step in sample_at:
            samples.append({"batch_step": step, "env_steps": step * args.num_envs, "rss_kib": rss_kib(),
                            "non_finite": int(non_finite), "seconds": time.perf_counter() - start})
            s = samples[-1]
            print(f"  step {s['env_steps']:>10,}  RSS {s['rss_kib'] / 1024:8.1f} MiB  non-finite {s['non_finite']}  "
                  f"{s['seconds']:7.1f} s", flush=True)
        if step == batch_steps:
            break
        td = env.rand_action(td)
        out, td = env.step_and_maybe_reset(td)
        nxt = out["next"]
        for value in float_leaves(nxt):
            non_finite += (~torch.isfinite(value)).sum()
        episodes += nxt["done"].sum()
        collisions += nxt["robot", "info", "collided"].sum()
    seconds = time.perf_counter() - start

    reference = next(s for s in samples if s["batch_step"] >= warmup_step)
    after = [s for s in samples if s["batch_step"] >= reference["batch_step"]]
    change = [(s["rss_kib"] - reference["rss_kib"]) / reference["rss_kib"] for s in after]
    worst = max(change, key=abs)
    env_steps = batch_steps * args.num_envs
    result = {
        "env_steps": env_steps, "num_envs": args.num_envs, "seconds": seconds, "env_steps_per_s": env_steps / seconds,
        "non_finite": int(non_finite), "episodes": int(episodes), "robot_collisions": int(collisions),
        "rss_reference_mib": reference["rss_kib"] / 1024, "rss_final_mib": samples[-1]["rss_kib"] / 1024,
        "rss_max_mib": max(s["rss_kib"] for s in after) / 1024, "rss_worst_change": worst,
        "rss_tolerance": args.rss_tolerance, "samples": samples, "args": vars(args),
    }
    passed = result["non_finite"] == 0 and abs(worst) <= args.rss_tolerance
    result["passed"] = passed
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)
    print(f"{env_steps:,} env-steps in {seconds:.1f} s ({result['env_steps_per_s']:,.0f} env-steps/s), "
          f"{result['episodes']:,} robot episodes ended ({result['robot_collisions']:,} in a robot collision)")
    print(f"{'PASS' if passed else 'FAIL'}: non-finite values {result['non_finite']}; RSS after warm-up "
          f"{result['rss_reference_mib']:.1f} MiB -> final {result['rss_final_mib']:.1f} MiB, "
          f"max {result['rss_max_mib']:.1f} MiB, worst change {100 * worst:+.2f} % (tolerance ±{100 * args.rss_tolerance:.0f} %)")
    return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main())
