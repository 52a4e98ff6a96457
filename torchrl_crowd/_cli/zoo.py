"""``torchrl-crowd zoo {list,table,export}``: list the shipped crowds, print or fill the model-card
tables, export a training run into the zoo (crowds into ``torchrl_crowd/zoo``, robots into the robot
zoo) with its card (:mod:`torchrl_crowd.crowds.zoo`, :mod:`torchrl_crowd.zoo_export`)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="torchrl-crowd zoo",
                                     description="Export trained crowds (and robots: into the robot zoo) into the "
                                                 "package zoo; list them.")
    sub = parser.add_subparsers(dest="command", required=True)
    export = sub.add_parser("export", help="copy a run's last checkpoint into the zoo with its model card")
    export.add_argument("run_dir", help="run directory (or checkpoint file)")
    export.add_argument("name", help="zoo name, e.g. proposed_3c/circle_cross")
    export.add_argument("--evaluate", action="store_true", help="measure success / identifiability / head-on for the card")
    export.add_argument("--episodes", type=int, default=500, help="evaluation episodes of the success rate (500)")
    export.add_argument("--identifiability-episodes", type=int, default=100, help="episodes of the z-identifiability test")
    export.add_argument("--head-on-samples", type=int, default=20, help="head-on crossings per condition")
    export.add_argument("--seed", type=int, default=0, help="evaluation seed")
    export.add_argument("--figure", help="PNG of the head-on trajectories per condition "
                        "(default docs/assets/zoo/NAME_head_on.png, '/' written as '__')")
    export.add_argument("--full", action="store_true", help="keep fp32 weights (default: fp16)")
    export.add_argument("--overwrite", action="store_true", help="replace an existing model of that name")
    export.add_argument("--zoo", help="zoo directory (default: the package's torchrl_crowd/zoo)")
    export.add_argument("--threads", type=int, default=1, help="torch intra-op threads (1)")
    listing = sub.add_parser("list", help="list the zoo's models")
    listing.add_argument("--zoo", help="zoo directory")
    table = sub.add_parser("table", help="print the model-card table (or fill it into a Markdown file)")
    table.add_argument("--write", help="Markdown file whose zoo-cards block is replaced")
    table.add_argument("--zoo", help="zoo directory")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``torchrl-crowd zoo``; returns the exit status (2 on a bad argument)."""
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    from torchrl_crowd.crowds.zoo import ZooError, cards_table, head_on_table, list_zoo, update_card, write_table

    try:
        if args.command == "list":
            for name in list_zoo(args.zoo):
                print(name)
            return 0
        if args.command == "table":
            if args.write:
                write_table(args.write, args.zoo)
            else:
                print(cards_table(args.zoo) + "\n\n" + head_on_table(args.zoo))
            return 0
        import torch

        from torchrl_crowd.zoo_export import evaluate_for_card, export_to_zoo, trained_group

        torch.set_num_threads(args.threads)
        if trained_group(args.run_dir) == "robot":  # robots go to the robot zoo, with their own card
            from torchrl_crowd.robots.zoo import export_robot_to_zoo

            path = export_robot_to_zoo(args.run_dir, args.name, evaluate=args.evaluate, episodes=args.episodes,
                                       seed=args.seed, overwrite=args.overwrite, directory=args.zoo)
            print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB) and {path.with_suffix('.json')}")
            return 0
        path = export_to_zoo(args.run_dir, args.name, half=not args.full, directory=args.zoo, overwrite=args.overwrite)
        if args.evaluate:  # the shipped (fp16) weights are what the card describes
            from torchrl_crowd.crowds.learned import LearnedCrowd

            crowd = LearnedCrowd.load(path, seed=args.seed)
            figure = Path(args.figure or f"docs/assets/zoo/{args.name.replace('/', '__')}_head_on.png")
            extra = evaluate_for_card(crowd, episodes=args.episodes, identifiability_episodes=args.identifiability_episodes,
                                      head_on_samples=args.head_on_samples, seed=args.seed, figure=figure)
            update_card(args.name, extra, directory=args.zoo)
        print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB) and {path.with_suffix('.json')}")
        return 0
    except (ZooError, FileNotFoundError, ValueError) as err:
        print(f"torchrl-crowd zoo: {err}", file=sys.stderr)
        return 2
