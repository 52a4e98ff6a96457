"""The shipped examples run end to end (tiny sizes)."""
from __future__ import annotations

import math
from pathlib import Path

import pytest
from _scripts import load_script

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name: str):
    return load_script(EXAMPLES / f"{name}.py")


TINY = ["--num-envs", "4", "--steps", "20", "--epochs", "2", "--minibatch", "40", "--n-rays", "8", "--cells", "16",
        "--n-humans", "3", "--time-limit", "1.0"]


def test_multiagent_ppo_example_trains_a_few_iterations(capsys):
    example = _load("multiagent_ppo_crowd")
    history = example.main(["--iterations", "3", *TINY])
    assert [row["iteration"] for row in history] == [0, 1, 2]
    # 1 s episodes in 20-step batches: every scene ends twice per batch
    assert all(row["episodes"] == 8 for row in history)
    for row in history:
        assert all(math.isfinite(row[k]) for k in ("episode_reward_mean", "loss_objective", "loss_critic"))
    assert capsys.readouterr().out.count("episode_reward_mean=") == 3


def test_multiagent_ppo_example_ippo_and_bad_flags():
    example = _load("multiagent_ppo_crowd")
    assert len(example.main(["--iterations", "1", "--ippo", *TINY])) == 1
    with pytest.raises(SystemExit):
        example.parse_args(["--iterations", "0"])
    with pytest.raises(SystemExit):
        example.parse_args(["--num-envs", "2", "--steps", "10", "--minibatch", "40"])
