"""docs/gen_training_curves.py: seed bands (mean ± std over runs of one arm) and the per-seed summary table."""
from __future__ import annotations

import csv
from pathlib import Path

import pytest
from _scripts import load_script

SCRIPT = Path(__file__).resolve().parent.parent / "docs" / "gen_training_curves.py"


def _module():
    return load_script(SCRIPT)


def _run(directory: Path, success: list[float], frames_step: int = 2048) -> Path:
    directory.mkdir(parents=True)
    with open(directory / "metrics.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=["frames", "success_rate", "lambda"])
        writer.writeheader()
        for row, value in enumerate(success):
            writer.writerow({"frames": (row + 1) * frames_step, "success_rate": value, "lambda": 2.0 + row})
    return directory


def test_seed_band_is_the_mean_and_sample_std_over_the_rows_all_runs_reached(tmp_path):
    module = _module()
    a = module.read_metrics(_run(tmp_path / "a", [0.2, 0.4, 0.9]))
    b = module.read_metrics(_run(tmp_path / "b", [0.4, 0.8]))
    frames, mean, std = module.seed_band([a, b], "success_rate")
    assert frames == [2048.0, 4096.0]
    assert mean == pytest.approx([0.3, 0.6])
    assert std == pytest.approx([2 ** 0.5 * 0.1, 2 ** 0.5 * 0.2])
    c = module.read_metrics(_run(tmp_path / "c", [0.1, 0.2], frames_step=1024))
    with pytest.raises(ValueError, match="same frames"):
        module.seed_band([a, c], "success_rate")


def test_main_draws_the_figure_and_prints_one_summary_row_per_seed(tmp_path, capsys):
    module = _module()
    a = _run(tmp_path / "a", [0.5, 0.95, 0.97])
    b = _run(tmp_path / "b", [0.1, 0.2, 0.3])
    out = tmp_path / "curves.png"
    assert module.main(["--panels", "success_rate,lambda", str(out), f"arm={a},{b}"]) == 0
    assert out.is_file() and out.stat().st_size > 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| arm |")]
    assert len(rows) == 2
    assert "4,096" in rows[0] and rows[1].endswith("| never |")  # first frames at success >= 0.9
    # the default panels need discriminator_accuracy, which these runs did not log
    assert module.main([str(out), f"arm={a}"]) == 2
