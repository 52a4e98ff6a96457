"""`torchrl-crowd bench`: dispatch to the benchmark scripts."""
from __future__ import annotations

import json
import subprocess
import sys

from torchrl_crowd import bench

from _scripts import load_script  # noqa: E402
from _tiny_recipe import TINY  # noqa: E402


def test_runs_the_script_with_arguments_and_malloc_settings(tmp_path, monkeypatch):
    scripts = tmp_path / "benchmarks"
    scripts.mkdir()
    (scripts / "bench_env.py").write_text(
        "import json, os, sys\n"
        "json.dump({'argv': sys.argv[1:], 'mmap': os.environ.get('MALLOC_MMAP_THRESHOLD_')}, open('seen.json', 'w'))\n"
        "sys.exit(3)\n"
    )
    monkeypatch.setenv("TORCHRL_CROWD_BENCHMARKS", str(scripts))
    monkeypatch.delenv("MALLOC_MMAP_THRESHOLD_", raising=False)
    assert bench.main(["env", "--batch-sizes", "1"]) == 3  # the script's exit status comes back
    seen = json.loads((tmp_path / "seen.json").read_text())  # cwd: the folder above benchmarks/
    assert seen == {"argv": ["--batch-sizes", "1"], "mmap": "33554432"}
    assert bench.main([]) == 3  # "env" is the default


def test_unknown_or_missing_benchmark(tmp_path, monkeypatch, capsys):
    assert bench.main(["nope"]) == 2
    assert "unknown benchmark" in capsys.readouterr().err
    monkeypatch.setenv("TORCHRL_CROWD_BENCHMARKS", str(tmp_path))
    assert bench.main(["crowds"]) == 2
    assert "not found" in capsys.readouterr().err


def test_the_shipped_env_benchmark_exists():
    assert (bench.benchmarks_dir() / bench.BENCHMARKS["env"]).is_file()


def test_the_training_profile_labels_every_phase(tmp_path):
    """benchmarks/profile_train.py on a tiny recipe: every labelled phase of an iteration is found."""
    script = bench.benchmarks_dir() / bench.BENCHMARKS["profile"]
    out = tmp_path / "profile.json"
    overrides = [o for o in TINY if not o.startswith(("run.max_iterations", "run.target_success", "logging.progress_bar"))]
    done = subprocess.run([sys.executable, str(script), "--recipe", "smoke", "--warmup", "1", "--active", "1",
                           "--json", str(out), *overrides, "lagrangian.mode=pi", "lagrangian.v_star=3.0"],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    phases = json.loads(out.read_text())["ms_per_iteration"]
    for name in ("train.collect", "collect.policy", "collect.env_step", "train.advantages", "train.stage1_values",
                 "train.update", "happo.actor_forward", "happo.actor_backward_step", "happo.critic_update"):
        assert phases[name] > 0, name
    assert "agent-transitions/s" in done.stdout


def _bench_crowds():
    return load_script(bench.benchmarks_dir() / "bench_crowds.py", "bench_crowds_script")


def test_bench_crowds_skips_a_peer_that_is_not_installed_and_says_so(monkeypatch, capsys):
    script = _bench_crowds()
    monkeypatch.setattr(script, "installed", lambda module: module != "pysocialforce")
    monkeypatch.setattr(script, "jupedsim_step", lambda steps, dt: (1e-3, 1e-3))  # a stand-in peer
    monkeypatch.setitem(script.PEERS, "JuPedSim SFM, dt 0.1", ("jupedsim", script.jupedsim_step, {"dt": 0.1}))
    assert script.main(["--batch-sizes", "2", "--steps", "2", "--models", "sfm_c",
                        "--peers", "PySocialForce", "JuPedSim SFM, dt 0.1", "--compile-step", "auto", "false"]) == 0
    out = capsys.readouterr().out
    assert "PySocialForce: not installed (module 'pysocialforce'); skipped" in out
    assert "ours sfm_c    B=2     compile_step=auto" in out and "compile_step=false" in out
    assert "ratio ours sfm_c B=2 compile_step=auto (full env step) / JuPedSim SFM, dt 0.1:" in out
    assert "ratio ours sfm_c B=2 compile_step=false (full env step) / JuPedSim SFM, dt 0.1:" in out
    assert "/ PySocialForce" not in out.split("not installed")[1]


def test_the_default_env_compiles_the_ray_cast_where_it_pays_and_not_at_test_sizes():
    import pytest

    from torchrl_crowd.envs import CrowdEnv
    from torchrl_crowd.envs.crowd_env import AUTO_COMPILE_MIN_RAYS

    small = CrowdEnv("circle_cross", num_envs=16, n_humans=5, robot=True, seed=0)
    assert small.rays_per_step == 16 * 6 * 720 < AUTO_COMPILE_MIN_RAYS and not small.compiles_raycast
    large = CrowdEnv("circle_cross", num_envs=1024, n_humans=5, robot=True, seed=0)
    assert large.compiles_raycast  # built only: compilation happens at the first step
    robot_scans = CrowdEnv("circle_cross", num_envs=1024, n_humans=5, robot=True, seed=0, scans=["robot"])
    assert robot_scans.rays_per_step == 1024 * 720 and robot_scans.compiles_raycast
    assert not CrowdEnv("circle_cross", num_envs=1024, n_humans=5, seed=0, scans=False).compiles_raycast
    assert not CrowdEnv("circle_cross", num_envs=1024, n_humans=5, seed=0, compile_raycast=False).compiles_raycast
    with pytest.raises(ValueError, match="compile_raycast must be True, False or 'auto'"):
        CrowdEnv("circle_cross", num_envs=4, compile_raycast="fast")


def test_the_soak_benchmark_passes_a_short_run():
    """benchmarks/soak.py on a few thousand env-steps: no non-finite value, flat memory, a PASS line."""
    script = bench.benchmarks_dir() / bench.BENCHMARKS["soak"]
    done = subprocess.run([sys.executable, str(script), "--steps", "400", "--num-envs", "8", "--n-rays", "90"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert "PASS: non-finite values 0" in done.stdout
