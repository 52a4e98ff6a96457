"""``torchrl-crowd train RECIPE [key=value ...] [--out DIR] [--resume] [--print-config]``.

Parses the command line, resolves the recipe (:func:`torchrl_crowd.recipes.load_recipe`) and calls
:func:`torchrl_crowd.train.train`. ``--print-config`` prints the resolved recipe as YAML (what
``recipe.yaml`` of the run directory would hold) and exits without training.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="torchrl-crowd train",
        description="Train a crowd model or a robot from a YAML recipe (see docs/recipes.md).",
    )
    parser.add_argument("recipe", help="a YAML recipe file or a name under recipes/{crowd,robot}/ (e.g. smoke, "
                                       "proposed_3c, dmca_sfm_c)")
    parser.add_argument("overrides", nargs="*", help="key=value overrides with dotted keys, e.g. env.n_humans=10")
    parser.add_argument("--out", help="run directory (default: the recipe's run.out_dir)")
    parser.add_argument("--resume", action="store_true", help="continue the run in the run directory exactly")
    parser.add_argument("--print-config", action="store_true",
                        help="print the resolved recipe (overrides applied) as YAML and exit without training")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``torchrl-crowd train``; returns the exit status (2 for a bad recipe or run directory)."""
    args = _parser().parse_intermixed_args(sys.argv[1:] if argv is None else argv)
    from torchrl_crowd.recipes import RecipeError, find_recipe, load_recipe

    try:  # run.learner: spdiff trains the diffusion crowd on real data (no env, no RL): its own loop
        from torchrl_crowd.crowds import spdiff_train

        spdiff_path = find_recipe(args.recipe)
        if spdiff_train.is_spdiff_recipe(spdiff_path):
            if args.print_config:
                import yaml

                print(yaml.safe_dump(spdiff_train.load_spdiff_recipe(spdiff_path, args.overrides), sort_keys=False), end="")
                return 0
            return spdiff_train.cli(str(spdiff_path), args.overrides, args.out, args.resume)
    except RecipeError:
        pass  # load_recipe below reports a missing recipe
    try:
        recipe = load_recipe(args.recipe, args.overrides)
    except RecipeError as err:
        print(f"torchrl-crowd train: {err}", file=sys.stderr)
        return 2
    if args.print_config:
        print(recipe.to_yaml(), end="")
        return 0

    from torchrl_crowd.hooks import CheckpointError
    from torchrl_crowd.logging import LoggerError
    from torchrl_crowd.train import train, tune_malloc

    tune_malloc()
    try:
        summary = train(recipe, Path(args.out) if args.out else recipe.out_dir, resume=args.resume)
    except (RecipeError, CheckpointError, LoggerError) as err:
        print(f"torchrl-crowd train: {err}", file=sys.stderr)
        return 2
    return int(summary.get("exit_status", 0))  # 130 / 143 after SIGINT / SIGTERM: the run is saved and resumable
