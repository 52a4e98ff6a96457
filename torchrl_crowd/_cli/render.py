"""``torchrl-crowd render CHECKPOINT_OR_MODEL``: pictures and animations of a crowd model's episodes.

``CHECKPOINT_OR_MODEL`` is a rule-based crowd name (``orca``, ``sfm_a`` …) or a learned crowd
(checkpoint, run directory or zoo name; :func:`torchrl_crowd.render.cli.load_crowd_model`). Each
episode gives ``episode_<i>.png`` and ``episode_<i>.gif`` (or ``.mp4``) in ``--out``, plus
``metrics.json`` with one summary per episode.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def parse_args(argv):
    parser = argparse.ArgumentParser(prog="torchrl-crowd render", description=__doc__.split("\n\n")[0].replace("``", ""))
    parser.add_argument("model", metavar="CHECKPOINT_OR_MODEL", help="crowd model name (orca, sfm_a, ...) or checkpoint path")
    parser.add_argument("--scenario", default="circle_cross", help="circle_cross, square_cross or open_room")
    parser.add_argument("--out", default="runs/render", help="output folder (created)")
    parser.add_argument("--episodes", type=int, default=1, help="number of episodes (simulated in parallel)")
    parser.add_argument("--n-humans", type=int, default=None, help="default: the scenario's")
    parser.add_argument("--robot", choices=("none", "goal", "random"), default="none", help="add a robot steering to its goal or acting at random")
    parser.add_argument("--n-rays", type=int, default=None, help="default: the learned model's, else 720")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-steps", type=int, default=None, help="step cap (default: the time limit)")
    parser.add_argument("--fps", type=float, default=10.0)
    parser.add_argument("--format", choices=("gif", "mp4"), default="gif", help="animation format (mp4 needs ffmpeg)")
    parser.add_argument("--no-animation", action="store_true", help="write only the PNGs")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.max_steps is not None and args.max_steps < 1:
        parser.error(f"--max-steps must be >= 1 (or left out for the time limit), got {args.max_steps}")
    return args


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``torchrl-crowd render``; returns the exit status (2 on a bad model spec)."""
    args = parse_args(sys.argv[1:] if argv is None else argv)
    from torchrl_crowd.demo import episode_metrics, run_episode
    from torchrl_crowd.envs import CrowdEnv
    from torchrl_crowd.render import animate_episode, plot_episode
    from torchrl_crowd.render.cli import load_crowd_model

    try:
        model = load_crowd_model(args.model)
    except (FileNotFoundError, ValueError, RuntimeError) as error:
        print(f"torchrl-crowd render: {error}", file=sys.stderr)
        return 2
    has_robot = args.robot != "none"
    # a learned policy sees scans of the size it was trained on
    n_rays = args.n_rays if args.n_rays is not None else int(getattr(model, "n_rays", 720))
    try:
        env = CrowdEnv(
            scenario=args.scenario, num_envs=args.episodes, n_humans=args.n_humans, robot=has_robot, seed=args.seed, n_rays=n_rays,
        )
    except (ValueError, TypeError) as error:  # bad scenario name, humans beyond capacity ...
        print(f"torchrl-crowd render: {error}", file=sys.stderr)
        return 2
    print(f"render: {type(model).__name__} on {args.scenario}, {env.n_humans} humans{' + robot' if has_robot else ''}, {args.episodes} episode(s)", flush=True)
    rollout, run = run_episode(env, humans=model, robot=args.robot if has_robot else "goal", max_steps=args.max_steps)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summaries = []
    for index in range(args.episodes):
        title = f"{type(model).__name__} · {args.scenario} · episode {index}"
        png = out / f"episode_{index}.png"
        plot_episode(rollout, png, env_index=index, title=title)
        print(f"wrote {png}", flush=True)
        if not args.no_animation:
            animation = animate_episode(rollout, out / f"episode_{index}.{args.format}", env_index=index, fps=args.fps, title=type(model).__name__)
            print(f"wrote {animation}", flush=True)
        summaries.append(episode_metrics(rollout[index : index + 1], env))
    metrics_path = out / "metrics.json"
    metrics_path.write_text(json.dumps({"model": args.model, "scenario": args.scenario, "episodes": summaries}, indent=2) + "\n")
    print(f"wrote {metrics_path}", flush=True)
    return 0
