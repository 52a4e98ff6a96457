"""Table II runner: evaluate_robots, the tables and figure it writes, its recipe and the eval CLI."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest
import torch
import yaml

from torchrl_crowd.cli import main as cli_main
from torchrl_crowd.eval import evaluate_robot, proportion_ztest, summarize_navigation
from torchrl_crowd.eval.table2 import (
    DEFAULT_TABLE2_RECIPE, Table2Result, evaluate_robots, load_table2_recipe, pool_summaries,
)
from torchrl_crowd.recipes import RecipeError, load_recipe
from torchrl_crowd.robots import RobotPolicy
from torchrl_crowd.train import train

torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parent.parent

#: a DMCA robot of one PPO iteration on 16 rays: untrained-looking but a real checkpoint
TINY_ROBOT = ["run.max_iterations=1", "env.num_envs=2", "collector.rollout_steps=8", "env.n_rays=16",
              "logging.progress_bar=false", "optim.num_minibatches=1", "optim.ppo_epochs=1"]
SCENARIOS = [
    {"name": "sc_sfm_a", "scenario": "square_cross", "crowd": "sfm_a", "n_humans": 2},
    {"name": "cc_orca", "scenario": "circle_cross", "crowd": "orca", "n_humans": 2},
]
EPISODES, NUM_ENVS, SEED = 20, 10, 3


@pytest.fixture(scope="module")
def robot_runs(tmp_path_factory):
    """Two tiny trained robots (training seeds 0 and 1)."""
    runs = []
    for seed in (0, 1):
        run_dir = tmp_path_factory.mktemp(f"robot_s{seed}")
        train(load_recipe(ROOT / "recipes/robot/dmca_sfm_c.yaml", [*TINY_ROBOT, f"run.seed={seed}"]), run_dir,
              echo=lambda *_: None)
        runs.append(run_dir)
    return runs


def _write_recipe(path, **changes):
    recipe = {"table": "table2", "episodes": EPISODES, "num_envs": NUM_ENVS, "seed": SEED, "reference": "tiny",
              "robots": {}, "scenarios": SCENARIOS, "robustness": []}
    recipe.update(changes)
    path.write_text(yaml.safe_dump(recipe), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def table_run(robot_runs, tmp_path_factory):
    """The CLI on a 2-scenario, 20-episode recipe: one robot under two labels, plus it with two training seeds."""
    folder = tmp_path_factory.mktemp("table2")
    robots = {"tiny": str(robot_runs[0]), "tiny_again": str(robot_runs[0]),
              "tiny_seeds": [str(robot_runs[0]), str(robot_runs[1])]}
    recipe = _write_recipe(folder / "table2.yaml", robots=robots, robustness=[
        {"name": "sc_const_vel", "scenario": "square_cross", "crowd": "constant_velocity", "n_humans": 3}])
    out = folder / "out"
    assert cli_main(["eval", str(recipe), "--out", str(out)]) == 0
    return out


def _csv(path):
    with path.open(newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        return reader.fieldnames, list(reader)


def test_cli_writes_every_file_with_the_right_columns(table_run):
    for name in ("table2.csv", "table2.md", "table2.json", "table2_scenarios.png", "robustness.csv",
                 "robustness.md", "robustness.png"):
        assert (table_run / name).is_file() and (table_run / name).stat().st_size > 0, name
    columns, rows = _csv(table_run / "table2.csv")
    assert columns[:12] == ["robot", "seeds", "episodes", "successes", "SR", "SR_seed_std", "SR_STD",
                            "SR_STD_seed_std", "NT_mean", "NT_std", "collision_rate", "timeout_rate"]
    assert columns[12:] == ["SR_sc_sfm_a", "SR_sc_sfm_a_seed_std", "SR_cc_orca", "SR_cc_orca_seed_std",
                            "z_vs_tiny", "p_vs_tiny"]
    assert [row["robot"] for row in rows] == ["tiny", "tiny_again", "tiny_seeds"]
    assert [int(row["episodes"]) for row in rows] == [2 * EPISODES, 2 * EPISODES, 4 * EPISODES]
    assert rows[0]["z_vs_tiny"] == "" and rows[0]["SR_seed_std"] == ""  # not against itself; one seed
    for row in rows:
        rates = float(row["SR"]) + float(row["collision_rate"]) + float(row["timeout_rate"])
        assert rates == pytest.approx(1.0)
    columns, rows = _csv(table_run / "robustness.csv")
    assert "SR_sc_const_vel" in columns and len(rows) == 3
    markdown = (table_run / "table2.md").read_text(encoding="utf-8")
    assert f"{EPISODES} episodes" in markdown and f"env seed {SEED}" in markdown
    assert "| tiny_seeds (2 seeds) |" in markdown and "z vs tiny (p)" in markdown
    summary = json.loads((table_run / "table2.json").read_text(encoding="utf-8"))
    assert set(summary) >= {"table2", "robustness", "recipe", "seconds"}
    assert summary["table2"]["robots"]["tiny_seeds"]["seeds"] == 2


def test_per_scenario_success_rate_is_evaluate_robots(table_run, robot_runs):
    summary = json.loads((table_run / "table2.json").read_text(encoding="utf-8"))["table2"]
    policy = RobotPolicy.load(robot_runs[0])
    for entry in SCENARIOS:
        env = policy.make_env(scenario=entry["scenario"], crowd=entry["crowd"], n_humans=entry["n_humans"],
                              num_envs=NUM_ENVS, seed=SEED)
        torch.manual_seed(SEED)
        expected = evaluate_robot(env, policy, EPISODES)
        for label in ("tiny", "tiny_again"):  # the same robot under two labels faces the same episodes
            got = summary["robots"][label]["scenarios"][entry["name"]]["per_seed"][0]
            assert got["successes"] == expected.successes
            assert got["success_rate"] == pytest.approx(expected.success_rate)
            assert got["collision_rate"] == pytest.approx(expected.collision_rate)
        seeds = summary["robots"]["tiny_seeds"]["scenarios"][entry["name"]]["per_seed"]
        assert seeds[0]["successes"] == expected.successes  # its first seed is the same checkpoint


def test_ztest_is_proportion_ztest_on_pooled_counts(table_run):
    summary = json.loads((table_run / "table2.json").read_text(encoding="utf-8"))["table2"]
    robots = summary["robots"]

    def pooled(label):
        per_seed = [s for sc in robots[label]["scenarios"].values() for s in sc["per_seed"]]
        return sum(s["successes"] for s in per_seed), sum(s["episodes"] for s in per_seed)

    _, rows = _csv(table_run / "table2.csv")
    by_label = {row["robot"]: row for row in rows}
    for other in ("tiny_again", "tiny_seeds"):
        z, p = proportion_ztest(*pooled("tiny"), *pooled(other), alternative="larger")
        assert float(by_label[other]["z_vs_tiny"]) == pytest.approx(z)
        assert float(by_label[other]["p_vs_tiny"]) == pytest.approx(p)
        assert summary["ztest"]["tiny"][other]["z"] == pytest.approx(z)
        assert int(by_label[other]["successes"]) == pooled(other)[0]


def test_pool_summaries_is_summarize_navigation_of_the_union():
    generator = torch.Generator().manual_seed(0)
    parts, raw = [], []
    for n in (7, 12, 5):
        reached = torch.rand(n, generator=generator) < 0.7
        collided = ~reached & (torch.rand(n, generator=generator) < 0.5)
        times = torch.rand(n, generator=generator, dtype=torch.float64) * 10
        parts.append(summarize_navigation(reached, collided, times))
        raw.append((reached, collided, times))
    union = summarize_navigation(*(torch.cat(column) for column in zip(*raw)))
    pooled = pool_summaries(parts)
    for key, value in union.as_dict().items():
        assert getattr(pooled, key) == pytest.approx(value), key


def test_missing_robot_and_crowd_skip_or_raise(robot_runs, tmp_path):
    robots = {"tiny": str(robot_runs[0]), "ghost": str(tmp_path / "no_such_run")}
    scenarios = [SCENARIOS[0], {"name": "sc_p_rl", "scenario": "square_cross", "crowd": "p_rl/not_trained_yet",
                                "n_humans": 2}]
    lines = []
    result = evaluate_robots(robots, scenarios, episodes=4, num_envs=4, seed=0, progress=lines.append,
                             reference="ghost", missing="skip")
    assert isinstance(result, Table2Result)
    assert list(result.robots) == ["tiny"] and result.scenario_names == ["sc_sfm_a"]
    assert {(s["kind"], s["name"]) for s in result.skipped} == {("robot", "ghost"), ("scenario", "sc_p_rl")}
    skip_lines = [line for line in lines if "skip" in line]
    assert len(skip_lines) == 2 and any("p_rl/not_trained_yet" in line for line in skip_lines)
    files = result.write(tmp_path / "out")
    markdown = files[1].read_text(encoding="utf-8")
    assert "Skipped:" in markdown and "`ghost`" in markdown and "p_rl/not_trained_yet" in markdown
    assert "z_vs_ghost" not in result.columns()  # the reference was skipped: no test, no crash

    with pytest.raises(RecipeError, match="robots.ghost"):
        evaluate_robots(robots, scenarios[:1], episodes=4, num_envs=4, progress=None, missing="error")
    with pytest.raises(RecipeError, match=r"scenarios\[1\].crowd .*p_rl/not_trained_yet"):
        evaluate_robots({"tiny": str(robot_runs[0])}, scenarios, episodes=4, num_envs=4, progress=None)
    with pytest.raises(RecipeError, match="nothing left to evaluate"):
        evaluate_robots({"ghost": robots["ghost"]}, scenarios[:1], episodes=4, num_envs=4, progress=None,
                        missing="skip")


@pytest.mark.parametrize("changes, key", [
    ({"episods": 5}, "episods: unknown key; did you mean 'episodes'"),
    ({"episodes": "many"}, "episodes: expected an int"),
    ({"missing": "ignore"}, "missing: expected one of"),
    ({"reference": "nobody"}, "reference: 'nobody' is not a robot label"),
    ({"robots": {"a": 3}}, "robots.a: expected"),
    ({"scenarios": [{**SCENARIOS[0], "crowd": "orcaa"}]}, r"scenarios\[0\].crowd: crowd 'orcaa': unknown"),
    ({"scenarios": [{**SCENARIOS[0], "humans": 2}]}, r"scenarios\[0\].humans: unknown key"),
    ({"scenarios": [{**SCENARIOS[0], "n_humans": 0}]}, r"scenarios\[0\].n_humans: expected a positive int"),
    ({"robustness": [{**SCENARIOS[0], "scenario": "maze"}]}, r"robustness\[0\].scenario: unknown scenario 'maze'"),
    ({"scenarios": [SCENARIOS[0], SCENARIOS[0]]}, "scenarios: scenario names must be unique"),
    ({"scenarios": [{**SCENARIOS[1], "scenario_options": {"robot_start": "north"}}]},
     r"scenarios\[0\].scenario_options: circle_cross rejected .*unknown robot_start 'north'"),
    ({"scenarios": [{**SCENARIOS[1], "scenario_options": {"robot_begins": "south"}}]},
     r"scenarios\[0\].scenario_options: circle_cross rejected"),
    ({"scenarios": [{**SCENARIOS[1], "scenario_options": "south"}]}, r"scenarios\[0\].scenario_options: expected a mapping"),
])
def test_bad_recipe_raises_naming_the_key(tmp_path, changes, key):
    recipe = _write_recipe(tmp_path / "bad.yaml", **{"robots": {"tiny": "dmca/sfm_c"}, **changes})
    with pytest.raises(RecipeError, match=key):
        load_table2_recipe(recipe)


def test_overrides_and_defaults(tmp_path):
    recipe_path = _write_recipe(tmp_path / "r.yaml", robots={"tiny": "dmca/sfm_c"})
    recipe, _ = load_table2_recipe(recipe_path, ["episodes=7", "scenarios.1.n_humans=5", "robots.other=x/y",
                                                 "missing=skip"])
    assert recipe["episodes"] == 7 and recipe["scenarios"][1]["n_humans"] == 5 and recipe["missing"] == "skip"
    assert recipe["robots"] == {"tiny": "dmca/sfm_c", "other": "x/y"}
    assert recipe["threads"] == DEFAULT_TABLE2_RECIPE["threads"] and recipe["out"] == "runs/eval/table2"
    with pytest.raises(RecipeError, match="epsiodes: unknown key"):
        load_table2_recipe(recipe_path, ["epsiodes=7"])
    with pytest.raises(RecipeError, match=r"scenarios.5: no entry"):
        load_table2_recipe(recipe_path, ["scenarios.5.n_humans=5"])
    shipped, _ = load_table2_recipe(ROOT / "recipes/eval/table2.yaml")
    assert shipped["episodes"] == 500 and len(shipped["scenarios"]) == 7 and shipped["missing"] == "skip"
    assert {e["n_humans"] for e in shipped["scenarios"]} == {4}
    # the paper's circle crossing is CrowdNav's: the robot crosses from the south
    assert all(e.get("scenario_options") == {"robot_start": "south"}
               for e in shipped["scenarios"] if e["scenario"] == "circle_cross")


def test_scenario_options_reach_the_evaluated_env(robot_runs):
    from torchrl_crowd.eval.table2 import _evaluate_cell

    policy = RobotPolicy.load(robot_runs[0])
    entry = {"name": "cc", "scenario": "circle_cross", "crowd": "orca", "n_humans": 2,
             "scenario_options": {"robot_start": "south"}}
    seen = []
    original = policy.make_env

    def spy(**kwargs):
        env = original(**kwargs)
        seen.append((kwargs["scenario"], env.reset()["world", "position"][:, -1]))
        return env

    policy.make_env = spy
    summary, _ = _evaluate_cell(policy, entry, "orca", num_envs=4, seed=0, device="cpu", episodes=4, where="cc")
    scenario, robot_start = seen[0]
    assert scenario.robot_start == "south" and summary.episodes == 4
    assert torch.allclose(robot_start, torch.tensor([0.0, -3.2]).expand(4, 2), atol=1e-5)


def test_cli_bad_recipe_exits_2_with_one_line(tmp_path, capsys):
    bad = _write_recipe(tmp_path / "bad.yaml", robots={"tiny": "dmca/sfm_c"}, num_env=8)
    assert cli_main(["eval", str(bad), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "num_env: unknown key" in err
    assert cli_main(["eval", str(bad), "episodes=0", "--out", str(tmp_path / "x")]) == 2
    unknown_table = tmp_path / "t3.yaml"
    unknown_table.write_text("table: table3\n", encoding="utf-8")
    assert cli_main(["eval", str(unknown_table)]) == 2
    assert "table3" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_missing_robot_exits_2_with_error_and_writes_with_skip(robot_runs, tmp_path, capsys):
    robots = {"tiny": str(robot_runs[0]), "ghost": "dmca/not_trained"}
    recipe = _write_recipe(tmp_path / "r.yaml", robots=robots, scenarios=SCENARIOS[:1], episodes=4, num_envs=4,
                           missing="error")
    assert cli_main(["eval", str(recipe), "--out", str(tmp_path / "a")]) == 2
    assert "robots.ghost" in capsys.readouterr().err
    assert cli_main(["eval", str(recipe), "missing=skip", "--out", str(tmp_path / "b")]) == 0
    assert "skip robot ghost" in capsys.readouterr().out
    summary = json.loads((tmp_path / "b" / "table2.json").read_text(encoding="utf-8"))
    assert summary["table2"]["skipped"][0]["name"] == "ghost"
    assert not math.isnan(summary["table2"]["rows"][0]["SR"])


def test_crowd_that_does_not_fit_the_robot_names_scenario_and_robot(robot_runs):
    # the shipped crowds cast 720 rays; the tiny robot's env has 16
    scenarios = [{"name": "sc_proposed", "scenario": "square_cross", "crowd": "proposed_3c/square_cross",
                  "n_humans": 2}]
    with pytest.raises(RecipeError, match=r"scenarios\[0\] \(sc_proposed\) with robot 'tiny'.*n_rays"):
        evaluate_robots({"tiny": str(robot_runs[0])}, scenarios, episodes=2, num_envs=2, progress=None)


def test_a_scenario_beyond_its_capacity_is_refused_before_anything_runs():
    from torchrl_crowd.eval.table2 import validate_table2_recipe

    recipe = {"table": "table2", "robots": {"a": "dmca/sfm_c"},
              "scenarios": [{"name": "or", "scenario": "open_room", "crowd": "sfm_a", "n_humans": 4}]}
    with pytest.raises(RecipeError, match=r"scenarios\[0\].n_humans: .*at most 3 humans"):
        validate_table2_recipe(recipe)


def test_an_untrained_reference_is_a_robot_name_resolved_from_the_project_root(tmp_path):
    from torchrl_crowd.eval.table2 import _resolve_source

    source = _resolve_source(ROOT, "untrained:recipes/robot/dmca_sfm_c_steer.yaml")
    assert source == f"untrained:{ROOT / 'recipes/robot/dmca_sfm_c_steer.yaml'}"
    result = evaluate_robots({"untrained": source}, SCENARIOS[:1], episodes=10, num_envs=10, seed=SEED, progress=None)
    (summary,) = result.robots["untrained"].summaries["sc_sfm_a"]
    assert summary.episodes == 10 and 0.0 <= summary.success_rate <= 1.0
