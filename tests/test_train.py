"""The training recipe end to end: smoke learning, exact resume, stage 1 -> stage 2, clear errors."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch

from torchrl_crowd.hooks import Checkpointer
from torchrl_crowd.recipes import RecipeError, load_recipe
from torchrl_crowd.train import StageOneCritic, collect, episode_start_steps, episode_statistics, main, train

RECIPES = Path(__file__).resolve().parent.parent / "recipes" / "crowd"

# A tiny but complete configuration: latent codes, discriminator reward, PI-Lagrangian, stacked scans.
TINY = [
    "run.threads=1", "run.target_success=null", "env.num_envs=4", "env.n_rays=64", "env.compile_raycast=false",
    "model.n_stack=2",
    "model.pool_bins=16", "model.channels=[4,4]", "model.scan_out_dim=16", "model.hidden_size=16",
    "model.actor_hidden=[16]", "model.critic_hidden=[16]", "model.discriminator_hidden=[16]",
    "collector.rollout_steps=6", "optim.ppo_epochs=2", "optim.num_minibatches=2", "optim.sequence_length=null",
    "logging.progress_bar=false",
    "checkpoint.every=1",
]
TINY_PROPOSED = TINY + ["latent.n_codes=3", "lagrangian.mode=pi", "lagrangian.v_star=4.0", "optim.sequence_length=3"]


def _quiet(*_):
    pass


@pytest.mark.slow
def test_smoke_recipe_learns_to_reach_goals(tmp_path):
    recipe = load_recipe(RECIPES / "smoke.yaml", ["logging.progress_bar=false", "checkpoint.best_min_success=0.3"])
    summary = train(recipe, tmp_path, echo=_quiet)
    rows = list(csv.DictReader(open(tmp_path / "metrics.csv")))
    first_success = float(rows[0]["success_rate"] or 0.0)
    assert first_success < 0.3, "the untrained policy should rarely succeed"
    assert summary["success_rate"] >= 0.6, summary
    # the budget is in frames (no timed assertion: CI machines vary); ~20-60 s of training here
    assert summary["frames"] <= recipe.to_dict()["collector"]["total_frames"], summary
    print(f"smoke recipe: success {summary['success_rate']:.2f} after {summary['frames']} frames in {summary['wall_time_s']:.0f} s")
    # best.pt: the iteration of the highest windowed success at or above checkpoint.best_min_success
    best = summary["best"]
    eligible = [r for r in rows if float(r["episodes_finished"]) >= 20 and float(r["success_rate"]) >= 0.3]
    top = max(eligible, key=lambda r: float(r["success_rate"]))
    assert best["iteration"] == int(top["iteration"]) and best["success_rate"] == pytest.approx(float(top["success_rate"]))
    assert Checkpointer.load(best["path"])["iteration"] == best["iteration"]
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    for key in ("success_rate", "frames", "wall_time_s", "checkpoint"):
        assert key in on_disk
    assert Path(on_disk["checkpoint"]).is_file()
    assert (tmp_path / "recipe.yaml").is_file()
    assert load_recipe(tmp_path / "recipe.yaml").to_dict() == recipe.to_dict()


def _final_state(run_dir: Path) -> dict:
    return Checkpointer.load(run_dir / "checkpoints" / "last.pt")


def _assert_same_state(a: dict, b: dict):
    assert a["iteration"] == b["iteration"]
    for key, value in a["model"].items():
        assert torch.equal(value, b["model"][key]), key
    for opt in ("actor_optimizer", "critic_optimizer"):
        for pid, state in a[opt]["state"].items():
            for name, value in state.items():
                assert torch.equal(torch.as_tensor(value), torch.as_tensor(b[opt]["state"][pid][name])), (opt, pid, name)
    assert a["lagrangian"] == b["lagrangian"]
    assert (a["carry"] == b["carry"]).all()


@pytest.mark.parametrize("kind", ["rollout", "collector"])
def test_resume_continues_exactly(tmp_path, kind):
    k = 2
    args = TINY_PROPOSED + [f"collector.kind={kind}"]
    straight, interrupted = tmp_path / "straight", tmp_path / "interrupted"
    train(load_recipe(RECIPES / "smoke.yaml", args + [f"run.max_iterations={k + 1}"]), straight, echo=_quiet)
    train(load_recipe(RECIPES / "smoke.yaml", args + [f"run.max_iterations={k}"]), interrupted, echo=_quiet)
    resumed = load_recipe(RECIPES / "smoke.yaml", args + [f"run.max_iterations={k + 1}"])
    train(resumed, interrupted, resume=True, echo=_quiet)
    a, b = _final_state(straight), _final_state(interrupted)
    assert a["iteration"] == k + 1
    _assert_same_state(a, b)
    rows_a = list(csv.DictReader(open(straight / "metrics.csv")))
    rows_b = list(csv.DictReader(open(interrupted / "metrics.csv")))
    timing = {"wall_time_s", "collect_agent_steps_per_s", "update_agent_steps_per_s", "agent_steps_per_s"}
    strip = lambda rows: [{c: v for c, v in r.items() if c not in timing} for r in rows]  # noqa: E731
    assert strip(rows_a) == strip(rows_b)


def test_resume_refuses_a_different_method(tmp_path):
    train(load_recipe(RECIPES / "smoke.yaml", TINY + ["run.max_iterations=1"]), tmp_path, echo=_quiet)
    with pytest.raises(RecipeError, match=r"optim.ppo_epochs: 2 -> 3"):
        train(load_recipe(RECIPES / "smoke.yaml", TINY + ["optim.ppo_epochs=3"]), tmp_path, resume=True, echo=_quiet)
    with pytest.raises(RecipeError, match="already holds a run"):
        train(load_recipe(RECIPES / "smoke.yaml", TINY), tmp_path, echo=_quiet)


def test_resume_compares_a_templated_stage1_checkpoint_by_the_path_it_names():
    from torchrl_crowd.train import _check_resume_compatible

    recipe = RECIPES / "proposed_6c_pace.yaml"
    filled = load_recipe(recipe, ["lagrangian.stage1_checkpoint=runs/crowd/optimal_tp2-open_room-3h/checkpoints/last.pt"])
    template = load_recipe(recipe)  # runs/crowd/optimal_tp2-{env.scenario}-{env.n_humans}h/...
    assert "{env.scenario}" in template.lagrangian.stage1_checkpoint
    _check_resume_compatible(filled, template)
    _check_resume_compatible(template, filled)
    with pytest.raises(RecipeError, match=r"lagrangian.stage1_checkpoint: .*optimal_tp2-open_room-3h.* -> .*circle_cross"):
        _check_resume_compatible(filled, load_recipe(recipe, ["env.scenario=circle_cross"]))


def test_stage_one_critic_provides_v_star(tmp_path, capsys):
    stage1 = tmp_path / "optimal"
    train(load_recipe(RECIPES / "optimal.yaml", TINY + ["env.scenario=open_room", "env.n_humans=2", "run.max_iterations=1"]),
          stage1, echo=_quiet)
    # Stage 2 without the stage-1 checkpoint: a clear error telling which recipe to run first.
    missing = ["env.scenario=open_room", "env.n_humans=2", "run.max_iterations=1",
               f"lagrangian.stage1_checkpoint={tmp_path}/nowhere/last.pt"]
    rc = main(["proposed_3c", *TINY, *missing, "--out", str(tmp_path / "p3_missing")])
    assert rc == 2
    assert "recipes/crowd/optimal.yaml env.scenario=open_room env.n_humans=2" in capsys.readouterr().err
    # With it: V* is the stage-1 critic on the current states.
    stage2 = tmp_path / "p3"
    args = TINY + ["env.scenario=open_room", "env.n_humans=2", "run.max_iterations=2",
                   f"lagrangian.stage1_checkpoint={stage1}/checkpoints/last.pt", "lagrangian.constraint_states=all"]
    summary = train(load_recipe(RECIPES / "proposed_3c.yaml", args), stage2, echo=_quiet)
    rows = list(csv.DictReader(open(stage2 / "metrics.csv")))
    assert all(r["v_star"] not in ("", "nan") for r in rows)
    assert summary["lambda"] >= 0.0
    # A stage-1 run of another crowd size cannot value these states.
    wrong = TINY + ["env.scenario=open_room", "env.n_humans=3", "run.max_iterations=1",
                    f"lagrangian.stage1_checkpoint={stage1}/checkpoints/last.pt"]
    with pytest.raises(RecipeError, match="env.n_humans=2"):
        train(load_recipe(RECIPES / "proposed_3c.yaml", wrong), tmp_path / "p3_wrong", echo=_quiet)
    # Nor one trained with another reward cost: its values are of another reward.
    costlier = TINY + ["env.scenario=open_room", "env.n_humans=2", "run.max_iterations=1", "env.human_turn_penalty=0.5",
                       f"lagrangian.stage1_checkpoint={stage1}/checkpoints/last.pt"]
    with pytest.raises(RecipeError, match="env.human_turn_penalty=0.0"):
        train(load_recipe(RECIPES / "proposed_3c.yaml", costlier), tmp_path / "p3_costlier", echo=_quiet)


def test_no_ctde_and_torchrl_collector_run(tmp_path):
    common = TINY + ["env.n_humans=3", "run.max_iterations=1", "lagrangian.v_star=2.0", "optim.sequence_length=3"]
    no_ctde = train(load_recipe(RECIPES / "no_ctde.yaml", common + ["env.scenario=square_cross"]), tmp_path / "a", echo=_quiet)
    assert no_ctde["iterations"] == 1
    state = _final_state(tmp_path / "a")
    assert not any(k.startswith("critic.share_proj") for k in state["model"])  # per-agent critic
    via_collector = train(load_recipe(RECIPES / "fixed_lambda.yaml", common + ["collector.kind=collector"]),
                          tmp_path / "b", echo=_quiet)
    assert via_collector["frames"] == 4 * 6 and via_collector["lambda"] == 1.0


def test_bad_command_lines_exit_with_a_clear_message(tmp_path, capsys):
    assert main(["smoke", "env.n_humanz=3", "--out", str(tmp_path)]) == 2
    assert "did you mean 'env.n_humans'" in capsys.readouterr().err
    assert main(["no_such_recipe", "--out", str(tmp_path)]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["smoke", "--resume", "--out", str(tmp_path / "empty")]) == 2
    assert "--resume: no checkpoint" in capsys.readouterr().err
    assert main(["smoke", *TINY, "logging.backends=[csv,tensorbord]", "--out", str(tmp_path)]) == 2


def test_episode_statistics_counts_outcomes():
    from tensordict import TensorDict

    B, T, n = 1, 3, 2
    f = lambda *v: torch.tensor(v, dtype=torch.bool).view(B, T, n, 1)  # noqa: E731
    batch = TensorDict({
        "is_init": torch.tensor([True, False, False]).view(B, T, 1),
        "humans": {"done": f(0, 0, 0, 0, 1, 0)},
        "next": {"humans": {
            "done": f(0, 0, 1, 0, 1, 1),
            "reward": torch.tensor([1.0, 2.0, 10.0, 3.0, 0.0, -20.0]).view(B, T, n, 1),
            "info": {"reached_goal": f(0, 0, 1, 0, 0, 0), "collided": f(0, 0, 0, 0, 0, 1)},
        }},
    }, batch_size=[B, T])
    counts, running = episode_statistics(batch, torch.zeros(B, n, 1))
    assert counts["finished"] == 2 and counts["success"] == 1 and counts["collision"] == 1
    assert counts["return_sum"] == pytest.approx((1 + 10) + (2 + 3 - 20))


def test_episode_start_constraint_values_only_start_states(tmp_path):
    stage1 = tmp_path / "optimal"
    train(load_recipe(RECIPES / "optimal.yaml", TINY + ["env.scenario=open_room", "env.n_humans=2", "run.max_iterations=1"]),
          stage1, echo=_quiet)
    checkpoint = stage1 / "checkpoints" / "last.pt"
    args = TINY + ["env.scenario=open_room", "env.n_humans=2", f"lagrangian.stage1_checkpoint={checkpoint}",
                   "lagrangian.constraint_states=episode_start", "env.time_limit=30"]
    recipe = load_recipe(RECIPES / "proposed_3c.yaml", args + ["run.max_iterations=3"])
    # start_values (one encoder step from a zero state) equals the sequence pass at the start steps
    from torchrl_crowd.recipes import build_env, build_networks

    networks = build_networks(recipe)
    env = build_env(recipe, networks, seed=0)
    batch, _ = collect(env, networks.policy, env.reset(), 5)
    start = episode_start_steps(batch)
    assert start[:, 0].all() and not start[:, 1:].any()
    critic = StageOneCritic(checkpoint, recipe, torch.device("cpu"))
    torch.testing.assert_close(critic.start_values(batch, start), critic.values(batch)[start])
    # in training: λ moves on the iteration that holds the episode starts, then stays (no start, no error)
    summary = train(recipe, tmp_path / "p3", echo=_quiet)
    rows = list(csv.DictReader(open(tmp_path / "p3" / "metrics.csv")))
    assert rows[0]["v_star"] not in ("", "nan") and rows[1]["v_star"] in ("", "nan")
    assert float(rows[0]["lambda"]) != 1.0
    assert rows[1]["lambda"] == rows[2]["lambda"] == rows[0]["lambda"]
    assert summary["iterations"] == 3


def test_sigterm_mid_run_checkpoints_summarises_and_resumes(tmp_path):
    """kill -TERM during training: exit 143 after the iteration, summary 'interrupted', --resume continues."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "torchrl_crowd.cli", "train", str(RECIPES / "smoke.yaml"), *TINY,
           "collector.total_frames=100000", "checkpoint.every=1000", "--out", str(out)]
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parent.parent))
    process = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and not ((out / "metrics.csv").is_file() and
                                          len((out / "metrics.csv").read_text().splitlines()) >= 3):
        time.sleep(0.2)
    assert (out / ".lock").is_file()
    process.send_signal(signal.SIGTERM)
    output, _ = process.communicate(timeout=120)
    assert process.returncode == 143, output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stopped_because"] == "interrupted" and summary["signal"] == "SIGTERM"
    assert Checkpointer.load(out / "checkpoints" / "last.pt")["iteration"] == summary["iterations"] >= 2
    assert not (out / ".lock").exists()
    resumed = train(load_recipe(RECIPES / "smoke.yaml", TINY + [f"run.max_iterations={summary['iterations'] + 1}",
                                                                 "collector.total_frames=100000"]),
                    out, resume=True, echo=_quiet)
    assert resumed["iterations"] == summary["iterations"] + 1


def test_a_second_run_into_the_same_directory_is_refused(tmp_path):
    import os

    from torchrl_crowd.train import RunLock

    (tmp_path / ".lock").write_text(str(os.getppid()))  # a live process that is not us
    with pytest.raises(RecipeError, match=r"another run \(pid"):
        train(load_recipe(RECIPES / "smoke.yaml", TINY + ["run.max_iterations=1"]), tmp_path, echo=_quiet)
    (tmp_path / ".lock").write_text("999999999")  # stale: no such process
    with RunLock(tmp_path):
        assert (tmp_path / ".lock").read_text() == str(os.getpid())
    assert not (tmp_path / ".lock").exists()


def test_episode_return_constraint_compares_measured_returns(tmp_path):
    """constraint_states=episode_return: V_main is the window's mean measured return, V* stage 1's own."""
    from torchrl_crowd.train import stage1_episode_return

    stage1 = tmp_path / "optimal"
    common = ["env.scenario=open_room", "env.n_humans=2", "env.time_limit=1.5", "collector.rollout_steps=40",
              "optim.sequence_length=4"]
    train(load_recipe(RECIPES / "optimal.yaml", TINY + common + ["run.max_iterations=2"]), stage1, echo=_quiet)
    j_star = stage1_episode_return(stage1 / "checkpoints" / "last.pt")
    saved = torch.load(stage1 / "checkpoints" / "last.pt", weights_only=False)
    window = saved["window"]
    assert j_star == pytest.approx(sum(c["return_sum"] for c in window) / sum(c["finished"] for c in window))
    args = TINY + common + ["run.max_iterations=3", f"lagrangian.stage1_checkpoint={stage1}/checkpoints/last.pt",
                            "lagrangian.constraint_states=episode_return", "lagrangian.kp=0.0", "lagrangian.ki=0.5",
                            "lagrangian.lambda_init=1.0", "lagrangian.mode=pi"]
    train(load_recipe(RECIPES / "proposed_3c.yaml", args), tmp_path / "p3", echo=_quiet)
    rows = [r for r in csv.DictReader(open(tmp_path / "p3" / "metrics.csv")) if r["episode_return"] not in ("", "nan")]
    assert rows, "no episode finished in the stage-2 run"
    lam = 1.0
    # J* alone: the stage-1 networks are not built in this mode
    from torchrl_crowd.train import StageOneCritic

    j_only = StageOneCritic(stage1 / "checkpoints" / "last.pt", load_recipe(RECIPES / "proposed_3c.yaml", args),
                            torch.device("cpu"), critic=False)
    assert j_only.networks is None and j_only.episode_return == pytest.approx(j_star)
    with pytest.raises(RuntimeError, match="critic=False"):
        j_only.start_values(None, None)
    for row in rows:  # λ integrates 0.5 · (0.9 · J* − J) clamped to [0, lambda_max]: both sides are measured
        assert float(row["v_star"]) == pytest.approx(j_star, rel=1e-5)
        assert float(row["v_main"]) == pytest.approx(float(row["episode_return"]), rel=1e-5)
        lam = min(max(lam + 0.5 * (0.9 * j_star - float(row["episode_return"])), 0.0), 100.0)
        assert float(row["lambda"]) == pytest.approx(lam, rel=1e-4, abs=1e-6)


def test_an_env_setting_refused_at_build_time_writes_nothing(tmp_path):
    """env.kwargs are only judged by CrowdEnv itself: the run fails before recipe.yaml or a directory is left."""
    out = tmp_path / "run"
    with pytest.raises(RecipeError, match="env.kwargs.*bogus"):
        train(load_recipe(RECIPES / "smoke.yaml", TINY + ["env.kwargs={bogus: 1}"]), out, echo=_quiet)
    assert not out.exists()
