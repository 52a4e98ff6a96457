"""Packaging and entry points: the wheel carries the recipes, an installed wheel trains ``smoke`` from a
directory without recipes/, ``torchrl_crowd.make_env`` and the gymnasium id ``torchrl_crowd/RobotNav-v0``.

The wheel test installs into a fresh venv that reuses this interpreter's installed dependencies
through a ``.pth`` line (nothing is downloaded; ``--no-index``).
"""
from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

import torchrl_crowd

from _tiny_recipe import TINY

ROOT = Path(__file__).resolve().parent.parent
#: what a wheel is built from (a copy: the build writes build/ and *.egg-info next to its sources)
SOURCES = ("pyproject.toml", "setup.py", "MANIFEST.in", "README.md", "recipes", "torchrl_crowd")
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONDONTWRITEBYTECODE": "1"}


def _needs(module: str) -> None:
    if importlib.util.find_spec(module) is None:
        pytest.skip(f"{module} is not installed in this environment")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    _needs("setuptools")
    source = tmp_path_factory.mktemp("source")
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, source / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(ROOT / name, source / name)
    dist = tmp_path_factory.mktemp("dist")
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
                           "-q", "-w", str(dist), str(source)], capture_output=True, text=True, timeout=300, env=ENV)
    assert done.returncode == 0, done.stderr[-3000:]
    (built,) = dist.glob("torchrl_crowd-*.whl")
    return built


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    """A fresh venv holding the wheel; its other packages are this interpreter's (a .pth line)."""
    venv = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", "--clear", str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    # a plain path line: the dependencies are importable, this checkout's editable-install hook is not run
    (Path(purelib) / "_reuse_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    # --ignore-installed: never touch the distribution the dependency folder already holds
    done = subprocess.run([str(python), "-m", "pip", "install", "--no-deps", "--no-index", "--ignore-installed", "-q",
                           str(wheel)], capture_output=True, text=True, timeout=300, env=ENV)
    assert done.returncode == 0, done.stderr[-3000:]
    return venv


def test_the_wheel_carries_the_recipes_once(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    shipped = sorted(n.removeprefix("torchrl_crowd/_recipes/") for n in names if n.startswith("torchrl_crowd/_recipes/"))
    in_tree = sorted(p.relative_to(ROOT / "recipes").as_posix() for p in (ROOT / "recipes").rglob("*.yaml"))
    assert shipped == in_tree and "crowd/smoke.yaml" in shipped
    assert not (ROOT / "torchrl_crowd" / "_recipes").exists()  # one copy in the source tree: recipes/
    assert "torchrl_crowd/_cli/train.py" in names and "torchrl_crowd/envs/gym_env.py" in names
    assert any(n.startswith("torchrl_crowd/zoo/") and n.endswith(".pt") for n in names)


def test_installed_wheel_trains_smoke_outside_the_checkout(installed, tmp_path):
    work = tmp_path / "elsewhere"
    work.mkdir()
    python, command = installed / "bin" / "python", installed / "bin" / "torchrl-crowd"
    where = subprocess.run([str(python), "-c", "import torchrl_crowd, torchrl_crowd.recipes as r; "
                            "print(torchrl_crowd.__file__); print(r.find_recipe('smoke'))"],
                           capture_output=True, text=True, cwd=work, timeout=120, env=ENV)
    assert where.returncode == 0, where.stderr[-2000:]
    package_file, recipe_file = where.stdout.split()
    assert Path(package_file).is_relative_to(installed) and Path(recipe_file).is_relative_to(installed)
    assert recipe_file.endswith("torchrl_crowd/_recipes/crowd/smoke.yaml")

    version = subprocess.run([str(command), "--version"], capture_output=True, text=True, cwd=work, timeout=60, env=ENV)
    assert version.stdout.strip() == f"torchrl-crowd {torchrl_crowd.__version__}"
    overrides = [o for o in TINY if not o.startswith("run.max_iterations")] + ["run.max_iterations=2"]
    done = subprocess.run([str(command), "train", "smoke", *overrides, "--out", "run"], capture_output=True,
                          text=True, cwd=work, timeout=600, env=ENV)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((work / "run" / "summary.json").read_text())
    assert summary["iterations"] == 2 and summary["stopped_because"] == "max_iterations"
    assert (work / "run" / "metrics.csv").read_text().count("\n") == 3  # header + 2 rows
    assert not (work / "recipes").exists()


def test_installed_wheel_registers_a_gymnasium_env_that_passes_check_env(installed, tmp_path):
    _needs("gymnasium")
    code = (
        "import warnings; warnings.simplefilter('error')\n"
        "import gymnasium, torchrl_crowd\n"
        "from gymnasium.utils.env_checker import check_env\n"
        "env = gymnasium.make('torchrl_crowd/RobotNav-v0', crowd='sfm_c', n_rays=64)\n"
        "check_env(env.unwrapped)\n"
        "print(type(env.unwrapped).__module__, sorted(env.observation_space.spaces))\n"
    )
    done = subprocess.run([str(installed / "bin" / "python"), "-c", code], capture_output=True, text=True,
                          cwd=tmp_path, timeout=300, env=ENV)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.split(maxsplit=1) == ["torchrl_crowd.envs.gym_env", "['scan', 'scan_stack', 'state']\n"]


def test_gymnasium_env_in_any_import_order_and_its_episode():
    _needs("gymnasium")
    import gymnasium
    import numpy as np
    from gymnasium.utils.env_checker import check_env

    import torchrl_crowd.envs.gym_env  # registers even when gymnasium came second

    assert torchrl_crowd.GYMNASIUM_ID in gymnasium.registry
    env = gymnasium.make(torchrl_crowd.GYMNASIUM_ID, crowd="orca", network="drl_vo", n_rays=32,
                         render_mode="rgb_array")
    check_env(env.unwrapped)
    assert env.observation_space["scan_stack"].shape == (10, 32)
    assert env.observation_space["kinematic_map"].shape[0] == 2
    first, _ = env.reset(seed=3)
    again, _ = env.reset(seed=3)
    assert all(np.array_equal(first[k], again[k]) for k in first)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
        steps += 1
        assert env.observation_space.contains(obs) and isinstance(reward, float)
    assert terminated == (info["reached_goal"] or info["collided"])
    assert info["time"] == pytest.approx(steps * 0.1, abs=1e-4)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    with pytest.raises(ValueError, match="render_mode"):  # gymnasium.make would wrap 'human' around rgb_array
        torchrl_crowd.envs.gym_env.RobotNavEnv(render_mode="human")
    with pytest.raises(ValueError, match="expected shape"):
        env.unwrapped.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(ValueError, match="make_robot_env"):
        gymnasium.make(torchrl_crowd.GYMNASIUM_ID, num_envs=4)
    with pytest.raises(ValueError, match="crowd 'nobody'"):
        gymnasium.make(torchrl_crowd.GYMNASIUM_ID, crowd="nobody")


def test_make_env_builds_the_crowd_env_or_the_robot_env():
    from torchrl_crowd.envs import CrowdEnv

    crowd_env = torchrl_crowd.make_env("circle_cross", num_envs=3, n_humans=4, n_rays=16, seed=1)
    assert isinstance(crowd_env, CrowdEnv) and crowd_env.batch_size == (3,)
    assert crowd_env.rollout(2)["humans", "observation", "scan"].shape == (3, 2, 4, 16)
    robot_env = torchrl_crowd.make_env("square_cross", num_envs=2, crowd="sfm_c", n_humans=3, n_rays=16)
    assert robot_env.action_keys == [("robot", "action")]
    assert robot_env.rollout(2)["robot", "observation", "scan_stack"].shape == (2, 2, 1, 3, 16)
    with pytest.raises(ValueError, match="scenario"):
        torchrl_crowd.make_env("nowhere")
