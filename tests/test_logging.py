"""Run loggers: CSV rows and header growth, resume truncation, clear errors for missing backends."""
from __future__ import annotations

import csv
import importlib.util

import pytest

from torchrl_crowd.logging import CSVLogger, LoggerError, RunLogger


def _rows(path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def test_csv_rows_and_late_columns(tmp_path):
    logger = RunLogger(tmp_path, backends=["csv"])
    logger.log(1, {"frames": 64, "loss": 0.5})
    logger.log(2, {"frames": 128, "loss": float("nan"), "success_rate": 0.25})
    logger.close()
    rows = _rows(tmp_path / "metrics.csv")
    assert [r["iteration"] for r in rows] == ["1", "2"]
    assert rows[0]["success_rate"] == "" and rows[1]["success_rate"] == "0.25"
    assert rows[1]["loss"] == ""  # NaN is written as an empty cell, not the string "nan"


def test_resume_drops_rows_after_the_checkpoint(tmp_path):
    path = tmp_path / "metrics.csv"
    logger = CSVLogger(path)
    for it in range(1, 6):
        logger.log(it, {"frames": it * 10})
    resumed = CSVLogger(path, resume_from_iteration=3)
    resumed.log(4, {"frames": 41})
    assert [(r["iteration"], r["frames"]) for r in _rows(path)] == [("1", "10"), ("2", "20"), ("3", "30"), ("4", "41")]


def test_unknown_backend_is_an_error(tmp_path):
    with pytest.raises(LoggerError, match="unknown backend"):
        RunLogger(tmp_path, backends=["csv", "mlflow"])


@pytest.mark.skipif(importlib.util.find_spec("tensorboard") is not None, reason="tensorboard is installed")
def test_tensorboard_without_the_package_says_how_to_fix(tmp_path):
    with pytest.raises(LoggerError, match="pip install tensorboard"):
        RunLogger(tmp_path, backends=["tensorboard"])


@pytest.mark.skipif(importlib.util.find_spec("wandb") is None, reason="wandb not installed")
def test_wandb_offline_writes_locally(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_SILENT", "true")
    logger = RunLogger(tmp_path, backends=["csv", "wandb"], wandb_mode="offline", config={"a": 1})
    logger.log(1, {"frames": 10})
    logger.close()
    assert (tmp_path / "wandb_run_id").is_file()
    assert any((tmp_path / "wandb").glob("offline-run-*"))


@pytest.mark.skipif(importlib.util.find_spec("tensorboard") is None, reason="tensorboard is not installed")
def test_tensorboard_backend_writes_event_files(tmp_path):
    logger = RunLogger(tmp_path, backends=["csv", "tensorboard"])
    logger.log(1, {"frames": 64, "success_rate": 0.5})
    logger.close()
    events = list((tmp_path / "tensorboard").glob("events.out.tfevents.*"))
    assert events and events[0].stat().st_size > 0


def test_resume_skips_a_torn_metrics_row_with_a_warning(tmp_path):
    from torchrl_crowd.logging import CSVLogger

    path = tmp_path / "metrics.csv"
    path.write_text("iteration,loss\n1,0.5\n2,0.4\n3,0.")  # killed while writing row 3
    (tmp_path / "torn.csv").write_text("iteration,loss\n1,0.5\nxx")
    with pytest.warns(UserWarning, match=r"torn.csv:3: unparsable metrics row 'xx'"):
        logger = CSVLogger(tmp_path / "torn.csv", resume_from_iteration=2)
    assert [row["iteration"] for row in logger.rows] == ["1"]
    logger = CSVLogger(path, resume_from_iteration=2)
    assert [row["iteration"] for row in logger.rows] == ["1", "2"]


def test_torchrl_loggers_get_grouped_names_and_the_csv_stays_flat(tmp_path):
    from torchrl.record.loggers import CSVLogger as TorchRLCSVLogger

    from torchrl_crowd.logging import grouped_name

    mirror = TorchRLCSVLogger(exp_name="mirror", log_dir=str(tmp_path / "mirror"))
    logger = RunLogger(tmp_path, backends=["csv"], config={"run": {"learner": "robot"}}, loggers=[mirror])
    logger.log(1, {"frames": 64, "success_rate": 0.5, "loss_objective": 0.25, "agent_steps_per_s": 10.0,
                   "v_star": float("nan")})
    logger.close()
    assert list(_rows(tmp_path / "metrics.csv")[0]) == ["iteration", "frames", "success_rate", "loss_objective",
                                                         "agent_steps_per_s", "v_star"]
    scalars = {p.relative_to(tmp_path / "mirror" / "mirror" / "scalars").with_suffix("").as_posix()
               for p in (tmp_path / "mirror").rglob("*.csv")}
    assert scalars == {"counters/frames", "collection/robot/success_rate", "train/robot/loss_objective",
                       "timers/agent_steps_per_s"}  # NaN ("not measured") is not logged
    assert grouped_name("lambda", "humans") == "train/humans/lambda"
    assert grouped_name("eval/success", "humans") == "eval/success"
    with pytest.raises(LoggerError, match="log_metrics"):
        RunLogger(tmp_path, loggers=[object()])
