"""Loaders of real pedestrian trajectories: units, the biwi_eth time-step fix, formats, frame rates, bad files,
and the loader options as eval-recipe keys."""
from __future__ import annotations

import csv
import json
import math
import re
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from torchrl_crowd.cli import main as cli_main
from torchrl_crowd.data import Trajectories, extract_interactions, load_trajectories, validate_loader_options
from torchrl_crowd.eval.runner import load_eval_recipe
from torchrl_crowd.recipes import RecipeError

DATA = Path(__file__).parent / "data"
SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "eth_ucy"


def test_zara01_mean_speed_matches_the_dataset():
    tracks = load_trajectories(DATA / "crowds_zara01.txt")
    assert tracks.dt == pytest.approx(0.4)
    assert tracks.num_people == 148
    assert float(tracks.mean_speeds().nanmean()) == pytest.approx(1.16, abs=0.02)


def test_biwi_eth_rows_are_two_thirds_of_a_second_apart():
    fixed = load_trajectories(DATA / "biwi_eth_excerpt.txt")
    assert fixed.dt == pytest.approx(2 / 3, rel=1e-12)  # 10 frame ids at 15 ids/s, not rounded
    assert float(fixed.mean_speeds().nanmean()) == pytest.approx(1.4, abs=0.1)
    # the defect the loader fixes: 0.4 s per row makes ETH walkers implausibly fast
    naive = load_trajectories(DATA / "biwi_eth_excerpt.txt", frame_rate=25.0)
    assert float(naive.mean_speeds().nanmean()) > 2.1


@pytest.mark.skipif(not (SHARED / "raw" / "all_data" / "biwi_eth.txt").is_file(),
                    reason="the full ETH/UCY set is not beside the project (../shared/data/eth_ucy); the excerpt test covers the fix")
def test_full_biwi_eth_and_its_obsmat_agree():
    sgan = load_trajectories(SHARED / "raw" / "all_data" / "biwi_eth.txt")
    obsmat = load_trajectories(SHARED / "eth_original" / "seq_eth" / "obsmat.txt", format="eth_obsmat")
    assert float(sgan.mean_speeds().nanmean()) == pytest.approx(1.43, abs=0.03)
    assert obsmat.dt == pytest.approx(0.4)
    assert float(obsmat.mean_speeds().nanmean()) == pytest.approx(1.43, abs=0.03)


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_dense_layout_and_presence(tmp_path):
    path = _write(tmp_path, "scene.txt", "0\t1\t0.0\t0.0\n10\t1\t0.4\t0.0\n10\t2\t5.0\t5.0\n20\t2\t5.0\t5.8\n")
    tracks = load_trajectories(path)
    assert tracks.positions.shape == (3, 2, 2)
    assert tracks.present.tolist() == [[True, False], [True, True], [False, True]]
    assert torch.isnan(tracks.positions[2, 0]).all()
    assert tracks.times.tolist() == pytest.approx([0.0, 0.4, 0.8])
    assert tracks.person_ids.tolist() == [1, 2]
    assert tracks.mean_speeds().tolist() == pytest.approx([1.0, 2.0])


def test_obsmat_columns_and_a_phase_shift_after_a_gap(tmp_path):
    # seq_eth style: 6 frame ids per 0.4 s; after a gap with nobody in view the grid restarts 3 ids later
    rows = []
    for frame, x in ((0, 0.0), (6, 0.5), (12, 1.0)):
        rows.append(f"{frame} 1 {x} 0.0 2.0 1.25 0.0 0.0")
    for frame, y in ((63, 0.0), (69, 0.6)):
        rows.append(f"{frame} 2 3.0 0.0 {y} 0.0 0.0 1.5")
    tracks = load_trajectories(_write(tmp_path, "obsmat.txt", "\n".join(rows) + "\n"), format="eth_obsmat")
    assert tracks.dt == pytest.approx(0.4)
    assert tracks.positions[0, 0].tolist() == pytest.approx([0.0, 2.0])  # pos_x, pos_y (pos_z dropped)
    assert tracks.mean_speeds().tolist() == pytest.approx([1.25, 1.5])


def test_csv_by_header_with_times_and_units(tmp_path):
    text = "t,person,px,py\n0.0,7,0,0\n0.5,7,100,0\n1.0,7,200,0\n"
    tracks = load_trajectories(_write(tmp_path, "walk.csv", text), format="csv",
                               columns={"id": "person", "time": "t", "x": "px", "y": "py"}, length_unit=0.01)
    assert tracks.dt == pytest.approx(0.5)
    assert tracks.mean_speeds().tolist() == pytest.approx([2.0])


def test_csv_by_index_with_frames(tmp_path):
    text = "3;0;0;0\n3;30;1.2;0\n"
    tracks = load_trajectories(_write(tmp_path, "walk.csv", text), format="csv",
                               columns={"id": 0, "frame": 1, "x": 2, "y": 3}, frame_rate=30.0, delimiter=";")
    assert tracks.dt == pytest.approx(1.0)
    assert tracks.mean_speeds().tolist() == pytest.approx([1.2])


def test_resample_interpolates_and_keeps_gaps():
    positions = torch.tensor([[[0.0, 0.0]], [[0.4, 0.0]], [[math.nan, math.nan]], [[1.2, 0.0]]])
    present = torch.tensor([[True], [True], [False], [True]])
    tracks = Trajectories(positions, present, torch.tensor([0.0, 0.4, 0.8, 1.2], dtype=torch.float64),
                          torch.tensor([1]), 0.4, "hand-made")
    fine = tracks.resample(0.2)
    assert fine.num_frames == 7
    assert fine.positions[1, 0].tolist() == pytest.approx([0.2, 0.0])
    assert fine.present[:, 0].tolist() == [True, True, True, False, False, False, True]


@pytest.mark.parametrize("text, match", [
    ("0\t1\t0.0\n", r"bad\.txt:1: expected 4"),
    ("0\t1\t0.0\t0.0\n10\t1\tabc\t0.0\n", r"bad\.txt:2: non-numeric"),
    ("0\t1\t0.0\t0.0\n10\t1\tnan\t0.0\n", r"bad\.txt:2: NaN"),
    ("0\t1\t0.0\t0.0\n0\t1\t1.0\t0.0\n10\t1\t2.0\t0.0\n", r"two rows"),
    ("\n\n", r"no observations"),
])
def test_malformed_files_name_file_and_line(tmp_path, text, match):
    with pytest.raises(ValueError, match=match):
        load_trajectories(_write(tmp_path, "bad.txt", text))


def test_bad_arguments_fail_clearly(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such file"):
        load_trajectories(tmp_path / "missing.txt")
    path = _write(tmp_path, "walk.csv", "id,frame,x,y\n1,0,0,0\n1,1,1,0\n")
    with pytest.raises(ValueError, match="unknown format"):
        load_trajectories(path, format="parquet")
    with pytest.raises(ValueError, match="frame_rate"):
        load_trajectories(path, format="csv")
    with pytest.raises(ValueError, match="frame_rate must be a positive"):
        load_trajectories(path, format="csv", frame_rate=-1.0)
    with pytest.raises(ValueError, match=r"lacks column.*data\.columns"):
        load_trajectories(path, format="csv", frame_rate=1.0, columns={"id": "pid", "frame": "frame", "x": "x", "y": "y"})
    off_grid = _write(tmp_path, "jitter.txt", "0\t1\t0\t0\n10\t1\t1\t0\n20\t1\t2\t0\n25\t2\t0\t0\n35\t2\t1\t0\n")
    with pytest.raises(ValueError, match=r"jitter\.txt:4: frame id 25 \(1\.0000 s\) lies 0\.50 steps off .*step 10 frame ids = 0\.4 s"):
        load_trajectories(off_grid)


# ---------------------------------------------------------------------------------------------
# any frame rate, any length

RATES = [30000 / 1001, 29.97, 30.0, 60000 / 1001, 59.94, 24000 / 1001, 24.0, 15.0, 25.0, 10.0, 12.5, 50.0]
N_FRAMES = 2000


def _walkers(n_frames: int = N_FRAMES) -> list[tuple[int, int, int, float, float]]:
    """Three people as ``(id, first frame, last frame, x0, speed along x in m per frame)``: one for the whole
    recording, two that come and go (the third after a stretch with nobody in view but person 1)."""
    return [(1, 0, n_frames - 1, 0.0, 0.04), (2, 100, 900, 5.0, -0.03), (3, 1300, n_frames - 1, -2.0, 0.05)]


def _rows(n_frames: int = N_FRAMES):
    """``(id, frame, x, y)`` rows, frame-major like the ETH/UCY files."""
    rows = []
    for frame in range(n_frames):
        for person, first, last, x0, speed in _walkers(n_frames):
            if first <= frame <= last:
                rows.append((person, frame, x0 + speed * (frame - first), 0.5 * person))
    return rows


@pytest.mark.parametrize("rate", RATES)
def test_long_tracks_load_at_any_frame_rate(tmp_path, rate):
    # frame ids 10 apart like the Social-GAN files, at 10 * rate ids per second
    text = "".join(f"{frame * 10}\t{person}\t{x:.6f}\t{y:.6f}\n" for person, frame, x, y in _rows())
    tracks = load_trajectories(_write(tmp_path, "long.txt", text), frame_rate=10 * rate)
    assert tracks.dt == pytest.approx(1 / rate, rel=1e-12)
    assert tracks.num_frames == N_FRAMES
    assert tracks.present.sum(0).tolist() == [N_FRAMES, 801, N_FRAMES - 1300]
    assert tracks.times[-1].item() == pytest.approx((N_FRAMES - 1) / rate, rel=1e-12)
    speeds = [abs(speed) * rate for *_, speed in _walkers()]
    assert tracks.mean_speeds().tolist() == pytest.approx(speeds, rel=1e-4)


@pytest.mark.parametrize("rate", RATES)
@pytest.mark.parametrize("decimals", [6, 4, 3])
def test_long_tracks_with_rounded_time_stamps_load(tmp_path, rate, decimals):
    # a time column in seconds, printed with few decimals: the step is fitted, each row lands on its own frame
    lines = ["ped,t,px,py"] + [f"{person},{frame / rate:.{decimals}f},{x:.5f},{y:.5f}" for person, frame, x, y in _rows()]
    tracks = load_trajectories(_write(tmp_path, "long.csv", "\n".join(lines) + "\n"), format="csv",
                               columns={"id": "ped", "time": "t", "x": "px", "y": "py"})
    assert tracks.dt == pytest.approx(1 / rate, rel=1e-5)
    assert tracks.num_frames == N_FRAMES
    assert tracks.present.sum(0).tolist() == [N_FRAMES, 801, N_FRAMES - 1300]
    # person 1's x grows by 0.04 m per frame: every row sits on its own grid frame
    assert tracks.positions[:, 0, 0].tolist() == pytest.approx([0.04 * frame for frame in range(N_FRAMES)], abs=1e-4)


def test_an_off_grid_time_names_file_line_value_and_grid(tmp_path):
    rate = 30000 / 1001
    lines = ["ped,t,px,py"] + [f"{person},{frame / rate:.6f},{x:.5f},{y:.5f}" for person, frame, x, y in _rows()]
    bad_line = 1500
    person, frame = lines[bad_line - 1].split(",")[:2]
    shifted = float(frame) + 0.3 / rate  # 0.3 of a step late
    lines[bad_line - 1] = ",".join([person, f"{shifted:.6f}"] + lines[bad_line - 1].split(",")[2:])
    path = _write(tmp_path, "late.csv", "\n".join(lines) + "\n")
    with pytest.raises(ValueError) as error:
        load_trajectories(path, format="csv", columns={"id": "ped", "time": "t", "x": "px", "y": "py"})
    message = str(error.value)
    assert message.startswith(f"{path}:{bad_line}: time {shifted:.6f} s lies 0.30 steps off")
    assert "step 0.0333667 s" in message and "1 of " in message and "mistyped" in message


@pytest.mark.parametrize("stray", [10_000_000_000, 100_000_000])
def test_a_stray_frame_id_is_refused_before_allocating(tmp_path, stray):
    text = "".join(f"{frame}\t1\t{0.04 * frame:.3f}\t0.0\n" for frame in range(0, 210, 10)) + f"{stray}\t2\t1.0\t1.0\n"
    path = _write(tmp_path, "stray.txt", text)
    tracemalloc.start()
    started = time.perf_counter()
    try:
        with pytest.raises(ValueError, match=r"stray\.txt: refusing a time grid of [\d,]+ rows .* for 22 distinct time "
                                             r"stamps.*between line 21 \(frame id 200 .* and line 22 \(frame id "):
            load_trajectories(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20 * 2**20  # refused before the [T, P, 2] grid is allocated (the old loader asked for 29.8 GiB)
    assert time.perf_counter() - started < 5.0


def test_a_real_pause_in_a_recording_is_not_refused(tmp_path):
    # 100 frames, nobody in view for 900 frames, 100 more: the grid is sparse but not absurd
    frames = list(range(100)) + list(range(1000, 1100))
    text = "".join(f"{frame * 10}\t{1 if frame < 100 else 2}\t{0.04 * (frame % 1000):.3f}\t0.0\n" for frame in frames)
    tracks = load_trajectories(_write(tmp_path, "pause.txt", text))
    assert tracks.num_frames == 1100 and int(tracks.present.sum()) == 200


def test_a_binary_file_and_a_folder_fail_clearly(tmp_path):
    path = tmp_path / "scene.txt"
    path.write_bytes(b"0\t1\t0.0\t0.0\n10\t1\t\xff\xfe\x00\x01\n")
    with pytest.raises(ValueError, match=r"scene\.txt:2: not UTF-8 text"):
        load_trajectories(path)
    with pytest.raises(FileNotFoundError, match="is a folder"):
        load_trajectories(tmp_path)


@pytest.mark.parametrize("options, match", [
    (dict(format="csv", frame_rate=True), r"load_trajectories: frame_rate must be a positive number"),
    (dict(format="csv", frame_rate=30.0, length_unit=-0.01), r"length_unit must be a positive number"),
    (dict(format="sgan", columns={"id": 0}), r"columns applies to format 'csv' only"),
    (dict(format="sgan", delimiter=";"), r"delimiter applies to format 'csv' only"),
    (dict(format="csv", frame_rate=30.0, delimiter=";;"), r"delimiter must be one character"),
    (dict(format="csv", frame_rate=30.0, columns={"id": "a", "frame": 1, "x": "c", "y": "d"}), r"not a mix"),
    (dict(format="csv", frame_rate=30.0, columns={"id": "a", "frame": "b", "x": "c"}), r"must map \['y'\] too"),
    (dict(format="csv", columns={"id": "a", "time": "b", "frame": "e", "x": "c", "y": "d"}), r"exactly one of"),
    (dict(format="csv", columns={"id": "a", "stamp": "b", "x": "c", "y": "d"}), r"unknown role\(s\) \['stamp'\]"),
    (dict(format="csv", frame_rate=30.0, columns={"id": "a", "frame": True, "x": "c", "y": "d"}), r"columns\.frame must be"),
    (dict(format="csv", frame_rate=30.0, columns={"id": "a", "time": "b", "x": "c", "y": "d"}), r"drop frame_rate"),
    (dict(format="csv"), r"a csv 'frame' column needs the frame ids per second"),
])
def test_loader_options_are_checked_before_reading(options, match):
    with pytest.raises(ValueError, match=match):
        validate_loader_options(**options)
    # the same check names the eval-recipe key
    recipe_match = match.replace("load_trajectories: ", "")
    with pytest.raises(RecipeError, match=r"data\." if "load_trajectories" not in match else r"data\.frame_rate"):
        validate_loader_options(**options, key_prefix="data.", error=RecipeError)
    with pytest.raises(ValueError, match=recipe_match):
        validate_loader_options(**options, key_prefix="data.", error=RecipeError)


def test_csv_read_errors_name_the_recipe_key_to_set(tmp_path):
    path = _write(tmp_path, "walk.csv", "ped;t;px;py\n1;0.0;0;0\n1;0.5;50;0\n")
    columns = {"id": "ped", "time": "t", "x": "px", "y": "py"}
    with pytest.raises(ValueError, match=r"walk\.csv:1: the header \['ped;t;px;py'\] lacks .*read with delimiter "
                                         r"','.*data\.delimiter"):
        load_trajectories(path, format="csv", columns=columns, delimiter=",")
    with pytest.raises(ValueError, match=r"walk\.csv:1: non-numeric .*map them by header name with columns= "
                                         r"\(eval recipe: data\.columns\)"):
        load_trajectories(path, format="csv", columns={"id": 0, "time": 1, "x": 2, "y": 3})
    assert load_trajectories(path, format="csv", columns=columns).mean_speeds().tolist() == pytest.approx([100.0])


# ---------------------------------------------------------------------------------------------
# the loader options through an eval recipe

def _zara_as_centimetre_csv(path: Path) -> Path:
    """tests/data/crowds_zara01.txt rewritten as ``ped;t;px;py`` with times in seconds and positions in cm."""
    rows = np.loadtxt(DATA / "crowds_zara01.txt")
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle, delimiter=";")
        writer.writerow(["ped", "t", "px", "py"])
        for frame, person, x, y in rows:
            writer.writerow([int(person), f"{frame / 25:.2f}", f"{x * 100:.4f}", f"{y * 100:.4f}"])
    return path


def test_a_centimetre_csv_is_evaluated_through_the_eval_recipe(tmp_path, capsys):
    _zara_as_centimetre_csv(tmp_path / "zara_cm.csv")
    recipe = {
        "data": {"root": str(tmp_path), "format": "csv", "scenes": {"zara1": ["zara_cm.csv"]},
                 "columns": {"id": "ped", "time": "t", "x": "px", "y": "py"}, "delimiter": ";", "length_unit": 0.01},
        "interactions": {"verbose": True},
        "replay": {"samples": 1},
        "models": {"rule_based": ["constant_velocity"], "learned": [], "learned_glob": None},
        "figures": {"samples": 1},
    }
    recipe_path = tmp_path / "recipe.yaml"
    recipe_path.write_text(yaml.safe_dump(recipe))
    out = tmp_path / "out"
    assert cli_main(["eval", str(recipe_path), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    reference = extract_interactions(load_trajectories(DATA / "crowds_zara01.txt"))
    assert f"extract_interactions: zara1 (zara_cm.csv): {len(reference)} episodes from " in printed  # verbose
    assert f"eval: {reference.summary()} from ['zara1']" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["episodes"] == len(reference) and summary["config"]["data"]["length_unit"] == 0.01
    with (out / "table1.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert [row["model"] for row in rows] == ["real", "constant_velocity"]
    assert 0.5 < float(rows[0]["speed"]) < 2.0  # metres per second: the cm were converted


def test_eval_recipe_data_keys_are_checked_before_anything_is_written(tmp_path, capsys):
    recipe = {"data": {"root": str(DATA), "scenes": {"zara1": ["crowds_zara01.txt"]}},
              "models": {"rule_based": ["constant_velocity"], "learned": [], "learned_glob": None}}
    recipe_path = tmp_path / "recipe.yaml"
    recipe_path.write_text(yaml.safe_dump(recipe))
    for override, match in [
        ("data.columns={id: ped, time: t, x: px, y: py}", r"data\.columns applies to format 'csv' only"),
        ("data.delimiter=;", r"data\.delimiter applies to format 'csv' only"),
        ("data.length_unit=0", r"data\.length_unit must be a positive number"),
        ("data.frame_rate=-25", r"data\.frame_rate must be a positive number"),
        ("data.format=parquet", r"data\.format: unknown format 'parquet'"),
        ("data.scenes={zara1: 3}", r"data\.scenes\.zara1 must be a file or a list of files"),
    ]:
        with pytest.raises(RecipeError, match=match):
            load_eval_recipe(recipe_path, [override])
        assert cli_main(["eval", str(recipe_path), "--out", str(tmp_path / "out"), override]) == 2
        assert re.search(match, capsys.readouterr().err)  # one line naming the key, exit status 2
        assert not (tmp_path / "out").exists()
    recipe_csv, _ = load_eval_recipe(recipe_path, ["data.format=csv", "data.frame_rate=25", 'data.delimiter="\\t"',
                                                   "data.columns={id: 1, frame: 0, x: 2, y: 3}"])
    assert recipe_csv["data"]["columns"] == {"id": 1, "frame": 0, "x": 2, "y": 3} and recipe_csv["data"]["delimiter"] == "\t"
