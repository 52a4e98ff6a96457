"""The reliability suite: bad inputs, one table per area, each refused with a typed error that names
the offending key or value, before any file is written or any state changes.

Areas: the env constructor, actions, recipes, the command line, trajectory files, checkpoints and
crowd models on an env they do not fit. Each case is ``(id, build, error type, pattern)``: ``build``
gets a scratch directory (for the input files it needs) and performs the bad call.
"""
from __future__ import annotations

import json
import math
import re
import shutil
import warnings
from pathlib import Path
from typing import Any, Callable, NamedTuple

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from tests._tiny_recipe import RECIPES, TINY, train_tiny
from torchrl_crowd import cli
from torchrl_crowd.crowds import RULE_BASED, EnvMismatchError, LearnedCrowd
from torchrl_crowd.crowds import get as get_crowd
from torchrl_crowd.crowds.base import world_tensordict
from torchrl_crowd.data import load_trajectories
from torchrl_crowd.envs import CrowdEnv
from torchrl_crowd.hooks import CheckpointError, Checkpointer
from torchrl_crowd.modules import ScanEncoder
from torchrl_crowd.objectives import TrainingDiverged
from torchrl_crowd.recipes import RecipeError, load_recipe, load_recipe_dict
from torchrl_crowd.train import train
from torchrl_crowd.transforms import CrowdDriver

SMOKE = RECIPES / "smoke.yaml"
ZOO_CROWD = "proposed_3c/open_room"  # trained with 720 rays, 6 m range, 110° field of view, unicycle humans


class Case(NamedTuple):
    id: str
    build: Callable[[Path], Any]
    error: type[BaseException]
    match: str


def files_under(path: Path) -> set[str]:
    return {str(p.relative_to(path)) for p in path.rglob("*")}


def write(directory: Path, name: str, content: str | bytes) -> Path:
    path = directory / name
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    return path


def random_bytes(n: int) -> bytes:
    return bytes(torch.randint(0, 256, (n,), generator=torch.Generator().manual_seed(n), dtype=torch.uint8).tolist())


# ----------------------------------------------------------------------------- the env constructor
def env(**kwargs):
    kwargs = {"scenario": "circle_cross", "num_envs": 2, "n_humans": 2, "n_rays": 8, **kwargs}
    return lambda _: CrowdEnv(**kwargs)


ENV_CASES = [
    Case("scenario typo", env(scenario="circle_crosss"), ValueError, "circle_crosss"),
    Case("scenario None", env(scenario=None), ValueError, "unknown scenario None"),
    Case("no agent", env(n_humans=0, robot=False), ValueError, "n_humans >= 1 or robot=True"),
    Case("negative humans", env(n_humans=-2), ValueError, "n_humans must be >= 0, got -2"),
    Case("humans beyond capacity", env(n_humans=1000), ValueError, "n_humans=1000"),
    Case("float humans", env(n_humans=5.0), ValueError, "n_humans must be an integer, got 5.0"),
    Case("zero envs", env(num_envs=0), ValueError, "num_envs must be a positive int, got 0"),
    Case("bool envs", env(num_envs=True), ValueError, "num_envs must be an integer, got True"),
    Case("device gpu", env(device="gpu"), ValueError, "device='gpu'"),
    Case("device absent cuda index", env(device="cuda:99"), ValueError, "device='cuda:99'"),
    Case("robot as str", env(robot="no"), ValueError, "robot must be True or False, got 'no'"),
    Case("seed as str", env(seed="abc"), ValueError, "seed must be an integer, got 'abc'"),
    Case("seed as float", env(seed=1.7), ValueError, "seed must be an integer, got 1.7"),
    Case("zero rays", env(n_rays=0), ValueError, "n_rays must be a positive int, got 0"),
    Case("bool rays", env(n_rays=True), ValueError, "n_rays must be an integer, got True"),
    Case("nan range", env(max_range=math.nan), ValueError, "max_range must be a positive finite number, got nan"),
    Case("zero dt", env(dt=0), ValueError, "dt must be a positive finite number, got 0"),
    Case("bool dt", env(dt=True), ValueError, "dt must be a positive finite number, got True"),
    Case("fov as str", env(human_fov_deg="110"), ValueError, "human_fov_deg must be a number.*'110'"),
    Case("nan fov", env(human_fov_deg=math.nan), ValueError, r"human_fov_deg must be in \(0, 360\]"),
    Case("robot fov beyond 360", env(robot_fov_deg=400), ValueError, "robot_fov_deg must be in .* got 400"),
    Case("inverted v_pref range", env(human_v_pref=(1.3, 0.9)), ValueError, r"human_v_pref .*\(1.3, 0.9\)"),
    Case("time limit below dt", env(time_limit=0.04), ValueError, "time_limit=0.04 s is shorter than one step"),
    Case("radius overlapping starts", env(radius=3.0), ValueError, "radius=3 m: scenario 'circle_cross'"),
    Case("radius overlapping slots", env(scenario="square_cross", n_humans=4, radius=0.38), ValueError,
         "radius=0.38 m: scenario 'square_cross' may start two agents 0.730 m apart"),
    Case("radius touching the walls", env(scenario="open_room", scenario_kwargs={"walls": True}, radius=0.35),
         ValueError, "radius=0.35 m: scenario 'open_room' may start an agent 0.300 m from a wall"),
    Case("on_done typo", env(on_done="exit"), ValueError, "on_done must be one of .* got 'exit'"),
    Case("unknown scenario option", env(scenario_kwargs={"bogus": 1}), TypeError, "bogus"),
    Case("kinematics typo", env(human_kinematics="diff"), ValueError, "human_kinematics .* got 'diff'"),
    Case("out_of_bounds typo", env(out_of_bounds="wrap"), ValueError, "out_of_bounds .* got 'wrap'"),
    Case("unknown learning group", env(learning_groups=["robots"]), ValueError, r"learning_groups .*\['robots'\]"),
    Case("scans of an unknown group", env(scans=["crowd"]), ValueError, r"scans: unknown group\(s\) \['crowd'\]"),
    Case("short reward vector", env(human_reward=[1, 2, 3]), ValueError, r"reward parameters .*got \[1, 2, 3\]"),
    Case("negative time penalty", env(human_reward=[10, -20, 0, 2, 0, -1]), ValueError, "time_penalty .* -1"),
]


@pytest.mark.parametrize("case", ENV_CASES, ids=[c.id for c in ENV_CASES])
def test_env_constructor_refuses(case, tmp_path):
    with pytest.raises(case.error, match=case.match):
        case.build(tmp_path)


# ----------------------------------------------------------------------------- actions
def action_case(group: str, value: Callable[[torch.Size], Any] | None, **env_kwargs):
    """Steps a 2-env, 3-human env with a robot whose ``group`` action is ``value(shape)`` (None: missing)."""
    def build(_):
        environment = CrowdEnv("circle_cross", num_envs=2, n_humans=3, robot=True, n_rays=8, seed=0, **env_kwargs)
        td = environment.reset()
        td["humans", "action"] = torch.zeros(2, 3, 2)
        td["robot", "action"] = torch.zeros(2, 1, 2)
        if value is None:
            del td[group, "action"]
        else:
            shape = td[group, "action"].shape
            produced = value(shape)
            if isinstance(produced, dict):  # a whole entry, e.g. reward weights
                for key, tensor in produced.items():
                    td[key] = tensor
            else:
                del td[group, "action"]
                td.set((group, "action"), produced) if isinstance(produced, torch.Tensor) else td.set_non_tensor(
                    (group, "action"), produced)
        before = {name: getattr(environment, name).clone() for name in CrowdEnv._STEP_STATE
                  if isinstance(getattr(environment, name, None), torch.Tensor)}
        rng = environment._rng.get_state()
        try:
            environment.step(td)
        finally:  # a refused step changes nothing
            for name, value_before in before.items():
                assert torch.equal(getattr(environment, name), value_before), name
            assert torch.equal(environment._rng.get_state(), rng)
    return build


def nan_at_first(shape):
    action = torch.zeros(shape)
    action[0, 0, 0] = math.nan
    return action


def inf_at_first(shape):
    action = torch.zeros(shape)
    action[0, 0, 1] = math.inf
    return action


ACTION_CASES = [
    Case("NaN human action", action_case("humans", nan_at_first), ValueError, r"\('humans', 'action'\) contains NaN"),
    Case("inf robot action", action_case("robot", inf_at_first), ValueError, r"\('robot', 'action'\) contains NaN or inf"),
    Case("missing robot action", action_case("robot", None), KeyError, r"missing action \('robot', 'action'\)"),
    Case("action out of bounds, raise mode", action_case("humans", lambda s: torch.full(s, 100.0), out_of_bounds="raise"),
         ValueError, r"\('humans', 'action'\) outside its bounds"),
    Case("reward weights of the wrong shape",
         action_case("humans", lambda s: {("humans", "condition", "reward_weights"): torch.ones(2, 3, 5)}),
         ValueError, r"\('humans', 'condition', 'reward_weights'\) must have shape \[2, 3, 2\].*got \[2, 3, 5\]"),
    Case("NaN reward weights",
         action_case("humans", lambda s: {("humans", "condition", "reward_weights"): torch.full((2, 3, 2), math.nan)}),
         ValueError, r"\('humans', 'condition', 'reward_weights'\) contains NaN"),
]


def wrong_shape_case(shape: tuple[int, ...], expected: str):
    """An action of ``shape`` set on the step input without TensorDict's own shape check."""
    def build(_):
        environment = CrowdEnv("circle_cross", num_envs=2, n_humans=3, robot=False, n_rays=8, seed=0)
        td = environment.reset()
        before = environment._pos.clone()
        humans = td.get("humans")
        humans._tensordict["action"] = torch.zeros(shape)  # what a buggy policy can hand the env
        try:
            environment._step(td)
        finally:
            assert torch.equal(environment._pos, before)
    return Case(f"action of shape {list(shape)}", build, ValueError,
                rf"\('humans', 'action'\) must have shape \[2, 3, 2\], got {expected}")


ACTION_CASES += [wrong_shape_case((2, 3), r"\[2, 3\]"), wrong_shape_case((2, 3, 3), r"\[2, 3, 3\]")]


@pytest.mark.parametrize("case", ACTION_CASES, ids=[c.id for c in ACTION_CASES])
def test_bad_action_is_refused_and_the_env_is_unchanged(case, tmp_path):
    with pytest.raises(case.error, match=case.match):
        case.build(tmp_path)


# ----------------------------------------------------------------------------- recipes
def recipe(*overrides: str, file: tuple[str, str | bytes] | None = None):
    def build(directory: Path):
        path = write(directory, *file) if file else SMOKE
        return load_recipe(path, [*TINY, *overrides])
    return build


RECIPE_CASES = [
    Case("unknown key", recipe("env.n_humanz=3"), RecipeError, "env.n_humanz: unknown key; did you mean 'env.n_humans'"),
    Case("YAML value of the wrong type", recipe(file=("five.yaml", "env:\n  n_humans: five\n")), RecipeError,
         "env.n_humans: expected an integer, got 'five'"),
    Case("missing recipe file", lambda d: load_recipe(d / "nope.yaml"), RecipeError, "nope.yaml.*no such file"),
    Case("malformed YAML", recipe(file=("bad.yaml", "env: [1, 2\n")), RecipeError, "bad.yaml: not valid YAML"),
    Case("top-level YAML list", recipe(file=("list.yaml", "- env\n- model\n")), RecipeError,
         "list.yaml: expected a mapping of sections, got list"),
    Case("binary recipe", recipe(file=("binary.yaml", b"\xbd\xff" + random_bytes(510))), RecipeError,
         r"binary.yaml: not a text \(UTF-8\) file"),
    Case("section given a scalar", recipe(file=("scalar.yaml", "env: 5\n")), RecipeError, "env: expected a mapping"),
    Case("channels not a list", recipe("model.channels=16"), RecipeError, "model.channels: expected a list of ints"),
    Case("three channels", recipe("model.channels=[4,4,4]"), RecipeError, r"model.channels: .*got \[4, 4, 4\]"),
    Case("override without '='", recipe("env.n_humans 3"), RecipeError, "override 'env.n_humans 3': expected key=value"),
    Case("section as a value", recipe("env=3"), RecipeError, "env: is a section, not a value"),
    Case("choice typo", recipe("env.scenario=circle"), RecipeError, "env.scenario: 'circle' is not one of"),
    Case("NaN learning rate", recipe("optim.actor_lr=nan"), RecipeError, "optim.actor_lr: expected a finite number"),
    Case("device gpu", recipe("run.device=gpu"), RecipeError, "run.device: 'gpu' is not a torch device"),
    Case("absent CUDA device", recipe("run.device=cuda:99"), RecipeError, "run.device: 'cuda:99'"),
    Case("meta device", recipe("run.device=meta"), RecipeError, "run.device: 'meta': training runs on cpu, cuda or mps"),
    Case("more pooled bins than rays", recipe("model.pool_bins=500"), RecipeError,
         "model.pool_bins: 500 bins cannot be min-pooled from env.n_rays=64"),
    Case("too few bins for the convolutions", recipe("model.pool_bins=4"), RecipeError,
         "model.pool_bins: the scan encoder needs at least 9 bins.* got 4"),
    Case("humans beyond the scenario's capacity", recipe("env.n_humans=40"), RecipeError,
         "env.n_humans: scenario 'open_room' holds at most 4 humans, got n_humans=40"),
    Case("radius overlapping starts", recipe("env.kwargs.radius=3.0"), RecipeError,
         "env.kwargs.radius: radius=3 m: scenario 'open_room'"),
    Case("unknown scenario option", recipe("env.kwargs.scenario_kwargs={bogus: 1}"), RecipeError,
         "env.kwargs.scenario_kwargs: scenario 'open_room' rejected .*bogus"),
    Case("success target above 1", recipe("run.target_success=1.5"), RecipeError, "run.target_success: 1.5 is out of range"),
    Case("logger typo", recipe("logging.backends=[csv,wandbb]"), RecipeError,
         r"logging.backends\[1\]: 'wandbb' is not one of"),
    Case("sequence length not dividing the rollout", recipe("optim.sequence_length=3"), RecipeError,
         "optim.sequence_length: 3 does not divide collector.rollout_steps=4"),
    Case("one latent code", recipe("latent.n_codes=1"), RecipeError, "latent.n_codes: 1 code carries no information"),
    Case("placeholder naming no key", recipe("run.out_dir=runs/{run.nme}"), RecipeError,
         r"run.out_dir: placeholder \{run.nme\} names no recipe key"),
    Case("recipe mapping that is a list", lambda _: load_recipe_dict(["env", "model"]), RecipeError,
         "<dict>: expected a mapping of sections, got list"),
]


@pytest.mark.parametrize("case", RECIPE_CASES, ids=[c.id for c in RECIPE_CASES])
def test_bad_recipe_is_a_recipe_error_naming_the_key(case, tmp_path):
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    with pytest.raises(case.error, match=case.match):
        case.build(inputs)


# ----------------------------------------------------------------------------- the command line
def command(*argv: str, file: tuple[str, str | bytes] | None = None, out: str | None = "run"):
    """``torchrl-crowd ARGV`` run in ``directory``: ``{file}`` and ``{out}`` in ARGV are replaced by paths there."""
    def build(directory: Path) -> list[str]:
        path = write(directory, *file) if file else None
        return [arg.replace("{file}", str(path)).replace("{out}", str(directory / (out or ""))) for arg in argv]
    return build


TRAIN = ("train", str(SMOKE), *TINY)
CLI_CASES = [
    Case("train: top-level YAML list", command("train", "{file}", "--out", "{out}", file=("l.yaml", "- env\n")),
         RecipeError, "l.yaml: expected a mapping of sections"),
    Case("train: binary recipe", command("train", "{file}", "--out", "{out}", file=("b.yaml", random_bytes(512))),
         RecipeError, r"b.yaml: not a text \(UTF-8\) file"),
    Case("train: --out is a file", command(*TRAIN, "--out", "{file}", file=("afile", "I am a file\n")),
         RecipeError, "run.out_dir: '.*afile' is a file, not a directory"),
    Case("train: --out under a file", command(*TRAIN, "--out", "{file}/run", file=("afile", "I am a file\n")),
         RecipeError, "run.out_dir: '.*afile/run' lies under '.*afile', which is a file"),
    Case("train: device gpu", command(*TRAIN, "run.device=gpu", "--out", "{out}"), RecipeError, "run.device: 'gpu'"),
    Case("train: three channels", command(*TRAIN, "model.channels=[4,4,4]", "--out", "{out}"), RecipeError,
         "model.channels"),
    Case("train: too many pooled bins", command(*TRAIN, "model.pool_bins=500", "--out", "{out}"), RecipeError,
         "model.pool_bins: 500"),
    Case("train: beyond capacity", command(*TRAIN, "env.n_humans=40", "--out", "{out}"), RecipeError,
         "env.n_humans: scenario 'open_room' holds at most 4"),
    Case("train: --resume without a run", command(*TRAIN, "--out", "{out}", "--resume"), CheckpointError,
         "--resume: no checkpoint at .*run/checkpoints/last.pt"),
    Case("eval: missing recipe", command("eval", "{out}.yaml"), FileNotFoundError, "eval: no recipe file '.*run.yaml'"),
    Case("eval: missing data root", command("eval", str(RECIPES.parent / "eval" / "table1.yaml"),
                                            "data.root={out}", "--out", "{out}_eval"),
         FileNotFoundError, "data.root '.*run' does not exist"),
    Case("render: not a model or checkpoint", command("render", "{out}.pt", "--out", "{out}"), ValueError,
         "run.pt"),
    Case("zoo export: no checkpoint", command("zoo", "export", "{out}", "mine/x"), FileNotFoundError,
         "no checkpoint at '.*run'"),
]


@pytest.mark.parametrize("case", CLI_CASES, ids=[c.id for c in CLI_CASES])
def test_command_line_prints_one_line_and_exits_2(case, tmp_path, capsys, monkeypatch):
    monkeypatch.delenv(cli.TRACEBACK_ENV, raising=False)
    argv = case.build(tmp_path)
    before = files_under(tmp_path)
    status = cli.main(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert status == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith(f"torchrl-crowd {argv[0]}: "), lines[0]
    assert re.search(case.match, lines[0]), lines[0]
    assert files_under(tmp_path) == before  # nothing written: no run directory, no recipe.yaml
    try:  # with --traceback: the typed error, unless the command reported it in one line itself
        status = cli.main(["--traceback", *argv])
    except case.error as error:
        assert re.search(case.match, " ".join(str(error).split())), error
    else:
        assert status == 2
    assert files_under(tmp_path) == before


def test_command_line_reports_internal_errors_in_one_line(capsys, monkeypatch):
    monkeypatch.delenv(cli.TRACEBACK_ENV, raising=False)
    monkeypatch.setitem(cli.SUBCOMMANDS, "boom", ("tests.test_reliability", "a command that fails"))
    assert cli.main(["boom"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("torchrl-crowd boom: internal error: ZeroDivisionError: ")
    assert err[0].endswith(f"(rerun with --traceback, or {cli.TRACEBACK_ENV}=1, to see where)")
    monkeypatch.setenv(cli.TRACEBACK_ENV, "1")
    with pytest.raises(ZeroDivisionError):
        cli.main(["boom"])


def main(argv):  # the "boom" command of the tests here: argv[0] says how it fails
    if argv and argv[0] == "full":
        raise OSError(28, "No space left on device", "/data/run/checkpoints/last.pt")
    return 1 // 0


def test_command_line_reports_file_system_errors_in_one_line(capsys, monkeypatch):
    monkeypatch.delenv(cli.TRACEBACK_ENV, raising=False)
    monkeypatch.setitem(cli.SUBCOMMANDS, "boom", ("tests.test_reliability", "a command whose disk is full"))
    assert cli.main(["boom", "full"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "torchrl-crowd boom: error: /data/run/checkpoints/last.pt: No space left on device. Fix: free disk space, "
        "or give another --out."]


def test_an_unwritable_out_directory_is_refused_before_writing(tmp_path, capsys, monkeypatch):
    import torchrl_crowd.recipes as recipes

    parent = tmp_path / "read_only"
    parent.mkdir()
    monkeypatch.setattr(recipes.os, "access", lambda path, mode: Path(path) != parent)  # as for a non-root user
    assert cli.main(["train", str(SMOKE), *TINY, "--out", str(parent / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"run.out_dir: '{parent}' is not writable" in err[0]
    assert not any(parent.iterdir())


# ----------------------------------------------------------------------------- trajectory files
def trajectory(content: str | bytes, **kwargs):
    return lambda d: load_trajectories(write(d, "walk.txt", content), **kwargs)


DATA_CASES = [
    Case("empty file", trajectory(""), ValueError, "walk.txt: no observations"),
    Case("three columns", trajectory("0 1 1.0\n"), ValueError, "walk.txt:1: expected 4 .* found 3 fields"),
    Case("non-numeric x", trajectory("0 1 1.0 2.0\n10 1 abc 2.0\n"), ValueError, "walk.txt:2: non-numeric"),
    Case("NaN coordinate", trajectory("0 1 nan 2.0\n10 1 1.0 2.0\n"), ValueError, "walk.txt:1: NaN or infinite"),
    Case("single time stamp", trajectory("0 1 1.0 2.0\n0 2 3.0 2.0\n"), ValueError, "walk.txt: all observations share"),
    Case("duplicated row", trajectory("0 1 1 2\n0 1 1 2\n10 1 1.4 2\n"), ValueError, "walk.txt:1: person 1 has two rows"),
    Case("stray frame id", trajectory("0 1 1 2\n10 1 1.4 2\n0 2 0 0\n10 2 0 .4\n10000000000 2 0 .8\n"), ValueError,
         "walk.txt: refusing a time grid of 1,000,000,001 rows.*line 5"),
    Case("binary file", trajectory(b"\xb2" + random_bytes(4095)), ValueError, "walk.txt:1: not UTF-8 text"),
    Case("format typo", trajectory("0 1 1 2\n", format="sgann"), ValueError, "unknown format 'sgann'"),
    Case("zero frame rate", trajectory("0 1 1 2\n", frame_rate=0), ValueError, "frame_rate .* got 0"),
    Case("no such file", lambda d: load_trajectories(d / "absent.txt"), FileNotFoundError, "absent.txt"),
]


@pytest.mark.parametrize("case", DATA_CASES, ids=[c.id for c in DATA_CASES])
def test_bad_trajectory_file_names_the_file(case, tmp_path):
    with pytest.raises(case.error, match=case.match):
        case.build(tmp_path)


# ----------------------------------------------------------------------------- checkpoints
@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A tiny trained run: ``checkpoints/last.pt`` at iteration 2 and ``iter_000001.pt``, ``iter_000002.pt``."""
    return train_tiny(tmp_path_factory.mktemp("reliability") / "run", ["run.max_iterations=2", "checkpoint.every=1"])


def checkpoint_file(content: Callable[[Path], None], **load_kwargs):
    def build(directory: Path):
        path = directory / "model.pt"
        content(path)
        return LearnedCrowd.load(path, **load_kwargs)
    return build


CHECKPOINT_CASES = [
    Case("empty .pt", checkpoint_file(lambda p: p.write_bytes(b"")), CheckpointError, "model.pt': unreadable"),
    Case("random bytes", checkpoint_file(lambda p: p.write_bytes(random_bytes(300))), CheckpointError,
         "model.pt': unreadable"),
    Case("foreign dict", checkpoint_file(lambda p: torch.save({"a": 1}, p)), CheckpointError,
         "model.pt': not a torchrl_crowd checkpoint \\(no 'iteration'\\)"),
    Case("checkpoint without networks", checkpoint_file(lambda p: torch.save({"iteration": 3}, p)), ValueError,
         "model.pt is not a training checkpoint"),
    Case("no checkpoint at the path", lambda d: LearnedCrowd.load(d / "nothing"), FileNotFoundError,
         "no checkpoint at '.*nothing'"),
    Case("code out of range", lambda _: LearnedCrowd.load(ZOO_CROWD, z=5), ValueError, r"z must be .* \[0, 2\], got 5"),
    Case("code of the wrong type", lambda _: LearnedCrowd.load(ZOO_CROWD, z="a"), ValueError, "got 'a' \\(str\\)"),
    Case("device gpu", lambda _: LearnedCrowd.load(ZOO_CROWD, device="gpu"), ValueError, "device='gpu'"),
    Case("absent CUDA device", lambda _: LearnedCrowd.load(ZOO_CROWD, device="cuda:99"), ValueError, "cuda:99"),
    Case("unknown condition", lambda _: LearnedCrowd.load(ZOO_CROWD, condition={"speed": [1.0, 1.3]}), ValueError,
         "condition 'speed' is not an input of this policy"),
    Case("named checkpoint clashing with the rotation",
         lambda d: Checkpointer(d / "ckpt").save_named({}, 1, "iter_000001.pt"), ValueError, "'iter_000001.pt' must be"),
    Case("rotation keeping nothing", lambda d: Checkpointer(d / "ckpt", keep=0), ValueError, "keep=0"),
]


@pytest.mark.parametrize("case", CHECKPOINT_CASES, ids=[c.id for c in CHECKPOINT_CASES])
def test_bad_checkpoint_or_crowd_argument(case, tmp_path):
    with pytest.raises(case.error, match=case.match):
        case.build(tmp_path)


def test_resume_falls_back_from_a_damaged_last_checkpoint(run_dir, tmp_path):
    checkpoints = tmp_path / "checkpoints"
    checkpoints.mkdir()
    for name in ("iter_000001.pt", "iter_000002.pt"):
        (checkpoints / name).write_bytes((run_dir / "checkpoints" / name).read_bytes())
    (checkpoints / "last.pt").write_bytes((run_dir / "checkpoints" / "last.pt").read_bytes()[:5000])  # torn
    messages: list[str] = []
    path, state = Checkpointer(checkpoints).load_latest(warn=messages.append)
    assert path.name == "iter_000002.pt" and state["iteration"] == 2
    assert len(messages) == 1 and "last.pt" in messages[0] and "unreadable" in messages[0]
    (checkpoints / "iter_000002.pt").write_bytes(b"")  # the newest numbered one is damaged too
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        path, state = Checkpointer(checkpoints).load_latest()
    assert path.name == "iter_000001.pt" and state["iteration"] == 1
    assert [w.category for w in caught] == [RuntimeWarning, RuntimeWarning]
    assert "last.pt" in str(caught[0].message) and "iter_000002.pt" in str(caught[1].message)
    (checkpoints / "iter_000001.pt").write_bytes(random_bytes(100))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(CheckpointError, match="no checkpoint loads: .*last.pt.*iter_000002.pt.*iter_000001.pt"):
            Checkpointer(checkpoints).load_latest()


def test_resume_takes_a_numbered_checkpoint_newer_than_last(run_dir, tmp_path):
    checkpoints = tmp_path / "checkpoints"
    checkpoints.mkdir()
    (checkpoints / "last.pt").write_bytes((run_dir / "checkpoints" / "iter_000001.pt").read_bytes())
    (checkpoints / "iter_000002.pt").write_bytes((run_dir / "checkpoints" / "iter_000002.pt").read_bytes())
    with pytest.warns(RuntimeWarning, match="iter_000002.pt .* newer than .*last.pt"):
        path, state = Checkpointer(checkpoints).load_latest()
    assert path.name == "iter_000002.pt" and state["iteration"] == 2


def test_a_failed_write_leaves_no_partial_file_and_last_intact(tmp_path, monkeypatch):
    checkpointer = Checkpointer(tmp_path, keep=2)
    checkpointer.save({"w": torch.ones(2)}, iteration=1)

    def disk_full(payload, path):
        Path(path).write_bytes(b"half a checkpoint")
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(torch, "save", disk_full)
    with pytest.raises(OSError, match="No space left"):
        checkpointer.save({"w": torch.zeros(2)}, iteration=2)
    assert not list(tmp_path.glob(".tmp_*"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["iter_000001.pt", "last.pt"]
    monkeypatch.undo()
    assert Checkpointer.load(checkpointer.last_path)["iteration"] == 1


def test_train_resumes_from_the_newest_loadable_checkpoint(run_dir, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    (run / "checkpoints" / "last.pt").write_bytes(b"torn")
    recipe = load_recipe(SMOKE, [*TINY, "run.max_iterations=3", "checkpoint.every=1"])
    with pytest.warns(RuntimeWarning, match="last.pt': unreadable"):
        train(recipe, run, resume=True, echo=lambda *_: None)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["iterations"] == 3
    assert Checkpointer.load(run / "checkpoints" / "last.pt")["iteration"] == 3


def test_divergence_stops_before_anything_non_finite_is_checkpointed(tmp_path, capsys):
    out = tmp_path / "nan"
    huge = ["optim.actor_lr=1e4", "optim.critic_lr=1e4", "optim.discriminator_lr=1e4", "optim.max_grad_norm=1e9",
            "checkpoint.every=1"]
    recipe = load_recipe(SMOKE, [*TINY, "run.max_iterations=5", *huge])
    with pytest.raises(TrainingDiverged, match=r"training diverged at iteration 1: .*loss_\w+=.*inf.*optim.actor_lr"):
        train(recipe, out, echo=lambda *_: None)
    assert not list((out / "checkpoints").glob("*.pt"))  # iteration 1 never reached its checkpoint
    assert not (out / "summary.json").exists()
    assert cli.main(["train", str(SMOKE), *TINY, "run.max_iterations=5", *huge, "--out", str(tmp_path / "nan2")]) == 2
    assert "training diverged at iteration 1" in capsys.readouterr().err


# ----------------------------------------------------------------------------- crowd models on the wrong env
def rule_based_on(name: str, **env_kwargs):
    kinematics = "holonomic" if env_kwargs.get("human_kinematics", "unicycle") == "unicycle" else "unicycle"
    return lambda _: CrowdEnv("circle_cross", num_envs=1, n_humans=2, robot=False, scans=False, seed=0,
                              **env_kwargs).rollout(2, policy=get_crowd(name, kinematics=kinematics))


def learned_on(**env_kwargs):
    def build(_):
        crowd = LearnedCrowd.load(ZOO_CROWD, seed=0)
        env_kwargs.setdefault("n_rays", 720)
        return CrowdEnv("open_room", num_envs=1, n_humans=2, robot=False, seed=0, **env_kwargs).rollout(1, policy=crowd)
    return build


MISMATCH_CASES = [
    *[Case(f"{name} built holonomic on unicycle humans", rule_based_on(name), EnvMismatchError,
           "kinematics='holonomic'.* human_kinematics='unicycle'") for name in RULE_BASED],
    Case("orca built unicycle on holonomic humans", rule_based_on("orca", human_kinematics="holonomic"),
         EnvMismatchError, "ORCA\\(kinematics='unicycle'\\) on an env with human_kinematics='holonomic'"),
    Case("learned crowd on fewer rays", learned_on(n_rays=16), EnvMismatchError,
         "trained with env.n_rays=720, this env casts 16 rays"),
    Case("learned crowd on a longer range", learned_on(max_range=20.0), EnvMismatchError,
         "trained with max_range=6, this env has max_range=20"),
    Case("learned crowd on a narrower field of view", learned_on(human_fov_deg=90.0), EnvMismatchError,
         "trained with human_fov_deg=110, this env has human_fov_deg=90"),
    Case("learned crowd on holonomic humans", learned_on(human_kinematics="holonomic"), EnvMismatchError,
         "LearnedCrowd\\(kinematics='unicycle'\\) on an env with human_kinematics='holonomic'"),
    Case("learned crowd without scans", learned_on(scans=False), KeyError, "scans=True"),
    Case("rule-based crowd without a world", lambda _: get_crowd("orca")(TensorDict({}, [1])), KeyError,
         "ORCA reads the \\('world', ...\\) state"),
    Case("crowd driver on a robot-free env",
         lambda _: TransformedEnv(CrowdEnv("circle_cross", num_envs=1, n_humans=2, robot=False, n_rays=8),
                                  CrowdDriver(get_crowd("orca"))).rollout(1),
         ValueError, "CrowdDriver needs an env with a robot"),
    Case("hand-built world of other kinematics",
         lambda _: get_crowd("sfm_c")(world_tensordict(torch.zeros(1, 2, 2), torch.ones(1, 2, 2), kinematics="holonomic")),
         EnvMismatchError, "SocialForce\\(kinematics='unicycle'\\)"),
    Case("raw scan as wide as the pooled bins", lambda _: ScanEncoder(n_rays=64, pool_bins=16)(torch.rand(2, 16)),
         ValueError, "expected scans \\[\\.\\.\\., 64\\].*n_rays=64"),
]


@pytest.mark.parametrize("case", MISMATCH_CASES, ids=[c.id for c in MISMATCH_CASES])
def test_crowd_model_refuses_an_env_it_does_not_fit(case, tmp_path):
    with pytest.raises(case.error, match=case.match):
        case.build(tmp_path)


def test_a_fitting_env_is_accepted_and_seeded_sampling_repeats():
    def actions():
        crowd = LearnedCrowd.load(ZOO_CROWD, seed=0, sample=True)
        environment = CrowdEnv("open_room", num_envs=2, n_humans=2, robot=False, seed=0)
        return environment.rollout(3, policy=crowd, break_when_any_done=False)["humans", "action"]

    first = actions()
    torch.manual_seed(12345)  # the global RNG plays no part
    assert torch.equal(first, actions())
    other = LearnedCrowd.load(ZOO_CROWD, seed=1, sample=True)
    assert not torch.equal(first, CrowdEnv("open_room", num_envs=2, n_humans=2, robot=False, seed=0).rollout(
        3, policy=other, break_when_any_done=False)["humans", "action"])


def test_the_suite_holds_at_least_sixty_distinct_bad_inputs():
    tables = (ENV_CASES, ACTION_CASES, RECIPE_CASES, CLI_CASES, DATA_CASES, CHECKPOINT_CASES, MISMATCH_CASES)
    ids = [(i, case.id) for i, table in enumerate(tables) for case in table]
    assert len(ids) == len(set(ids)) and len(ids) >= 60
