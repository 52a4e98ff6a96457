"""``torchrl-crowd eval RECIPE [key.path=value ...] [--out DIR]``: Table I (crowds vs real pedestrians) or,
for a recipe with ``table: table2``, Table II (robots among crowds); calls
:func:`torchrl_crowd.eval.runner.run_eval`."""
from __future__ import annotations

import argparse
import sys


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="torchrl-crowd eval",
                                     description="evaluate crowd models against real pedestrians (Table I), or "
                                                 "robots among crowds (a recipe with table: table2)")
    parser.add_argument("recipe", help="eval recipe YAML, e.g. recipes/eval/table1.yaml")
    parser.add_argument("overrides", nargs="*",
                        help="key.path=value overrides, e.g. data.root=/data/eth_ucy replay.samples=5")
    parser.add_argument("--out", default=None,
                        help="output folder (default: the recipe's 'out', relative to the project root)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``torchrl-crowd eval``; returns the exit status."""
    args = _parser().parse_intermixed_args(sys.argv[1:] if argv is None else list(argv))
    from torchrl_crowd.eval.runner import run_eval

    return run_eval(args.recipe, args.overrides, args.out)
