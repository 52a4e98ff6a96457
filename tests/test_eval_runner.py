"""``torchrl-crowd eval``: one command writes the table and the figures; recipe errors are clear."""
from __future__ import annotations

import csv
from pathlib import Path

import matplotlib.image as mpimg
import pytest
import torch
import yaml
from _scripts import load_script

from torchrl_crowd.cli import main as cli_main
from torchrl_crowd.data import extract_interactions, load_trajectories
from torchrl_crowd.eval import evaluate_crowd, real_features
from torchrl_crowd.eval.runner import mean_walking_speed
from torchrl_crowd.eval.runner import load_eval_recipe
from torchrl_crowd.crowds import ConstantVelocity

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data"


def _recipe(tmp_path: Path, **changes) -> Path:
    recipe = {
        "data": {"root": str(DATA), "scenes": {"zara1": ["crowds_zara01.txt"]}},
        "replay": {"samples": 2},
        "models": {"rule_based": ["constant_velocity", "orca"], "learned": [], "learned_glob": "no_such_runs/*/last.pt"},
        "figures": {"samples": 2},
    }
    for key, value in changes.items():
        recipe[key] = value
    path = tmp_path / "recipe.yaml"
    path.write_text(yaml.safe_dump(recipe))
    return path


def test_eval_command_writes_table_and_figures(tmp_path, capsys):
    out = tmp_path / "out"
    assert cli_main(["eval", str(_recipe(tmp_path)), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "matches no checkpoint" in printed  # the optional glob is skipped with a note
    with (out / "table1.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert [row["model"] for row in rows] == ["real", "constant_velocity", "orca"]
    assert 0.5 < float(rows[0]["speed"]) < 2.0  # people walk at ~1.2 m/s
    for row in rows[1:]:
        assert float(row["ADE_mean"]) > 0 and float(row["FDE_mean"]) >= 0
        assert 0 < float(row["speed"]) < 2.0
        assert 0 <= float(row["nn_dist_intersection"]) <= 1 and float(row["winding_wasserstein"]) >= 0
    table = (out / "table1.md").read_text()
    assert "ADE2 [m]" in table and "| orca |" in table
    for figure in ("features.png", "trajectories.png", "episodes.png"):
        image = mpimg.imread(out / figure)
        assert image.shape[0] > 200 and image.shape[1] > 400
    assert (out / "summary.json").is_file()


def test_overrides_and_recipe_errors(tmp_path):
    recipe, root = load_eval_recipe(_recipe(tmp_path), ["replay.samples=3", "models.rule_based=[orca]"])
    assert recipe["replay"]["samples"] == 3 and recipe["models"]["rule_based"] == ["orca"]
    assert recipe["interactions"]["window_size"] == 3.5  # defaults filled in
    with pytest.raises(ValueError, match="unknown recipe key 'replay.sample'"):
        load_eval_recipe(_recipe(tmp_path), ["replay.sample=3"])
    with pytest.raises(ValueError, match="unknown key 'replay.seeds'"):
        load_eval_recipe(_recipe(tmp_path, replay={"seeds": 1}))
    with pytest.raises(ValueError, match="key.path=value"):
        load_eval_recipe(_recipe(tmp_path), ["replay.samples"])
    missing = _recipe(tmp_path, models={"rule_based": [], "learned": ["runs/crowd/none/checkpoints/last.pt"]})
    with pytest.raises(FileNotFoundError, match="learned checkpoint"):
        cli_main(["--traceback", "eval", str(missing), "--out", str(tmp_path / "x")])
    no_data = _recipe(tmp_path, data={"root": str(tmp_path / "nowhere"), "scenes": {"a": ["a.txt"]}})
    with pytest.raises(FileNotFoundError, match="data.root"):
        cli_main(["--traceback", "eval", str(no_data), "--out", str(tmp_path / "y")])
    with pytest.raises(ValueError, match="unknown crowd model"):
        cli_main(["--traceback", "eval", str(_recipe(tmp_path, models={"rule_based": ["orcaa"]})), "--out",
                  str(tmp_path / "z")])


def test_shipped_table1_recipe_reads():
    recipe, root = load_eval_recipe(ROOT / "recipes" / "eval" / "table1.yaml")
    assert root == ROOT
    assert recipe["data"]["root"] == "../shared/data/eth_ucy"
    assert sorted(recipe["data"]["scenes"]) == ["eth", "hotel", "univ", "zara1", "zara2"]
    assert recipe["replay"]["samples"] == 20
    assert set(recipe["models"]["rule_based"]) == {"sfm_a", "sfm_c", "orca", "pt_orca", "constant_velocity"}


def test_learned_crowds_act_deterministically_by_default(tmp_path):
    """The Table I protocol takes a learned policy's deterministic action (models.learned_kwargs.sample=false);
    the training-time sampling is one override away, and further LearnedCrowd.load options add to the default."""
    from torchrl_crowd.eval.runner import _load_models

    recipe, root = load_eval_recipe(_recipe(tmp_path, models={"rule_based": [], "learned": ["proposed_3c/open_room"]}))
    assert recipe["models"]["learned_kwargs"] == {"sample": False} and recipe["replay"]["num_threads"] == 1
    [(_, model)] = _load_models(recipe, root, "cpu")
    assert model.sample is False
    recipe, root = load_eval_recipe(_recipe(tmp_path, models={"rule_based": [], "learned": ["proposed_3c/open_room"]}),
                                    ["models.learned_kwargs.sample=true", "models.learned_kwargs.z=1"])
    [(_, model)] = _load_models(recipe, root, "cpu")
    assert model.sample is True and model.fixed_z.tolist() == 1
    recipe, _ = load_eval_recipe(_recipe(tmp_path, models={"rule_based": ["orca"], "learned_kwargs": {"z": 2}}))
    assert recipe["models"]["learned_kwargs"] == {"sample": False, "z": 2}


def test_evaluate_crowd_scores_against_the_real_features():
    episodes = extract_interactions(load_trajectories(DATA / "crowds_zara01.txt"))
    evaluation = evaluate_crowd(episodes, ConstantVelocity(), samples=2)
    assert evaluation.ade.numel() == int(episodes.active.sum())
    real = real_features(episodes)
    assert evaluation.features["nn_dist"].numel() == 2 * real["nn_dist"].numel()
    assert evaluation.features["winding"].numel() == 2 * real["winding"].numel()
    assert set(evaluation.distances) == {"nn_dist_wasserstein", "nn_dist_intersection", "winding_wasserstein",
                                         "winding_intersection"}
    row = evaluation.row()
    assert row["humans"] == evaluation.ade.numel() and row["runs"] == 2 * len(episodes)
    # constant velocity walks straight to the goal at v_pref, faster than the people (v_pref is a high quantile)
    real_speed = mean_walking_speed(episodes.positions, episodes.dt, episodes.valid, episodes.active)
    assert row["speed"] > 0.9 * real_speed


def test_feature_histograms_wrap_many_models_and_share_each_features_y_axis(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt
    import torch

    from torchrl_crowd.eval import figures

    saved = {}
    monkeypatch.setattr(figures, "_save_figure", lambda fig, path, title, title_size=None: saved.setdefault("fig", fig))
    real = {"nn_dist": torch.rand(50), "winding": torch.randn(40)}
    models = {f"m{i}": {"nn_dist": torch.rand(30) * (i + 1), "winding": torch.randn(30)} for i in range(9)}
    figures.plot_feature_histograms(real, models, tmp_path / "f.png", max_columns=4)
    fig = saved["fig"]
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert len(fig.axes) == 2 * 3 * 4 and len(visible) == 2 * 10  # 10 panels per feature on 3 rows of 4
    titles = [ax.get_title() for ax in visible]
    assert titles[:10] == ["real"] + [f"m{i}" for i in range(9)]
    for feature in range(2):
        tops = {ax.get_ylim()[1] for ax in visible[feature * 10:(feature + 1) * 10]}
        assert len(tops) == 1  # one y axis per feature across its wrapped rows
    plt.close(fig)
    with pytest.raises(ValueError, match="max_columns"):
        figures.plot_feature_histograms(real, models, tmp_path / "g.png", max_columns=0)


def test_table1_breakdown_splits_best_of_k_from_one_sample(tmp_path, capsys):
    """benchmarks/table1_breakdown.py: a deterministic model's best of k is its one sample (no spread);
    a model whose samples differ gains from the pick (ADE_k < ADE_1) and has a spread > 0."""
    module = load_script("benchmarks/table1_breakdown.py")
    table = tmp_path / "breakdown.md"
    assert module.main(["--recipe", str(_recipe(tmp_path, replay={"samples": 4})), "--rule-based", "orca", "pt_orca",
                        "--markdown", str(table), "--per-step", "2"]) == 0
    rows = {line.split("|")[1].strip(): [float(v) for v in line.split("|")[2:-1]]
            for line in table.read_text().splitlines()[2:]}
    ade_k, fde_k, ade_1, gain, spread, speed, orca_angle, ade_zara1 = rows["orca"]
    assert ade_k == pytest.approx(ade_1, abs=1e-3) and gain == pytest.approx(0.0, abs=1e-3) and spread == 0.0
    assert ade_zara1 == pytest.approx(ade_k, abs=1e-3)  # one scene: its column is the whole table's
    ade_k, _, ade_1, gain, spread, speed, pt_orca_angle, _ = rows["pt_orca"]
    assert ade_k < ade_1 and gain > 0 and spread > 0.01 and 0.3 < speed < 2.0
    assert 0.0 < orca_angle < 90.0 and 0.0 < pt_orca_angle < 90.0  # degrees off the line to the goal
    printed = capsys.readouterr().out
    assert "ADE4 zara1" in printed and "degrees off the line to their goal" in printed
    per_step = printed.split("after each data step")[1]
    orca = [line for line in per_step.splitlines() if line.startswith("| orca |")]
    assert len(orca) == 1  # the per-step table: orca's error after 0.4 and 0.8 s, drifting away
    first, second = (float(v) for v in orca[0].split("|")[2:4])
    assert 0.0 < first < second


def test_table1_breakdown_scores_each_code_alone(tmp_path):
    """--per-code: one row per code of a learned crowd, each a single deterministic sample (no spread)."""
    from torchrl_crowd.crowds import LearnedCrowd

    module = load_script("benchmarks/table1_breakdown.py")
    from torchrl_crowd.eval.runner import replay_options

    recipe, _ = load_eval_recipe(_recipe(tmp_path, replay={"samples": 3}))
    episodes = extract_interactions(load_trajectories(DATA / "crowds_zara01.txt"), max_episodes=4)
    crowd = LearnedCrowd.load("proposed_3c_pace/open_room", sample=False)
    rows = module.per_code_rows(episodes, [("pace", crowd), ("orca", ConstantVelocity())], replay_options(recipe))
    assert [row["model"] for row in rows] == ["pace z=0", "pace z=1", "pace z=2"]  # rule-based models have no code
    for row in rows:
        assert row["spread"] == 0.0 and row["ADE_k"] == pytest.approx(row["ADE_1"], abs=1e-6)
    assert len({round(row["ADE_k"], 4) for row in rows}) > 1  # the codes walk differently


def test_learned_models_are_labelled_by_run_directory_even_with_a_dot_in_its_name(tmp_path):
    import shutil

    from torchrl_crowd.eval.runner import _load_models

    run = tmp_path / "optimal_c0.5-open_room-3h"
    (run / "checkpoints").mkdir(parents=True)
    shutil.copy(ROOT / "torchrl_crowd" / "zoo" / "proposed_3c" / "open_room.pt", run / "checkpoints" / "last.pt")
    shutil.copy(ROOT / "torchrl_crowd" / "zoo" / "proposed_3c" / "open_room.pt", tmp_path / "v1.5.pt")
    recipe, root = load_eval_recipe(_recipe(tmp_path, models={
        "rule_based": [], "data_driven": [], "learned_glob": None,
        "learned": [str(run), str(run / "checkpoints" / "last.pt"), str(tmp_path / "v1.5.pt"), "proposed_3c/open_room"]}))
    labels = [label for label, _ in _load_models(recipe, root, "cpu")]
    # a directory as given, RUN_DIR/checkpoints/last.pt by RUN_DIR's name, a file by its stem, a zoo name as given
    assert labels == [str(run), "optimal_c0.5-open_room-3h", "v1.5", "proposed_3c/open_room"]


def test_solo_walk_measures_the_offset_from_the_start_goal_line(capsys):
    """benchmarks/solo_walk.py: a lone walker starts on its line and walks along it (the offset stays
    well below the walked distance), in every direction alike up to float rounding."""
    module = load_script("benchmarks/solo_walk.py")
    offsets, dt = module.lateral_offsets("proposed_3c_pace/open_room", distance=3.0, directions=4, seconds=1.0, z=1)
    assert offsets.shape == (4, 11) and dt == pytest.approx(0.1)
    assert offsets[:, 0].abs().max() < 1e-5 and offsets.abs().max() < 1.0
    torch.testing.assert_close(offsets, offsets[:1].expand_as(offsets), atol=1e-3, rtol=0)  # rotation-invariant
    assert module.main(["proposed_3c_pace/open_room", "--directions", "2"]) == 0
    printed = capsys.readouterr().out
    assert all(f"| proposed_3c_pace/open_room z={z} |" in printed for z in range(3))  # one row per code
