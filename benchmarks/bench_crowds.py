"""Rule-based crowds against their real peers, side by side in one run, on one thread.

Run as a script: ``python benchmarks/bench_crowds.py [--batch-sizes 1024 4096] [--steps 100]``.

Scene, the same on both sides: ``square_cross``, a 3.7 m × 5.6 m room with 4 walls and 5 humans
(no robot, no scans), dt = 0.1 s, the start and goal positions of env 0.

* **Ours**: the full env step — ``env.step(model(td))`` then ``step_mdp`` — of ``B`` batched envs,
  rate ``B · steps / s``; the crowd-model call alone on the same states is shown beside it. The
  first 30 steps (compilation, where ORCA's ``compile_solver``, SocialForce's ``compile_force`` and
  the env's ``compile_step``, all ``"auto"``, compile) are timed apart. ``--compile-step auto false``
  adds rows with the env step eager (``compile_step=False``; its dense distances still compile).
* **Peers**, one scene stepped in a Python loop (their own per-step work only):
  C++ RVO2 (the ``pyrvo`` wheel: ``set_agent_pref_velocity`` for each agent towards its goal, then
  ``do_step``; ORCA parameters as ours, each wall a two-vertex obstacle), PySocialForce
  (``Simulator.step``, ``step_width`` 0.1 s, the 4 walls as obstacles) and JuPedSim's
  ``SocialForceModel`` (``iterate`` at dt 0.1 s, and at its default dt 0.01 s: 10 iterations per
  0.1 s step). A peer that is not installed is skipped with a "not installed" line
  (``pip install -c constraints.txt -e .[bench]`` installs them).

Rates are CPU-time rates (``time.process_time``: steps per CPU-second of this process, one thread),
which other processes on a shared machine disturb less than wall-clock rates; the wall-clock rates
are printed too. The last lines are the ratios ours / peer.
"""

from __future__ import annotations

import argparse
import importlib.util
import logging
import os
import statistics
import tempfile
import time

import torch
from torchrl.envs.utils import step_mdp

from torchrl_crowd import crowds
from torchrl_crowd.envs import CrowdEnv

SCENARIO, N_HUMANS, DT = "square_cross", 5, 0.1
BENCH_EXTRA = "pip install -c constraints.txt -e '.[bench]'"


def timed(fn, steps: int, repeats: int = 3) -> tuple[float, float]:
    """Median ``(cpu_seconds, wall_seconds)`` per call of ``fn`` over ``repeats`` runs of ``steps`` calls."""
    fn()  # warm-up (JIT compilers, caches)
    cpu, wall = [], []
    for _ in range(repeats):
        start_cpu, start_wall = time.process_time(), time.perf_counter()
        for _ in range(steps):
            fn()
        cpu.append((time.process_time() - start_cpu) / steps)
        wall.append((time.perf_counter() - start_wall) / steps)
    return statistics.median(cpu), statistics.median(wall)


def scene():
    """Start positions, goals, preferred speeds ``[5, 2] / [5]`` and walls ``[4, 2, 2]`` of env 0."""
    env = CrowdEnv(SCENARIO, num_envs=1, n_humans=N_HUMANS, robot=False, scans=False, seed=0, dt=DT)
    world = env.reset()["world"][0]
    return (world["position"].tolist(), world["goal"].tolist(), world["v_pref"].tolist(),
            world["walls"].tolist(), float(world["radius"][0]))


# ------------------------------------------------------------------------------------ ours
def ours(model_name: str, batch: int, steps: int, compile_step="auto") -> dict:
    """Full env-step and model-call rates of our batched crowd (B envs); ``compile_step`` as ``CrowdEnv``'s."""
    env = CrowdEnv(SCENARIO, num_envs=batch, n_humans=N_HUMANS, robot=False, scans=False, seed=0, dt=DT,
                   compile_raycast=False, compile_step=compile_step)
    model = crowds.get(model_name)
    state = {"td": env.reset()}
    start = time.perf_counter()
    for _ in range(30):  # compilation, where it happens (ORCA's fallback kernel first runs once humans meet)
        state["td"] = step_mdp(env.step(model(state["td"])))
    first_calls = time.perf_counter() - start

    def full_step():
        state["td"] = step_mdp(env.step(model(state["td"])))

    state["td"] = env.reset()
    full_cpu, full_wall = timed(full_step, steps, repeats=1)
    world = state["td"].select("world")
    model_cpu, model_wall = timed(lambda: model(world), max(5, steps // 4))
    return {"full": (batch / full_cpu, batch / full_wall), "model": (batch / model_cpu, batch / model_wall),
            "first_calls_s": first_calls}


# ----------------------------------------------------------------------------------- peers
def installed(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def rvo2_step(steps: int):
    """C++ RVO2 via the ``pyrvo`` wheel, same ORCA parameters as :class:`~torchrl_crowd.crowds.ORCA`."""
    import pyrvo

    positions, goals, v_prefs, walls, radius = scene()
    orca = crowds.ORCA()
    sim = pyrvo.RVOSimulator(DT, orca.neighbor_dist, orca.max_neighbors, orca.time_horizon, orca.time_horizon_obst,
                             radius + orca.safety_space, max(v_prefs))
    agents = [sim.add_agent(tuple(p)) for p in positions]
    for agent, v_pref in zip(agents, v_prefs):
        sim.set_agent_max_speed(agent, v_pref)
    for start, end in walls:
        sim.add_obstacle([tuple(start), tuple(end)])
    sim.process_obstacles()

    def step():
        for agent, goal, v_pref in zip(agents, goals, v_prefs):
            position = sim.get_agent_position(agent)
            dx, dy = goal[0] - position.x, goal[1] - position.y
            distance = (dx * dx + dy * dy) ** 0.5
            speed = min(v_pref, distance / DT) / max(distance, 1e-9)
            sim.set_agent_pref_velocity(agent, (dx * speed, dy * speed))
        sim.do_step()

    return timed(step, steps)


def pysocialforce_step(steps: int):
    """PySocialForce, 5 pedestrians and the 4 walls, ``step_width`` 0.1 s."""
    import numpy as np

    here = os.getcwd()
    with tempfile.TemporaryDirectory() as scratch:
        os.chdir(scratch)  # importing PySocialForce opens a "file.log" log file in the working directory
        logging.disable(logging.INFO)  # and sets the root logger to DEBUG, with a console handler
        try:
            import pysocialforce as psf
        finally:
            os.chdir(here)
            logging.disable(logging.NOTSET)
    logging.getLogger().setLevel(logging.WARNING)

    positions, goals, v_prefs, walls, _ = scene()
    state = np.array([[p[0], p[1], 0.0, 0.0, g[0], g[1]] for p, g in zip(positions, goals)])
    obstacles = [[start[0], end[0], start[1], end[1]] for start, end in walls]  # [x1, x2, y1, y2]
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as config:
        config.write(f"[scene]\nenable_group = false\nstep_width = {DT}\n")
    try:
        sim = psf.Simulator(state, groups=None, obstacles=obstacles, config_file=config.name)
    finally:
        os.unlink(config.name)
    return timed(sim.step, steps)


def jupedsim_step(steps: int, dt: float):
    """JuPedSim's SocialForceModel in the room; one call = ``round(0.1 / dt)`` iterations (0.1 s)."""
    import jupedsim as jps
    from shapely import Polygon

    positions, goals, v_prefs, walls, radius = scene()
    room = Polygon([tuple(start) for start, _ in walls])
    sim = jps.Simulation(model=jps.SocialForceModel(), geometry=room, dt=dt)
    for position, goal, v_pref in zip(positions, goals, v_prefs):
        stage = sim.add_waypoint_stage(tuple(goal), 0.3)
        journey = sim.add_journey(jps.JourneyDescription([stage]))
        sim.add_agent(jps.SocialForceModelAgentParameters(
            journey_id=journey, stage_id=stage, position=tuple(position), orientation=(1.0, 0.0),
            radius=radius, desired_speed=v_pref))
    iterations = round(DT / dt)
    return timed(lambda: sim.iterate(iterations), steps)


PEERS = {
    "C++ RVO2 (pyrvo)": ("pyrvo", rvo2_step, {}),
    "PySocialForce": ("pysocialforce", pysocialforce_step, {}),
    "JuPedSim SFM, dt 0.1": ("jupedsim", jupedsim_step, {"dt": 0.1}),
    "JuPedSim SFM, dt 0.01": ("jupedsim", jupedsim_step, {"dt": 0.01}),
}
#: which of our models each peer is compared with
COMPARED = {"C++ RVO2 (pyrvo)": "orca", "PySocialForce": "sfm_c", "JuPedSim SFM, dt 0.1": "sfm_c",
            "JuPedSim SFM, dt 0.01": "sfm_c"}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1024, 4096])
    parser.add_argument("--steps", type=int, default=100, help="timed steps per measurement")
    parser.add_argument("--models", nargs="+", default=["orca", "sfm_c"], choices=sorted(set(COMPARED.values())))
    parser.add_argument("--peers", nargs="*", default=list(PEERS), choices=list(PEERS))
    parser.add_argument("--compile-step", nargs="+", default=["auto"], choices=["auto", "false"],
                        help="CrowdEnv(compile_step=...) of our rows; 'auto false' measures both side by side")
    args = parser.parse_args(argv)
    if any(b < 1 for b in args.batch_sizes) or args.steps < 1:
        parser.error(f"--batch-sizes must be >= 1 and --steps >= 1, got {args.batch_sizes}, {args.steps}")
    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, 1 thread, load average {os.getloadavg()[0]:.1f}; scene {SCENARIO}: "
          f"room with 4 walls, {N_HUMANS} humans, dt {DT} s; rates per CPU-second (wall-clock in brackets)")

    peer_rates = {}
    for name in args.peers:
        module, fn, kwargs = PEERS[name]
        if not installed(module):
            print(f"{name}: not installed (module {module!r}); skipped. Install the peers with: {BENCH_EXTRA}")
            continue
        cpu, wall = fn(max(args.steps, 200), **kwargs)
        peer_rates[name] = 1.0 / cpu
        print(f"{name:<24} one scene in a Python loop {1 / cpu:>12,.0f} env-steps/s  ({1 / wall:,.0f})", flush=True)

    our_rates = {}
    for model_name in args.models:
        for batch in args.batch_sizes:
            for step_choice in args.compile_step:
                rates = ours(model_name, batch, args.steps, "auto" if step_choice == "auto" else False)
                our_rates[(model_name, batch, step_choice)] = rates["full"][0]
                print(f"ours {model_name:<8} B={batch:<5} compile_step={step_choice:<5} full env step "
                      f"{rates['full'][0]:>12,.0f} env-steps/s ({rates['full'][1]:,.0f}); model call alone "
                      f"{rates['model'][0]:>12,.0f} ({rates['model'][1]:,.0f}); first 30 steps "
                      f"{rates['first_calls_s']:.1f} s", flush=True)

    for name, peer in peer_rates.items():
        model_name = COMPARED[name]
        for (ours_model, batch, step_choice), rate in our_rates.items():
            if ours_model == model_name:
                print(f"ratio ours {model_name} B={batch} compile_step={step_choice} (full env step) / {name}: "
                      f"{rate / peer:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
