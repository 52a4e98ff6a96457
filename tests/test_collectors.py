"""Collection in worker processes (``collector.kind=multi_sync``) and on a local Ray cluster (``ray``).

One two-worker ``MultiSyncCollector`` serves the whole module (each start spawns fresh interpreters). Its
batches are compared with the in-process loop run on each worker's share of the envs, seeded as the worker
seeds itself: equal, so keys, shapes and episode statistics are the in-process ones by construction.
"""
from __future__ import annotations

import csv
import math
import os
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDictBase

from torchrl_crowd.collectors import WorkerEnv, make_worker_collection, ray_available, worker_seed
from torchrl_crowd.hooks import Checkpointer
from torchrl_crowd.recipes import RecipeError, load_recipe
from torchrl_crowd.train import build_crowd_learner, collect, episode_statistics, train

SMOKE = Path(__file__).resolve().parent.parent / "recipes" / "crowd" / "smoke.yaml"
T = 6
# 4 envs, 2 humans, 64 rays, 3 codes; episodes time out after 4 steps, so every batch ends some of them
TINY = [
    "run.threads=1", "run.target_success=null", "env.num_envs=4", "env.n_rays=64", "env.compile_raycast=false",
    "env.time_limit=0.4", "model.n_stack=2", "model.pool_bins=16", "model.channels=[4,4]", "model.scan_out_dim=16",
    "model.hidden_size=16", "model.actor_hidden=[16]", "model.critic_hidden=[16]", "model.discriminator_hidden=[16]",
    f"collector.rollout_steps={T}", "optim.ppo_epochs=1", "optim.num_minibatches=2", "optim.sequence_length=3",
    "latent.n_codes=3", "lagrangian.mode=pi", "lagrangian.v_star=4.0", "logging.progress_bar=false",
    "checkpoint.every=1",
]
WORKERS = 2


def _recipe(*extra: str):
    return load_recipe(SMOKE, TINY + [*extra])


def _learner(recipe):
    torch.manual_seed(recipe.run.seed)
    return build_crowd_learner(recipe, torch.device("cpu"), recipe.run.seed)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as handle:  # a zombie has exited: state "Z"
            return handle.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _wait_gone(pids, timeout: float = 20.0) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.2)
    return [p for p in pids if _alive(p)]


@pytest.fixture(scope="module")
def multi_sync():
    recipe = _recipe("collector.kind=multi_sync", f"collector.num_workers={WORKERS}")
    learner = _learner(recipe)
    collection = make_worker_collection(recipe, learner.networks.policy)
    try:
        batches = [next(collection), next(collection)]
        yield {"recipe": recipe, "learner": learner, "collection": collection, "batches": batches}
    finally:
        collection.shutdown()


def _inline_share(recipe, learner, worker: int) -> list:
    """Two in-process batches of worker ``worker``'s envs, seeded as that worker seeds itself."""
    env = WorkerEnv(recipe.to_dict(), worker, WORKERS)()  # also seeds the global generator as the worker does
    carry, batches = env.reset(), []
    for _ in range(2):
        batch, carry = collect(env, learner.networks.policy, carry, T)
        batches.append(batch)
    return batches


def test_multi_sync_batches_equal_the_in_process_loop(multi_sync):
    recipe, learner = multi_sync["recipe"], multi_sync["learner"]
    per = recipe.env.num_envs // WORKERS
    shares = [_inline_share(recipe, learner, w) for w in range(WORKERS)]
    running = {"multi": torch.zeros(recipe.env.num_envs, 2, 1), "inline": torch.zeros(recipe.env.num_envs, 2, 1)}
    finished = 0.0
    for i, batch in enumerate(multi_sync["batches"]):
        inline = torch.cat([shares[w][i] for w in range(WORKERS)], dim=0)
        assert batch.batch_size == inline.batch_size == torch.Size([recipe.env.num_envs, T])
        assert set(batch.keys(True, True)) == set(inline.keys(True, True))
        for key in inline.keys(True, True):
            assert batch.get(key).dtype == inline.get(key).dtype, key
            assert torch.equal(batch.get(key), inline.get(key)), key
        for w in range(WORKERS):  # worker w's rows are its own envs, in worker order
            assert torch.equal(batch[w * per:(w + 1) * per].get(("humans", "action")), shares[w][i].get(("humans", "action")))
        stats_multi, running["multi"] = episode_statistics(batch, running["multi"])
        stats_inline, running["inline"] = episode_statistics(inline, running["inline"])
        assert stats_multi == stats_inline
        finished += stats_multi["finished"]
    assert finished > 0, "the tiny recipe's episodes should end inside the batches"
    # the workers seed their envs apart: different scenes, different codes
    first = multi_sync["batches"][0]
    assert not torch.equal(first[:per].get(("humans", "info", "goal")), first[per:].get(("humans", "info", "goal")))
    assert worker_seed(recipe.run.seed, 0) == recipe.run.seed


def test_recurrent_state_survives_across_batches(multi_sync):
    first, second = multi_sync["batches"]
    hidden_out = first.get(("next", "humans", "rnn_hidden"))[:, -1]
    hidden_in = second.get(("humans", "rnn_hidden"))[:, 0]
    assert hidden_out.abs().sum() > 0
    assert torch.equal(hidden_in, hidden_out)  # the carried TensorDict of each worker kept its GRU state
    assert torch.equal(second.get(("humans", "observation", "state"))[:, 0],
                       first.get(("next", "humans", "observation", "state"))[:, -1])


def test_weights_reach_the_workers(multi_sync):
    collection, actor = multi_sync["collection"], multi_sync["learner"].networks.actor
    saved = {k: v.clone() for k, v in actor.state_dict().items()}
    loc_before = multi_sync["batches"][1].get(("humans", "loc"))
    assert loc_before.flatten(0, -2).std(0).min() > 0  # the trained-from-scratch policy varies with its input
    with torch.no_grad():
        for param in actor.parameters():
            param.zero_()  # a constant policy: every mean action is the one of a zero output
    try:
        loc = next(collection).get(("humans", "loc"))
    finally:
        actor.load_state_dict(saved)
    assert torch.allclose(loc, loc[:1, :1, :1].expand_as(loc)), "the workers still act with the old weights"
    loc_after = next(collection).get(("humans", "loc"))
    assert loc_after.flatten(0, -2).std(0).min() > 0  # restored weights reach them as well


NEEDS_RAY = pytest.mark.skipif(not ray_available(),
                               reason="collector.kind=ray needs Ray: pip install 'torchrl_crowd[distributed]'")


@pytest.mark.parametrize("kind", ["multi_sync", pytest.param("ray", marks=NEEDS_RAY)])
def test_overlap_collects_the_next_batch_with_the_weights_before_the_update(multi_sync, kind):
    """``collector.overlap``: batch k + 1 is collected during the learner's update and acts with the weights from
    before it; a change of the learner's weights reaches the batch after that, never the one in flight."""
    extra = ["collector.ray.num_cpus_per_worker=0.5"] if kind == "ray" else []
    recipe = _recipe(f"collector.kind={kind}", f"collector.num_workers={WORKERS}", "collector.overlap=true", *extra)
    learner = _learner(recipe)  # the same seed: the same initial weights as the fixture's learner
    actor = learner.networks.actor
    collection = make_worker_collection(recipe, learner.networks.policy)
    try:
        first = next(collection)  # batch 0; batch 1 is now being collected with the initial weights
        assert not any(param.is_shared() for param in actor.parameters())  # the workers step a copy
        with torch.no_grad():
            for param in actor.parameters():
                param.zero_()  # stands for the update on batch 0
        second = next(collection)  # started before the change: the initial weights
        third = next(collection)  # started after it: the zeroed weights
        pids = collection.worker_pids()
    finally:
        collection.shutdown()
    expected = multi_sync["batches"]  # the synchronous collection of the same seed and weights
    for batch, reference in ((first, expected[0]), (second, expected[1])):
        assert set(batch.keys(True, True)) == set(reference.keys(True, True))
        for key in reference.keys(True, True):  # the first batch also survived the two collections after it
            assert torch.equal(batch.get(key), reference.get(key)), key
    loc = third.get(("humans", "loc"))
    assert torch.allclose(loc, loc[:1, :1, :1].expand_as(loc)), "the zeroed weights did not reach the next batch"
    assert len(pids) == WORKERS and _wait_gone(pids) == []


@pytest.mark.parametrize("anchor", ["behaviour", "auto"])  # auto: proximal, since the batches lag one update
@pytest.mark.parametrize("algorithm", ["happo", "ippo"])
def test_training_with_overlapped_collection(tmp_path, anchor, algorithm):
    out = tmp_path / "run"
    recipe = _recipe("collector.kind=multi_sync", "collector.num_workers=1", "collector.overlap=true",
                     "run.max_iterations=3", f"loss.clip_anchor={anchor}", f"loss.algorithm={algorithm}")
    summary = train(recipe, out, echo=lambda *_: None)
    assert summary["iterations"] == 3 and summary["frames"] == 3 * 4 * T
    with open(out / "metrics.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 3
    if anchor == "auto":  # batches 1 and 2 came from the policy before the previous update
        weights = [float(row["behaviour_weight_mean"]) for row in rows]
        assert all(math.isfinite(w) and w > 0 for w in weights) and any(w != 1.0 for w in weights[1:])
    else:
        assert "behaviour_weight_mean" not in rows[0]


def test_shutdown_leaves_no_worker_processes(multi_sync):
    collection = multi_sync["collection"]
    pids = collection.worker_pids()
    assert len(pids) == WORKERS and all(_alive(p) for p in pids)
    import signal

    for pid in pids:  # a terminal's Ctrl-C reaches the workers too: only the learner's process acts on it
        os.kill(pid, signal.SIGINT)
    assert next(collection).batch_size == torch.Size([4, T]) and all(_alive(p) for p in pids)
    collection.shutdown()
    assert _wait_gone(pids) == []


def test_recipe_errors_name_the_key():
    with pytest.raises(RecipeError, match=r"collector.num_workers: 3 workers cannot share env.num_envs=4"):
        _recipe("collector.kind=multi_sync", "collector.num_workers=3")
    with pytest.raises(RecipeError, match=r"collector.kind='rollout' collects in this process"):
        _recipe("collector.num_workers=2")
    with pytest.raises(RecipeError, match="collector.kind"):
        _recipe("collector.kind=processes")
    with pytest.raises(RecipeError, match=r"collector.overlap: .* collector.kind='rollout' collects in the learner"):
        _recipe("collector.overlap=true")


def test_training_with_workers_resumes_with_another_worker_count(tmp_path):
    """A multi_sync run trains, checkpoints, and resumes with a different number of workers."""
    out = tmp_path / "run"
    first = train(_recipe("collector.kind=multi_sync", "collector.num_workers=2", "run.max_iterations=1"), out,
                  echo=lambda *_: None)
    assert first["iterations"] == 1 and first["frames"] == 4 * T
    saved = Checkpointer.load(out / "checkpoints" / "last.pt")
    assert saved["carry"] is None  # the envs lived in the workers
    resumed = train(_recipe("collector.kind=multi_sync", "collector.num_workers=1", "run.max_iterations=2"), out,
                    resume=True, echo=lambda *_: None)
    assert resumed["iterations"] == 2 and resumed["frames"] == 2 * 4 * T
    after = Checkpointer.load(out / "checkpoints" / "last.pt")
    assert any(not torch.equal(after["model"][k], saved["model"][k]) for k in saved["model"])
    with pytest.raises(RecipeError, match="collector.kind: 'multi_sync' -> 'rollout'"):
        train(_recipe("run.max_iterations=3"), out, resume=True, echo=lambda *_: None)


@NEEDS_RAY
def test_ray_collection_equals_multi_sync(multi_sync):
    import ray

    recipe = _recipe("collector.kind=ray", f"collector.num_workers={WORKERS}", "collector.ray.num_cpus_per_worker=0.5")
    learner = _learner(recipe)  # the same seed: the same initial weights as the multi_sync fixture's learner
    collection = make_worker_collection(recipe, learner.networks.policy)
    try:
        batch = next(collection)
        pids = collection.worker_pids()
        with torch.no_grad():
            for param in learner.networks.actor.parameters():
                param.zero_()
        loc = next(collection).get(("humans", "loc"))  # the actors follow the learner's weights too
    finally:
        collection.shutdown()
    assert torch.allclose(loc, loc[:1, :1, :1].expand_as(loc))
    expected = multi_sync["batches"][0]
    assert batch.batch_size == expected.batch_size
    assert set(batch.keys(True, True)) == set(expected.keys(True, True))
    for key in expected.keys(True, True):
        assert torch.equal(batch.get(key), expected.get(key)), key
    for key, value in expected.items(include_nested=True):  # the groups keep their [B, T, n]
        if isinstance(value, TensorDictBase):
            assert batch.get(key).batch_size == value.batch_size, key
    assert not ray.is_initialized()  # the local cluster this run started is gone
    assert len(pids) == WORKERS and _wait_gone(pids) == []
    assert os.getpid() not in pids


def test_table2_split_over_workers_equals_the_single_process_run():
    """Table II's (robot, seed, scenario) evaluations in two spawned processes: the same summaries, in order."""
    import json

    from torchrl_crowd.eval.table2 import evaluate_robots

    robots = {"dmca": "dmca/sfm_c"}
    scenarios = [{"name": "sc_sfm_a", "scenario": "square_cross", "crowd": "sfm_a", "n_humans": 2},
                 {"name": "oc_orca", "scenario": "open_room", "crowd": "orca", "n_humans": 2}]
    options = dict(episodes=1, num_envs=1, seed=3)
    lines = {1: [], 2: []}
    results = {w: evaluate_robots(robots, scenarios, progress=lines[w].append, workers=w, **options) for w in (1, 2)}

    def table(result):
        robots = {label: {k: v for k, v in robot.to_dict().items() if k != "seconds"}
                  for label, robot in result.robots.items()}
        return json.dumps(robots, sort_keys=True)

    assert table(results[2]) == table(results[1])
    strip = lambda text: text.rsplit("[", 1)[0]  # noqa: E731 - the per-evaluation seconds differ
    assert [strip(s) for s in lines[2]] == [strip(s) for s in lines[1]] and len(lines[1]) == 2
    with pytest.raises(RecipeError, match="workers: expected an int >= 1, got 0"):
        evaluate_robots(robots, scenarios, progress=None, workers=0, **options)


def test_table1_split_over_workers_equals_the_single_process_run(tmp_path):
    """Table I's models replayed in two spawned processes: the same table as in one process."""
    import csv

    import yaml

    from torchrl_crowd.eval.runner import run_eval

    data = Path(__file__).parent / "data"
    recipe = tmp_path / "table1.yaml"
    recipe.write_text(yaml.safe_dump({
        "data": {"root": str(data), "scenes": {"zara1": ["crowds_zara01.txt"]}},
        "interactions": {"max_episodes": 6}, "replay": {"samples": 2},
        "models": {"rule_based": ["constant_velocity", "orca"], "learned": [], "learned_glob": None},
        "figures": {"samples": 2}}))
    tables = {}
    for workers in (1, 2):
        assert run_eval(recipe, [f"replay.workers={workers}"], out=tmp_path / f"w{workers}") == 0
        with open(tmp_path / f"w{workers}" / "table1.csv", newline="") as handle:
            tables[workers] = [{k: v for k, v in row.items() if k != "sim_seconds"} for row in csv.DictReader(handle)]
    assert [row["model"] for row in tables[1]] == ["real", "constant_velocity", "orca"]
    assert tables[2] == tables[1]
    with pytest.raises(ValueError, match="replay.workers must be an int >= 1"):
        run_eval(recipe, ["replay.workers=0"], out=tmp_path / "w0")


def test_array_shares_round_trip_and_refuse_mismatched_workers():
    """A Ray actor's batch crosses as NumPy arrays; the learner's concatenation restores it exactly."""
    from tensordict import TensorDict

    from torchrl_crowd.collectors import arrays_into, batch_to_arrays

    humans = TensorDict({"scan": torch.randn(6, 3, 2, 8), "step": torch.arange(36).reshape(6, 3, 2, 1)},
                        batch_size=[6, 3, 2])  # a group: its own batch dims [B, T, n]
    full = TensorDict({"done": torch.rand(6, 3, 1) > 0.5, "humans": humans}, batch_size=[6, 3])
    shares = [batch_to_arrays(full[:2]), batch_to_arrays(full[2:])]
    assert all(isinstance(a, np.ndarray) for *_, arrays in shares for a in arrays.values())
    back = arrays_into(shares)
    assert back.batch_size == full.batch_size and back.get("humans").batch_size == humans.batch_size
    assert set(back.keys(True, True)) == set(full.keys(True, True))
    for key in full.keys(True, True):
        assert back.get(key).dtype == full.get(key).dtype and torch.equal(back.get(key), full.get(key)), key
    back.get(("humans", "scan")).zero_()  # the batch owns its memory
    assert full.get(("humans", "scan")).abs().sum() > 0
    short = batch_to_arrays(full[2:].exclude(("humans", "step")))
    with pytest.raises(ValueError, match="worker 1 returned .* the workers' envs must be built alike"):
        arrays_into([shares[0], short])
