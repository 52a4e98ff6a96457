"""The command line: every command's --help, --version, train --print-config, the progress-bar budget,
and the split between the thin command modules (torchrl_crowd._cli) and the library."""
from __future__ import annotations

import importlib.metadata
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

import torchrl_crowd
from torchrl_crowd import cli
from torchrl_crowd.recipes import load_recipe
from torchrl_crowd.train import _progress_bar, progress_total

from _tiny_recipe import TINY, train_tiny

PACKAGE = Path(torchrl_crowd.__file__).resolve().parent


def _run(argv, capsys) -> tuple[int, str, str]:
    """``cli.main(argv)`` -> (exit status, stdout, stderr); argparse's ``--help`` exits through SystemExit."""
    try:
        status = cli.main(argv)
    except SystemExit as done:
        status = done.code if isinstance(done.code, int) else 1
    out = capsys.readouterr()
    return status, out.out, out.err


@pytest.mark.parametrize("command", sorted(cli.SUBCOMMANDS))
def test_every_command_has_help(command, capsys):
    status, out, _ = _run([command, "--help"], capsys)
    assert status == 0
    assert out.startswith(f"usage: torchrl-crowd {command}"), out[:200]
    assert cli.SUBCOMMANDS[command][0].startswith("torchrl_crowd._cli."), "each command is a thin _cli module"


def test_top_level_help_lists_every_command(capsys):
    status, out, _ = _run(["--help"], capsys)
    assert status == 0
    for command in cli.SUBCOMMANDS:
        assert re.search(rf"^  {command}\s", out, re.M), command
    status, _, err = _run(["nope"], capsys)
    assert status == 2 and "unknown command 'nope'" in err


def test_version_is_the_installed_distribution_version(capsys):
    status, out, _ = _run(["--version"], capsys)
    assert status == 0
    assert out.strip() == f"torchrl-crowd {torchrl_crowd.__version__}"
    assert importlib.metadata.version("torchrl-crowd") == torchrl_crowd.__version__
    done = subprocess.run([sys.executable, "-m", "torchrl_crowd", "--version"], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0 and done.stdout.strip() == out.strip()


def test_print_config_prints_the_resolved_recipe_and_trains_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no recipes/ here: the checkout's recipes are found
    overrides = ["env.n_humans=3", "optim.ppo_epochs=2", "run.max_iterations=7"]
    status, out, err = _run(["train", "smoke", *overrides, "--print-config"], capsys)
    assert status == 0, err
    printed = yaml.safe_load(out)
    assert printed == load_recipe("smoke", overrides).to_dict()
    assert printed["env"]["n_humans"] == 3 and printed["run"]["max_iterations"] == 7
    assert printed["optim"]["ppo_epochs"] == 2 and printed["run"]["name"] == "smoke"
    assert list(tmp_path.iterdir()) == []  # no run directory, no checkpoint
    status, _, err = _run(["train", "smoke", "env.n_humanz=3", "--print-config"], capsys)
    assert status == 2 and "env.n_humanz" in err


def test_progress_total_follows_the_budget_that_stops_the_run(tmp_path):
    def recipe(*extra):
        return load_recipe("smoke", [*TINY, *extra])

    frames_per_batch = 4 * 4  # TINY: env.num_envs=4, collector.rollout_steps=4
    # total_frames not a multiple of the batch: the run collects whole batches up to it
    assert progress_total(recipe("run.max_iterations=null", "collector.total_frames=1000"), frames_per_batch) == 1008
    assert progress_total(recipe("run.max_iterations=5", "collector.total_frames=1000"), frames_per_batch) == 80
    assert progress_total(recipe("run.max_iterations=500", "collector.total_frames=40"), frames_per_batch) == 48
    bar = _progress_bar(recipe("run.max_iterations=5", "logging.progress_bar=true"), 0, frames_per_batch)
    try:
        assert bar.total == 80
    finally:
        bar.close()
    # the frames a real run collects are the bar's total
    run = train_tiny(tmp_path / "run", ["run.max_iterations=null", "collector.total_frames=20"])
    summary = json.loads((run / "summary.json").read_text())
    assert summary["frames"] == progress_total(recipe("run.max_iterations=null", "collector.total_frames=20"),
                                               frames_per_batch) == 32
    assert summary["stopped_because"] == "total_frames"


def test_library_modules_hold_no_argparse():
    """DESIGN §7: argparse lives in torchrl_crowd/_cli only (cli.py dispatches by hand)."""
    offenders = [str(path.relative_to(PACKAGE)) for path in PACKAGE.rglob("*.py")
                 if "_cli" not in path.relative_to(PACKAGE).parts
                 and re.search(r"^\s*(import argparse|from argparse)", path.read_text(), re.M)]
    assert offenders == []


def test_the_zoo_registry_imports_only_the_crowd_layer():
    """crowds.zoo reads the zoo; writing it (checkpoints, recipes, eval) is torchrl_crowd.zoo_export."""
    code = ("import sys, torchrl_crowd.crowds.zoo as zoo; zoo.list_zoo(); zoo.cards_table(); "
            "print(sorted(m for m in sys.modules if m.startswith('torchrl_crowd.')))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    loaded = eval(done.stdout.strip())  # a printed list of module names
    above = [m for m in loaded if not m.startswith(("torchrl_crowd.crowds", "torchrl_crowd.sim"))]
    assert above == []


def test_moved_names_still_import():
    from torchrl_crowd._cli import bench as bench_cli, demo as demo_cli, eval as eval_cli, render as render_cli
    from torchrl_crowd._cli import train as train_cli, zoo as zoo_cli
    from torchrl_crowd.bench import main as bench_main
    from torchrl_crowd.crowds import export_to_zoo
    from torchrl_crowd.crowds.zoo import evaluate_for_card, main as zoo_main
    from torchrl_crowd.demo import main as demo_main
    from torchrl_crowd.eval.runner import main as eval_main
    from torchrl_crowd.render.cli import main as render_main
    from torchrl_crowd.train import main as train_main
    from torchrl_crowd.zoo_export import evaluate_for_card as moved_evaluate, export_to_zoo as moved_export

    assert (bench_main, demo_main, eval_main, render_main, train_main, zoo_main) == (
        bench_cli.main, demo_cli.main, eval_cli.main, render_cli.main, train_cli.main, zoo_cli.main)
    assert export_to_zoo is moved_export and evaluate_for_card is moved_evaluate
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        from torchrl_crowd import train

        train.nope  # noqa: B018
