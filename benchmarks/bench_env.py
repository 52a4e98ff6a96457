"""Env-step throughput of CrowdEnv vs VMAS on the same scene, measured side by side in one run.

Scene: circle_cross, 5 humans + robot, 720 rays per agent (humans 110°, robot 360°), 4 walls.
Both envs are driven the same way: ``td = env.rand_step(td); td = step_mdp(td)``.

Reports, per batch size B: env-steps/s and agent-steps/s of CrowdEnv as a user gets it (the default
``compile_raycast="auto"``), with ``compile_raycast=True`` and with ``compile_raycast=False`` (compile
time reported apart; the default row says whether "auto" compiled), and VMAS (``torchrl.envs.VmasEnv`` on
:class:`torchrl_crowd.envs.vmas_scenario.CircleCrossVmas`). Then memory at the largest B: the
peak of torch allocations during one step against the bytes the step returns, the process
high-water mark of that step, and resident-set growth over many steps. The LAST line is the
ratio CrowdEnv / VMAS at the largest B (compiled when compiled ran, else eager).

Run (the malloc settings keep glibc from returning every large temporary to the OS; see
docs/benchmarks.md)::

    MALLOC_MMAP_THRESHOLD_=33554432 MALLOC_TRIM_THRESHOLD_=17179869184 \\
        python benchmarks/bench_env.py

This file is a script, not a module: torchrl ships a top-level ``benchmarks`` package, so never
``import benchmarks``.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import torch
from torchrl.envs.utils import step_mdp

N_HUMANS = 5
N_AGENTS = N_HUMANS + 1


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 64, 1024], help="numbers of parallel envs")
    parser.add_argument("--n-rays", type=int, default=720)
    parser.add_argument("--seconds", type=float, default=1.5, help="target length of one timed window")
    parser.add_argument("--windows", type=int, default=3, help="timed windows per measurement; the median is reported")
    parser.add_argument("--no-compile", action="store_true",
                        help="skip the compiling variants (compile_raycast=True, and the default where it compiles)")
    parser.add_argument("--no-vmas", action="store_true", help="skip the VMAS peer")
    parser.add_argument("--no-memory", action="store_true", help="skip the memory measurements")
    parser.add_argument("--memory-only", action="store_true", help="only the memory measurements (at the largest B)")
    parser.add_argument("--memory-steps", type=int, default=600, help="steps of the memory-growth run")
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's choice)")
    parser.add_argument("--json", default=None, help="also write all numbers to this JSON file")
    args = parser.parse_args(argv)
    if any(b < 1 for b in args.batch_sizes):
        parser.error(f"--batch-sizes must all be >= 1, got {args.batch_sizes}")
    if args.seconds <= 0 or args.windows < 1 or args.n_rays < 1:
        parser.error("--seconds must be > 0, --windows >= 1 and --n-rays >= 1")
    return args


# ----------------------------------------------------------------------------- envs


def make_crowd_env(num_envs: int, n_rays: int, compile: bool | str | None):
    """CrowdEnv on the scene; ``compile=None`` leaves ``compile_raycast`` at its default."""
    from torchrl_crowd.envs import CrowdEnv

    kwargs = {} if compile is None else {"compile_raycast": compile}
    return CrowdEnv(
        scenario="circle_cross", num_envs=num_envs, n_humans=N_HUMANS, robot=True, device="cpu", seed=0,
        n_rays=n_rays, **kwargs,
    )


def make_vmas_env(num_envs: int, n_rays: int):
    from torchrl.envs.libs.vmas import VmasEnv

    from torchrl_crowd.envs.vmas_scenario import CircleCrossVmas

    return VmasEnv(
        CircleCrossVmas(), num_envs=num_envs, continuous_actions=True, device="cpu", seed=0,
        n_humans=N_HUMANS, robot=True, n_rays=n_rays,
    )


# ----------------------------------------------------------------------------- timing


def _next_state(env, td):
    """``step_mdp`` told the env's multi-agent keys, so group rewards and actions are dropped."""
    return step_mdp(td, reward_keys=env.reward_keys, done_keys=env.done_keys, action_keys=env.action_keys)


def _run_steps(env, td, n_steps: int):
    for _ in range(n_steps):
        td = _next_state(env, env.rand_step(td))
    return td


def env_steps_per_second(env, seconds: float, windows: int, episode_steps: int | None) -> float:
    """Median env-steps/s (batched steps/s × num_envs) over ``windows`` timed windows of about
    ``seconds`` each.

    A window never crosses the end of an episode (``episode_steps``): the env is reset, untimed,
    before each window, so every timed step is a real step of a running episode.
    """
    td = env.reset()
    start = time.perf_counter()
    td = _run_steps(env, td, 3)  # warm-up; also sizes the window
    per_step = max((time.perf_counter() - start) / 3, 1e-6)
    n_steps = max(3, int(seconds / per_step))
    if episode_steps is not None:
        n_steps = min(n_steps, episode_steps - 5)
    rates = []
    for _ in range(windows):
        td = env.reset()
        start = time.perf_counter()
        td = _run_steps(env, td, n_steps)
        rates.append(n_steps * env.batch_size.numel() / (time.perf_counter() - start))
    return statistics.median(rates)


# ----------------------------------------------------------------------------- memory


def _status_kib(field: str) -> int:
    """A ``/proc/self/status`` field (VmRSS, VmHWM) in KiB."""
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise RuntimeError(f"/proc/self/status has no {field} line; the memory figures need Linux")


def _reset_high_water_mark() -> bool:
    """Resets VmHWM to the current RSS (Linux ≥ 4.0); False where the kernel refuses."""
    try:
        with open("/proc/self/clear_refs", "w") as clear_refs:
            clear_refs.write("5")
        return True
    except OSError:
        return False


def tensordict_bytes(td) -> int:
    """Bytes held by all tensors of a TensorDict (nested keys included)."""
    return sum(t.numel() * t.element_size() for t in td.values(include_nested=True, leaves_only=True))


def peak_allocated_bytes(step) -> tuple[int, object]:
    """Peak of live torch CPU allocations (bytes above the starting level) while ``step()`` runs.

    The torch profiler records every allocation and free of the c10 allocator, including those
    of compiled kernels; the running sum of these events is the live size. Frees of blocks
    allocated before profiling started are not recorded, so the figure is an upper bound.
    """
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU], profile_memory=True) as prof:
        out = step()
    events = sorted(
        (e.start_ns(), e.nbytes()) for e in prof.profiler.kineto_results.events() if e.name() == "[memory]"
    )
    live = peak = 0
    for _, nbytes in events:
        live += nbytes
        peak = max(peak, live)
    return peak, out


def memory_report(env, growth_steps: int, episode_steps: int) -> dict:
    td = env.reset()
    td = _run_steps(env, td, 5)
    returned = env.rand_step(td.clone())
    returned_bytes = tensordict_bytes(returned)
    del returned
    step_input = td.clone()  # copied outside the profiled region: only the step's own memory counts
    peak_alloc, _ = peak_allocated_bytes(lambda: env.rand_step(step_input))
    del step_input

    hwm_supported = _reset_high_water_mark()
    rss_before = _status_kib("VmRSS")
    out = env.rand_step(td)
    hwm = _status_kib("VmHWM") if hwm_supported else None
    del out

    td = env.reset()
    rss = []
    for step in range(growth_steps):
        if (step + 1) % (episode_steps - 5) == 0:
            td = env.reset()
        td = _next_state(env, env.rand_step(td))
        if step in (growth_steps // 4, growth_steps - 1):
            rss.append(_status_kib("VmRSS"))
    return {
        "returned_MiB": returned_bytes / 2**20,
        "peak_alloc_MiB": peak_alloc / 2**20,
        "peak_alloc_over_returned": peak_alloc / returned_bytes,
        "hwm_step_MiB": None if hwm is None else (hwm - rss_before) / 1024,
        "rss_MiB": rss[-1] / 1024,
        "rss_growth_MiB": (rss[-1] - rss[0]) / 1024,
        "growth_steps": growth_steps - growth_steps // 4 - 1,
    }


# ----------------------------------------------------------------------------- main


def _row(name: str, batch: int, rate: float) -> str:
    return f"{name:<22} B={batch:<5} {rate:>12,.0f} env-steps/s {rate * N_AGENTS:>14,.0f} agent-steps/s"


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    malloc = {k: os.environ.get(k) for k in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")}
    # other processes on the machine skew every rate: the load average goes with the numbers
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.1f}, malloc settings {malloc}", flush=True)
    print(f"scene: circle_cross, {N_HUMANS} humans + robot, {args.n_rays} rays, rand_step + step_mdp", flush=True)
    results: dict = {"malloc": malloc, "n_rays": args.n_rays, "rates": {}, "compile_s": {}}

    variants = [("CrowdEnv default", None), ("CrowdEnv eager", False)] + (
        [] if args.no_compile else [("CrowdEnv compile", True)])
    for batch in [] if args.memory_only else args.batch_sizes:
        for name, choice in variants:
            start = time.perf_counter()
            env = make_crowd_env(batch, args.n_rays, choice)
            compiled = env.compiles_raycast
            if compiled and args.no_compile:
                continue
            results.setdefault("default_compiles", {})[batch] = compiled if choice is None else None
            episode_steps = int(round(env.time_limit / env.dt)) if hasattr(env, "time_limit") else 250
            if compiled:
                # The first reset + steps trigger compilation (and any recompile for the shapes
                # seen after a reset); their time is reported apart from the rate.
                _run_steps(env, env.reset(), 3)
                _run_steps(env, env.reset(), 3)
                results["compile_s"].setdefault(name, {})[batch] = time.perf_counter() - start
            rate = env_steps_per_second(env, args.seconds, args.windows, episode_steps)
            results["rates"].setdefault(name, {})[batch] = rate
            extra = f"   (compile {results['compile_s'][name][batch]:.1f} s)" if compiled else ""
            if choice is None:
                extra += f"   [auto: {'compiled' if compiled else 'eager'}, {env.rays_per_step:,} rays/step]"
            print(_row(name, batch, rate) + extra, flush=True)
            del env
        if not args.no_vmas:
            env = make_vmas_env(batch, args.n_rays)
            rate = env_steps_per_second(env, args.seconds, args.windows, None)
            results["rates"].setdefault("VMAS", {})[batch] = rate
            print(_row("VMAS (VmasEnv)", batch, rate), flush=True)
            del env

    largest = max(args.batch_sizes)
    if not args.no_memory:
        for name, choice in variants[1:]:  # the default is one of the other two
            env = make_crowd_env(largest, args.n_rays, choice)
            episode_steps = int(round(env.time_limit / env.dt)) if hasattr(env, "time_limit") else 250
            memory = memory_report(env, args.memory_steps, episode_steps)
            results.setdefault("memory", {})[name] = memory
            hwm = "n/a" if memory["hwm_step_MiB"] is None else f"{memory['hwm_step_MiB']:.1f} MiB"
            print(
                f"memory {name} B={largest}: one step returns {memory['returned_MiB']:.1f} MiB; "
                f"peak torch allocations {memory['peak_alloc_MiB']:.1f} MiB "
                f"({memory['peak_alloc_over_returned']:.2f}x); RSS high-water rise {hwm}; "
                f"RSS {memory['rss_MiB']:.0f} MiB, growth {memory['rss_growth_MiB']:+.1f} MiB over "
                f"{memory['growth_steps']} steps",
                flush=True,
            )
            del env

    results["load_average_end"] = os.getloadavg()[0]
    print(f"load average at the end: {results['load_average_end']:.1f}", flush=True)
    if args.json:
        with open(args.json, "w") as out:
            json.dump(results, out, indent=2)

    if args.memory_only:
        return 0
    rates = results["rates"]
    if "CrowdEnv compile" in rates and "CrowdEnv default" in rates:
        default, compiled = rates["CrowdEnv default"][largest], rates["CrowdEnv compile"][largest]
        print(f"ratio CrowdEnv compile_raycast=True / default at B={largest}: {compiled / default:.2f}x "
              f"({compiled:,.0f} vs {default:,.0f} env-steps/s)")
    best = "CrowdEnv compile" if "CrowdEnv compile" in rates else "CrowdEnv eager"
    ours = rates[best][largest]
    if args.no_vmas:
        print(f"{best} at B={largest}: {ours:,.0f} env-steps/s (VMAS skipped, no ratio)")
    else:
        vmas_rate = results["rates"]["VMAS"][largest]
        print(f"ratio {best} / VMAS at B={largest}: {ours / vmas_rate:.1f}x ({ours:,.0f} vs {vmas_rate:,.0f} env-steps/s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
