"""``torchrl-crowd demo``: simulate one crowd episode on embedded defaults and write what it shows.

Defaults: ``circle_cross``, 5 humans and a robot, 720-ray scans. The humans are driven by
:class:`~torchrl_crowd.crowds.ORCA`; the robot heads straight for its goal (``--robot random`` for
random actions, or a trained robot policy). The run writes ``episode.gif``, ``episode.png`` and
``metrics.json`` into ``--out`` (:func:`torchrl_crowd.demo.run_episode`,
:func:`torchrl_crowd.demo.episode_metrics`).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def parse_args(argv):
    parser = argparse.ArgumentParser(prog="torchrl-crowd demo", description=__doc__.split("\n\n")[0].replace("``", ""))
    parser.add_argument("--out", default="runs/demo", help="output folder (created)")
    parser.add_argument("--scenario", default="circle_cross", help="circle_cross, square_cross or open_room")
    parser.add_argument("--n-humans", type=int, default=5)
    parser.add_argument("--humans", default="orca",
                        help="crowd model of the humans: straight, a rule-based model (orca, sfm_c, ...) or a zoo crowd "
                             "(e.g. proposed_3c/square_cross)")
    parser.add_argument("--robot", default="goal",
                        help="goal, random, none (no robot), or a trained robot policy: a robot-zoo name (e.g. "
                             "dmca/sfm_c) or a run directory")
    parser.add_argument("--n-rays", type=int, default=720)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-steps", type=int, default=None, help="step cap (default: the 25 s time limit)")
    parser.add_argument("--fps", type=float, default=10.0, help="GIF frames per second (10 = real time)")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``torchrl-crowd demo [--out DIR] ...``; returns the exit status."""
    args = parse_args(sys.argv[1:] if argv is None else argv)
    from torchrl_crowd.demo import episode_metrics, run_episode
    from torchrl_crowd.envs import CrowdEnv
    from torchrl_crowd.render import animate_episode, plot_episode

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    has_robot = args.robot != "none"
    print(f"demo: {args.scenario}, {args.n_humans} humans{' + robot' if has_robot else ''}, {args.n_rays} rays, seed {args.seed}", flush=True)
    robot = args.robot if has_robot else "goal"
    try:
        if robot in ("goal", "random"):
            env = CrowdEnv(scenario=args.scenario, num_envs=1, n_humans=args.n_humans, robot=has_robot, seed=args.seed,
                           n_rays=args.n_rays)
        else:
            from torchrl_crowd.robots import RobotPolicy

            robot = RobotPolicy.load(robot)
            env = robot.make_demo_env(scenario=args.scenario, n_humans=args.n_humans, seed=args.seed)
            print(f"robot policy {args.robot} ({robot.network}, trained among {robot.recipe.crowd.name})", flush=True)
        rollout, run = run_episode(env, humans=args.humans, robot=robot, max_steps=args.max_steps)
    except (ValueError, TypeError, FileNotFoundError) as error:  # bad scenario or crowd name, capacity ...
        print(f"torchrl-crowd demo: {error}", file=sys.stderr)
        return 2
    metrics = episode_metrics(rollout, env)
    metrics.update(
        scenario=args.scenario, seed=args.seed, n_rays=env.n_rays, humans_model=run["humans"],
        robot_policy=args.robot, env_steps_per_second=round(run["steps"] / max(run["sim_seconds"], 1e-9), 1),
    )
    print(f"simulated {run['steps']} steps ({metrics['episode_seconds']} s) at {metrics['env_steps_per_second']} env-steps/s", flush=True)

    scan_agent = env.n_humans if has_robot else None
    png = out / "episode.png"
    plot_episode(rollout, png, scan_agent=scan_agent, scan_step=0, title=f"{args.scenario}: {_title(metrics, env)}")
    gif = animate_episode(rollout, out / "episode.gif", fps=args.fps, title=args.scenario)
    metrics_path = out / "metrics.json"
    metrics_path.write_text(json.dumps(metrics, indent=2) + "\n")
    summary = ", ".join(f"{g}: {m['reached_goal']}/{m['agents']} at goal, {m['collided']} collided" for g, m in ((g, metrics[g]) for g in env.group_names))
    print(f"{summary}; min separation {metrics['min_separation_m']:.2f} m", flush=True)
    for name, path in (("picture", png), ("animation", gif), ("metrics", metrics_path)):
        print(f"wrote {name:<9} {path}", flush=True)
    return 0


def _title(metrics: dict, env) -> str:
    if env.has_robot:
        return "robot reached its goal" if metrics["robot_success"] else "robot did not reach its goal"
    return f"{metrics['humans']['reached_goal']}/{metrics['humans']['agents']} humans at goal"
