"""``torchrl-crowd eval RECIPE``: evaluate crowd models against real pedestrians (Table I-like).

The recipe (``recipes/eval/table1.yaml``) names the recordings, the interaction-extraction
thresholds, the replay protocol and the models. One command

1. loads the test recordings and cuts them into interaction episodes
   (:func:`~torchrl_crowd.data.extract_interactions`),
2. replays every episode ``k`` times with every available crowd model
   (:func:`~torchrl_crowd.eval.replay.replay_episodes`),
3. writes ``table1.csv`` / ``table1.md`` (ADE_k ± std, FDE_k ± std, # collisions, feature-distribution
   distances to the real data), ``features.png`` (nn-dist and winding-angle histograms, real vs
   each model) and ``trajectories.png`` (one episode, real vs the samples of each model), plus
   ``episodes.png`` (the first real episodes) and ``summary.json``.

Library entry points: :func:`evaluate_crowd` (one model on a set of episodes) and
:func:`evaluate_robot` (robot success / collision / timeout / navigation time in an env).
"""
from __future__ import annotations

import csv
import glob
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import torch
import yaml

from torchrl_crowd.data import (
    InteractionEpisodes,
    extract_interactions,
    load_trajectories,
    validate_interaction_options,
    validate_loader_options,
)
from torchrl_crowd.eval.metrics import (
    ade_fde_k,
    count_collisions,
    histogram_intersection,
    min_separation,
    pairwise_winding_angles,
    walking_speed,
    wasserstein_1d,
)
from torchrl_crowd.eval.replay import ReplayResult, replay_episodes
from torchrl_crowd.eval.robot import NavigationSummary, summarize_navigation
from torchrl_crowd.recipes import RecipeError
from torchrl_crowd._nested_recipe import apply_override, merge_defaults

__all__ = ["CrowdEvaluation", "real_features", "evaluate_crowd", "evaluate_robot", "load_eval_recipe", "replay_options",
           "run_eval", "DEFAULT_RECIPE"]

#: Every key an eval recipe may set, with its default (a recipe file overrides a subset).
DEFAULT_RECIPE: dict[str, Any] = {
    "data": {
        "root": "../shared/data/eth_ucy",  # relative to the project root
        "format": "sgan",
        "frame_rate": None,
        # csv only: role -> header name or 0-based index, one-character delimiter (null: detected)
        "columns": None,
        "delimiter": None,
        "length_unit": 1.0,  # metres per file unit
        "scenes": {},  # scene name -> list of files relative to data.root
    },
    # 0 or null switches a rule off (docs/data.md); verbose prints what each rule rejected
    "interactions": {
        "window_size": 3.5, "dt": 0.4, "min_agents": 2, "max_agents": 3, "interaction_distance": 2.0,
        "ignore_distance": 2.0, "static_speed": 0.3, "group_distance": 1.5, "group_velocity_difference": 0.4,
        "min_duration": 2.0, "min_travel": 1.5, "v_pref_quantile": 0.9, "radius": 0.3, "max_episodes": None,
        "verbose": False,
    },
    # num_threads: torch threads of the replay loop (1: on a machine whose cores are busy, more threads
    # make small ops many times slower); fast: stop each run at its last real arrival, scan walking humans only;
    # workers: processes the models are split over (each model's replay is seeded alike: the same table)
    "replay": {"samples": 20, "sim_dt": 0.1, "goal_tolerance": 0.1, "seed": 0, "device": "cpu", "env": {},
               "num_threads": 1, "fast": True, "workers": 1},
    # learned_kwargs: LearnedCrowd.load options of every learned crowd. sample=False takes the policy's
    # deterministic action (the median of its squashed Gaussian): sampling the training noise at every
    # step walks the humans 8-11 % slower (docs/evaluation.md); sample=true is the old protocol.
    "models": {"rule_based": ["sfm_a", "sfm_c", "orca", "pt_orca", "constant_velocity"],
               "learned": [], "learned_glob": None, "learned_kwargs": {"sample": False},
               # data_driven: SPDiff zoo names ("spdiff/ucy") or checkpoint paths; data_driven_kwargs: SPDiff.load
               # options (sampler, sample_steps, eta, kinematics, contact_guidance, contact_margin)
               "data_driven": [], "data_driven_kwargs": {}},
    "metrics": {"bins": 20, "ranges": {"nn_dist": [0.0, 3.5], "winding": [-3.5, 3.5]}},
    "figures": {"episode": None, "samples": 20},
    "out": "runs/eval/table1",
}

FEATURES = ("nn_dist", "winding")


# ------------------------------------------------------------------------------- features

def mean_walking_speed(positions: torch.Tensor, dt: float, valid: torch.Tensor, active: torch.Tensor) -> float:
    """Mean of :func:`~torchrl_crowd.eval.metrics.walking_speed` over the active humans (m/s).

    ``positions [..., T, A, 2]``, ``valid [..., T, A]``, ``active [..., A]`` (broadcastable).
    """
    speed = walking_speed(positions, dt, valid.expand(positions.shape[:-1]))
    speed = speed[active.expand(speed.shape) & ~torch.isnan(speed)]
    return float(speed.mean()) if speed.numel() else math.nan


def real_features(episodes: InteractionEpisodes) -> dict[str, torch.Tensor]:
    """The real trajectories' feature samples.

    Returns:
        ``{"nn_dist": [N_humans], "winding": [N_pairs]}``: per real human its minimum centre
        distance to the others of its episode (m), per pair ``i < j`` its winding angle (rad).
    """
    return _features(episodes.positions, episodes.valid, episodes.active)


def _features(positions: torch.Tensor, valid: torch.Tensor, active: torch.Tensor) -> dict[str, torch.Tensor]:
    """``positions [..., T, A, 2]``, ``valid [..., T, A]``, ``active [..., A]`` → flat feature samples."""
    nn_dist = min_separation(positions, valid)
    winding = pairwise_winding_angles(positions, valid)
    n_agents = active.shape[-1]
    upper = torch.triu(torch.ones(n_agents, n_agents, dtype=torch.bool, device=active.device), diagonal=1)
    pairs = active.unsqueeze(-1) & active.unsqueeze(-2) & upper
    nn_dist = nn_dist[active.expand(nn_dist.shape)]
    winding = winding[pairs.expand(winding.shape)]
    return {"nn_dist": nn_dist[~torch.isnan(nn_dist)], "winding": winding[~torch.isnan(winding)]}


@dataclass
class CrowdEvaluation:
    """How one crowd model re-enacts a set of real episodes.

    Attributes:
        model: its name.
        ade: ``[N_humans]`` ADE_k of every real human (m), the minimum over the samples.
        fde: ``[N_humans]`` FDE_k of every real human (m).
        collisions: total human–human contact onsets over all episodes × samples.
        goal_rate: fraction of simulated humans that reached their goal before their real arrival.
        speed: mean walking speed of the simulated humans over their real walking time (m/s).
        features: simulated feature samples (see :func:`real_features`) over all samples.
        distances: ``{"<feature>_wasserstein": …, "<feature>_intersection": …}`` to the real features.
        wall_time: seconds of simulation.
        replay: the raw replay (positions of every sample).
    """

    model: str
    ade: torch.Tensor
    fde: torch.Tensor
    collisions: int
    goal_rate: float
    speed: float
    features: dict[str, torch.Tensor]
    distances: dict[str, float]
    wall_time: float
    replay: ReplayResult = field(repr=False)

    def row(self) -> dict[str, Any]:
        """One table row (floats rounded for reading)."""
        row = {
            "model": self.model, "humans": int(self.ade.numel()), "runs": int(self.replay.positions.shape[0] * self.replay.samples),
            "ADE_mean": self.ade.mean().item(), "ADE_std": self.ade.std(correction=0).item(),
            "FDE_mean": self.fde.mean().item(), "FDE_std": self.fde.std(correction=0).item(),
            "collisions": self.collisions, "goal_rate": self.goal_rate, "speed": self.speed,
        }
        row.update(self.distances)
        row["sim_seconds"] = self.wall_time
        return row


def evaluate_crowd(
    episodes: InteractionEpisodes,
    crowd_model,
    *,
    name: str | None = None,
    samples: int = 20,
    sim_dt: float = 0.1,
    device: torch.device | str = "cpu",
    seed: int = 0,
    goal_tolerance: float = 0.1,
    bins: int = 20,
    ranges: Mapping[str, Sequence[float]] | None = None,
    env_kwargs: dict | None = None,
    progress: bool = False,
    fast: bool = True,
    num_threads: int | None = None,
) -> CrowdEvaluation:
    """Replay ``episodes`` ``samples`` times with ``crowd_model`` and score it against the real walks.

    Args:
        episodes: real interaction episodes (:func:`~torchrl_crowd.data.extract_interactions`).
        crowd_model: a crowd policy (rule-based or learned).
        name: the model's name in tables (default: its class name).
        samples: ``k`` of ADE_k / FDE_k.
        sim_dt: simulation step (s), a divisor of ``episodes.dt``.
        device: torch device.
        seed: seed of the replay.
        goal_tolerance: arrival distance of the simulated humans (m).
        bins: histogram bins of the intersection distance.
        ranges: feature -> ``(low, high)`` of the histogram (default: the joint range).
        env_kwargs: extra env options (see :func:`~torchrl_crowd.eval.replay.replay_episodes`).
        progress: print simulation progress.
        fast: the replay's fast loop (same metrics as the reference loop, less work; see
            :func:`~torchrl_crowd.eval.replay.replay_episodes`).
        num_threads: torch threads during the replay (``None``: unchanged).

    Returns:
        :class:`CrowdEvaluation`.
    """
    name = name or type(crowd_model).__name__
    result = replay_episodes(episodes, crowd_model, samples, sim_dt=sim_dt, device=device, seed=seed,
                             goal_tolerance=goal_tolerance, env_kwargs=env_kwargs, progress=progress, fast=fast,
                             num_threads=num_threads)
    real = episodes.to(device)
    ade, fde = ade_fde_k(result.positions, real.positions, real.valid)  # [E, A]
    simulated = _features(result.positions, real.valid.unsqueeze(1), real.active.unsqueeze(1))
    real_feats = real_features(real)
    distances = {}
    for feature in FEATURES:
        value_range = tuple(ranges[feature]) if ranges and feature in ranges else None
        if simulated[feature].numel() and real_feats[feature].numel():
            distances[f"{feature}_wasserstein"] = wasserstein_1d(simulated[feature], real_feats[feature])
            distances[f"{feature}_intersection"] = histogram_intersection(simulated[feature], real_feats[feature], bins, value_range)
        else:
            distances[f"{feature}_wasserstein"] = math.nan
            distances[f"{feature}_intersection"] = math.nan
    active_runs = real.active.unsqueeze(1).expand_as(result.reached_goal)
    return CrowdEvaluation(
        model=name,
        ade=ade[real.active], fde=fde[real.active],
        collisions=int(result.collisions.sum()),
        goal_rate=float(result.reached_goal[active_runs].double().mean()),
        speed=mean_walking_speed(result.positions, real.dt, real.valid.unsqueeze(1), active_runs),
        features=simulated,
        distances=distances,
        wall_time=result.wall_time,
        replay=result,
    )


# ------------------------------------------------------------------------------- robot

def evaluate_robot(env, policy, episodes: int = 500, *, max_steps: int | None = None) -> NavigationSummary:
    """Run a robot policy until ``episodes`` episodes are finished and summarise them (CrowdNav style).

    Each of the env's ``B`` batch entries contributes its first ``ceil(episodes / B)`` episodes (so
    short episodes are not over-represented); the first ``episodes`` of those, in env order, are
    kept. Envs auto-reset through ``env.step_and_maybe_reset``.

    Args:
        env: a TorchRL env with a ``"robot"`` group (a :class:`~torchrl_crowd.envs.CrowdEnv`, possibly
            wrapped, e.g. with :class:`~torchrl_crowd.transforms.CrowdDriver` moving the humans).
        policy: writes every action the env needs (``("robot", "action")``, and the humans' when no
            transform moves them).
        episodes: number of episodes to evaluate (>= 1).
        max_steps: safety bound on env steps (default: enough for every env to finish its quota at
            the env's time limit).

    Returns:
        :class:`~torchrl_crowd.eval.robot.NavigationSummary`; navigation time = env steps × ``dt``
        until the robot is done (the episode itself may last longer, e.g. until the humans finish).
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"evaluate_robot: episodes must be a positive int, got {episodes!r}")
    base = env.base_env if hasattr(env, "base_env") else env
    if "robot" not in getattr(base, "group_names", ["robot"]):
        raise ValueError("evaluate_robot: the env has no 'robot' group; build it with robot=True")
    n_envs = int(env.batch_size[0]) if len(env.batch_size) else 1
    dt = float(base.dt)
    quota = math.ceil(episodes / n_envs)
    if max_steps is None:
        max_steps = quota * (int(round(base.time_limit / dt)) + 1) + 1
    device = env.device
    finished = torch.zeros(n_envs, dtype=torch.long, device=device)
    records = torch.zeros(n_envs, quota, 3, dtype=torch.float64, device=device)  # reached, collided, time
    reached = torch.zeros(n_envs, dtype=torch.bool, device=device)
    collided = torch.zeros(n_envs, dtype=torch.bool, device=device)
    steps = torch.zeros(n_envs, dtype=torch.long, device=device)
    robot_steps = torch.full((n_envs,), -1, dtype=torch.long, device=device)
    with torch.no_grad():
        td = env.reset()
        for _ in range(max_steps):
            if bool((finished >= quota).all()):
                break
            td = policy(td)
            stepped, td = env.step_and_maybe_reset(td)
            after = stepped.get("next")
            steps += 1
            reached |= after.get(("robot", "info", "reached_goal")).reshape(n_envs, -1).any(-1)
            collided |= after.get(("robot", "info", "collided")).reshape(n_envs, -1).any(-1)
            # the robot's own time: the episode may go on after it finished (humans still walking)
            robot_done = after.get(("robot", "done")).reshape(n_envs, -1).all(-1)
            robot_steps = torch.where(robot_done & (robot_steps < 0), steps, robot_steps)
            done = after.get("done").reshape(n_envs)
            record = done & (finished < quota)
            if bool(record.any()):
                index = torch.nonzero(record).flatten()
                slot = finished[index]
                records[index, slot, 0] = reached[index].double()
                records[index, slot, 1] = collided[index].double()
                finish = torch.where(robot_steps[index] >= 0, robot_steps[index], steps[index])
                records[index, slot, 2] = finish.double() * dt
            finished += done.long()
            reached &= ~done
            collided &= ~done
            steps = torch.where(done, torch.zeros_like(steps), steps)
            robot_steps = torch.where(done, torch.full_like(robot_steps, -1), robot_steps)
        else:
            if not bool((finished >= quota).all()):
                raise RuntimeError(f"evaluate_robot: episodes did not finish within max_steps={max_steps}")
    flat = records.reshape(-1, 3)[:episodes]
    return summarize_navigation(flat[:, 0].bool(), flat[:, 1].bool(), flat[:, 2])


# ------------------------------------------------------------------------------- recipe

def _project_root(recipe_path: Path) -> Path:
    for parent in recipe_path.resolve().parents:
        if (parent / "pyproject.toml").is_file():
            return parent
    return Path.cwd()


#: recipe mappings whose keys are free (not checked against DEFAULT_RECIPE)
_FREE_FORM = ("data.scenes", "data.columns", "replay.env", "metrics.ranges", "models.learned_kwargs",
              "models.data_driven_kwargs")


def load_eval_recipe(path: str | Path, overrides: Sequence[str] = ()) -> tuple[dict, Path]:
    """Read an eval recipe, fill in :data:`DEFAULT_RECIPE`, apply ``key.path=value`` overrides.

    Args:
        path: the YAML file.
        overrides: e.g. ``["data.root=/data/eth_ucy", "replay.samples=5"]``.

    Returns:
        ``(recipe dict, project root)``; relative paths in the recipe are relative to the project
        root (the first folder above the recipe holding ``pyproject.toml``).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"eval: no recipe file {str(path)!r}")
    with path.open("r", encoding="utf-8") as handle:
        user = yaml.safe_load(handle) or {}
    if not isinstance(user, Mapping):
        raise ValueError(f"eval: {path} must hold a YAML mapping")
    recipe = merge_defaults(DEFAULT_RECIPE, user, what="eval recipe", free_form=_FREE_FORM,
                            kwarg_maps=("models.learned_kwargs",))
    for override in overrides:
        apply_override(recipe, override, what="eval", example="replay.samples=5", free_form=_FREE_FORM)
    _check_data_keys(recipe, path)
    workers = recipe["replay"]["workers"]
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"eval recipe: replay.workers must be an int >= 1 (processes the models are split over), "
                         f"got {workers!r}; fix: replay.workers=1 evaluates in this process")
    return recipe, _project_root(path)


def _check_data_keys(recipe: dict, path: Path) -> None:
    """The ``data`` and ``interactions`` sections, checked before anything is read or written."""
    data = recipe["data"]
    if not isinstance(data["scenes"], Mapping) or not data["scenes"]:
        raise RecipeError(f"data.scenes: {path} lists no scenes; map scene names to files under data.root, "
                          "e.g. data.scenes={zara1: [raw/all_data/crowds_zara01.txt]}")
    for scene, files in data["scenes"].items():
        files = [files] if isinstance(files, str) else files
        if not isinstance(files, list) or not files or not all(isinstance(file, str) and file for file in files):
            raise RecipeError(f"data.scenes.{scene} must be a file or a list of files under data.root, got {files!r}")
    if not isinstance(data["root"], str) or not data["root"]:
        raise RecipeError(f"data.root must be the folder holding the recordings, got {data['root']!r}")
    validate_loader_options(data["format"], frame_rate=data["frame_rate"], columns=data["columns"],
                            delimiter=data["delimiter"], length_unit=data["length_unit"], key_prefix="data.",
                            error=RecipeError)
    validate_interaction_options(recipe["interactions"], key_prefix="interactions.", error=RecipeError)


def _resolve(root: Path, value: str | Path) -> Path:
    value = Path(value).expanduser()
    return value if value.is_absolute() else (root / value)


def _load_models(recipe: dict, root: Path, device) -> list[tuple[str, Any]]:
    from torchrl_crowd import crowds

    models = []
    for name in recipe["models"]["rule_based"] or []:
        models.append((name, crowds.get(name)))
    for entry in recipe["models"]["data_driven"] or []:  # SPDiff, trained on real walks
        resolved = _resolve(root, entry)
        target = str(resolved) if resolved.exists() else str(entry)
        try:
            model = crowds.SPDiff.load(target, device=device, **(recipe["models"]["data_driven_kwargs"] or {}))
        except FileNotFoundError as error:
            raise FileNotFoundError(f"eval: models.data_driven entry {entry!r} not found ({error})") from None
        except TypeError as error:
            raise ValueError(f"eval: models.data_driven_kwargs {recipe['models']['data_driven_kwargs']!r}: {error}; "
                             "valid keys: sampler, sample_steps, eta, kinematics, seed, contact_guidance, "
                             "contact_margin") from None
        models.append((str(entry), model))
    explicit = list(recipe["models"]["learned"] or [])
    from_glob = []
    pattern = recipe["models"]["learned_glob"]
    if pattern:
        from_glob = sorted(glob.glob(str(_resolve(root, pattern)), recursive=True))
        if not from_glob:
            print(f"eval: models.learned_glob {pattern!r} matches no checkpoint; no learned crowd from it")
    if explicit or from_glob:
        learned_crowd = getattr(crowds, "LearnedCrowd", None)
        if learned_crowd is None:
            raise RuntimeError("eval: learned checkpoints are listed but torchrl_crowd.crowds.LearnedCrowd is not available")
        seen = set()
        for entry in explicit + from_glob:
            # a path (relative to the project root) or a name of the package zoo
            resolved = _resolve(root, entry)
            target = str(resolved) if resolved.exists() else str(entry)
            if target in seen:
                continue
            seen.add(target)
            try:
                model = learned_crowd.load(target, device=device, **recipe["models"]["learned_kwargs"])
            except FileNotFoundError as error:
                raise FileNotFoundError(f"eval: learned checkpoint {entry!r} not found ({error}); fix models.learned "
                                        "or train it first") from None
            path = Path(target)
            # RUN_DIR/checkpoints/last.pt -> RUN_DIR's name; a run directory or a zoo name as given (a dot in
            # a directory's name is not a file suffix); any other checkpoint file -> its stem
            if path.parent.name == "checkpoints":
                label = path.parent.parent.name
            else:
                label = path.stem if path.is_file() else str(entry)
            models.append((label, model))
    if not models:
        raise ValueError("eval: no crowd model to evaluate; list models.rule_based or models.learned")
    return models


def _load_episodes(recipe: dict, root: Path) -> InteractionEpisodes:
    data = recipe["data"]
    data_root = _resolve(root, data["root"])
    if not data_root.is_dir():
        raise FileNotFoundError(f"eval: data.root {str(data_root)!r} does not exist; pass data.root=/path/to/eth_ucy")
    recordings, names = [], []
    for scene, files in data["scenes"].items():
        files = [files] if isinstance(files, str) else list(files)
        for file in files:
            recordings.append(load_trajectories(_resolve(data_root, file), data["format"], frame_rate=data["frame_rate"],
                                                columns=data["columns"], delimiter=data["delimiter"],
                                                length_unit=data["length_unit"]))
            names.append(scene)
    episodes, report = extract_interactions(recordings, scene_names=names, return_report=True, **recipe["interactions"])
    if len(episodes) == 0:
        raise ValueError(f"eval: no interaction episode in data.scenes: {report.explain('interactions.')}")
    return episodes


# ------------------------------------------------------------------------------- outputs

_COLUMNS = ["model", "humans", "runs", "ADE_mean", "ADE_std", "FDE_mean", "FDE_std", "collisions", "goal_rate",
            "speed", "nn_dist_wasserstein", "nn_dist_intersection", "winding_wasserstein", "winding_intersection", "sim_seconds"]


def _write_tables(rows: list[dict], out: Path, samples: int, n_episodes: int, scenes: list[str],
                  learned_kwargs: Mapping | None = None) -> None:
    with (out / "table1.csv").open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=_COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow({key: row.get(key, "") for key in _COLUMNS})
    k = samples
    lines = [
        f"Replay of {n_episodes} real interaction episodes ({', '.join(scenes)}), {k} samples each.",
        "",
        f"| model | ADE{k} [m] | FDE{k} [m] | # collisions | at goal | speed [m/s] | W1 nn-dist [m] | HI nn-dist | W1 winding [rad] | HI winding |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['model']} | {row['ADE_mean']:.3f} ± {row['ADE_std']:.3f} | {row['FDE_mean']:.3f} ± {row['FDE_std']:.3f} "
            f"| {row['collisions']} | {row['goal_rate']:.2f} | {row['speed']:.2f} | {row['nn_dist_wasserstein']:.3f} | {row['nn_dist_intersection']:.3f} "
            f"| {row['winding_wasserstein']:.3f} | {row['winding_intersection']:.3f} |"
        )
    lines += ["", "ADE/FDE: mean ± std over real humans of the minimum over the samples. # collisions: human–human",
              "contact onsets over all runs (the real row counts the real walks with the same radii).",
              "speed: mean walking speed over each person's real walking time.",
              "W1: 1-D Wasserstein distance to the real feature distribution (0 is best); HI: histogram",
              "intersection with it (1 is best)."]
    if learned_kwargs is not None:
        lines.append(f"Learned crowds: LearnedCrowd.load options {dict(learned_kwargs)} (sample=False: the policy's "
                     "deterministic action; models.learned_kwargs.sample=true samples it as in training).")
    (out / "table1.md").write_text("\n".join(lines) + "\n", encoding="utf-8")


def _pick_episode(episodes: InteractionEpisodes, requested: int | None) -> int:
    if requested is not None:
        if not (0 <= requested < len(episodes)):
            raise ValueError(f"eval: figures.episode={requested} is outside 0..{len(episodes) - 1}")
        return requested
    # the two-person episode whose pair winds most: a clear pass reads best
    winding = pairwise_winding_angles(episodes.positions, episodes.valid)[..., 0, 1].abs()
    two = episodes.active.sum(-1) == 2
    winding = torch.where(two & ~torch.isnan(winding), winding, torch.full_like(winding, -1.0))
    return int(winding.argmax())


def _recipe_table(path: str) -> Any:
    """The recipe's top-level ``table`` key (``None`` when absent or the file is not a readable YAML mapping)."""
    try:
        user = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError):
        return None
    return user.get("table") if isinstance(user, Mapping) else None


def _evaluate_models(episodes: InteractionEpisodes, models: list[tuple[str, Any]], options: dict, workers: int):
    """``(name, CrowdEvaluation)`` of every model, in order; with ``workers > 1`` the models are split over that
    many spawned processes. Every replay is seeded by ``options["seed"]`` (and runs on ``options["num_threads"]``
    threads), so the evaluations equal those of one process."""
    if workers <= 1 or len(models) <= 1:
        for name, model in models:
            yield name, evaluate_crowd(episodes, model, name=name, **options)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    threads = options["num_threads"] or torch.get_num_threads()
    with ProcessPoolExecutor(min(workers, len(models)), mp_context=multiprocessing.get_context("spawn"),
                             initializer=torch.set_num_threads, initargs=(threads,)) as pool:
        futures = [(name, pool.submit(evaluate_crowd, episodes, model, name=name, **options)) for name, model in models]
        for name, future in futures:
            yield name, future.result()


def replay_options(recipe: Mapping[str, Any]) -> dict[str, Any]:
    """The keyword arguments of :func:`evaluate_crowd` that a loaded Table I recipe sets (``replay`` and
    ``metrics`` sections): every caller replays with the same protocol."""
    replay_cfg, metric_cfg = recipe["replay"], recipe["metrics"]
    return dict(samples=replay_cfg["samples"], sim_dt=replay_cfg["sim_dt"], device=replay_cfg["device"],
                seed=replay_cfg["seed"], goal_tolerance=replay_cfg["goal_tolerance"], bins=metric_cfg["bins"],
                ranges=metric_cfg["ranges"], env_kwargs=replay_cfg["env"], fast=replay_cfg["fast"],
                num_threads=replay_cfg["num_threads"])


def run_eval(recipe_path: str | Path, overrides: Sequence[str] = (), out: str | Path | None = None) -> int:
    """Run an eval recipe (what ``torchrl-crowd eval RECIPE [--out DIR] [key.path=value ...]`` does).

    A recipe with ``table: table2`` runs :mod:`torchrl_crowd.eval.table2` (exit 2 with one line on
    stderr for a bad Table II recipe); any other recipe is a Table I recipe (module docstring).

    Args:
        recipe_path: eval recipe YAML, e.g. ``recipes/eval/table1.yaml``.
        overrides: ``key.path=value`` strings.
        out: output folder (default: the recipe's ``out``, relative to the project root).

    Returns:
        The exit status (0 on success).
    """
    from torchrl_crowd.eval.figures import plot_episodes, plot_feature_histograms, plot_replay_trajectories

    recipe_path, overrides = str(recipe_path), list(overrides)
    table = _recipe_table(recipe_path)
    if table is not None:  # `table: table2` selects the robot-navigation runner; Table I recipes have no such key
        if table != "table2":
            print(f"torchrl-crowd eval: table: unknown table {table!r}; choose 'table2' (a Table I recipe has no "
                  f"'table' key).", file=sys.stderr)
            return 2
        from torchrl_crowd.eval.table2 import cli as table2_cli

        return table2_cli(recipe_path, overrides, out)

    recipe, root = load_eval_recipe(recipe_path, overrides)
    from torchrl_crowd.train import tune_malloc

    tune_malloc()  # the replay's per-step scans are MB-sized: keep them on the heap (DESIGN §6)
    out = Path(out) if out else _resolve(root, recipe["out"])
    device = recipe["replay"]["device"]
    started = time.perf_counter()

    episodes = _load_episodes(recipe, root)  # a bad data.root or file fails before the out directory is made
    out.mkdir(parents=True, exist_ok=True)
    print(f"eval: {episodes.summary()} from {sorted(set(episodes.scenes))}")
    plot_episodes(episodes, out / "episodes.png", max_episodes=16,
                  title=f"Real interaction episodes (first 16 of {len(episodes)}), window {episodes.window_size:g} m")
    models = _load_models(recipe, root, device)
    print(f"eval: models {[name for name, _ in models]}")

    real = real_features(episodes)
    real_row = {"model": "real", "humans": int(episodes.active.sum()), "runs": len(episodes),
                "ADE_mean": 0.0, "ADE_std": 0.0, "FDE_mean": 0.0, "FDE_std": 0.0,
                "collisions": int(count_collisions(episodes.positions, episodes.radii, episodes.valid, swept=True).sum()),
                "goal_rate": 1.0, "speed": mean_walking_speed(episodes.positions, episodes.dt, episodes.valid, episodes.active),
                "nn_dist_wasserstein": 0.0, "nn_dist_intersection": 1.0,
                "winding_wasserstein": 0.0, "winding_intersection": 1.0, "sim_seconds": 0.0}
    rows, evaluations = [real_row], {}
    replay_cfg, metric_cfg = recipe["replay"], recipe["metrics"]
    options = replay_options(recipe)
    for name, evaluation in _evaluate_models(episodes, models, options, replay_cfg["workers"]):
        evaluations[name] = evaluation
        row = evaluation.row()
        rows.append(row)
        print(f"eval: {name:<18} ADE{replay_cfg['samples']} {row['ADE_mean']:.3f} ± {row['ADE_std']:.3f}  "
              f"FDE {row['FDE_mean']:.3f} ± {row['FDE_std']:.3f}  collisions {row['collisions']}  "
              f"({evaluation.wall_time:.1f} s)", flush=True)

    scenes = sorted(set(episodes.scenes))
    learned = any(hasattr(model, "recipe") for _, model in models)
    _write_tables(rows, out, replay_cfg["samples"], len(episodes), scenes,
                  recipe["models"]["learned_kwargs"] if learned else None)
    ranges = {key: tuple(value) for key, value in (metric_cfg["ranges"] or {}).items()}
    plot_feature_histograms(real, {name: ev.features for name, ev in evaluations.items()}, out / "features.png",
                            bins=metric_cfg["bins"], ranges=ranges,
                            title=f"Trajectory features: real ({len(episodes)} episodes) vs simulated ({replay_cfg['samples']} samples each)")
    index = _pick_episode(episodes, recipe["figures"]["episode"])
    plot_replay_trajectories(
        episodes.positions[index], episodes.valid[index], episodes.goals[index], episodes.radii[index],
        {name: ev.replay.positions[index].cpu() for name, ev in evaluations.items()}, out / "trajectories.png",
        window_size=episodes.window_size, max_samples=recipe["figures"]["samples"],
        title=f"Episode {index} ({episodes.scenes[index]}, t = {float(episodes.start_times[index]):.1f} s): real vs simulated",
    )
    summary = {"recipe": str(Path(recipe_path)), "episodes": len(episodes), "scenes": scenes,
               "models": [name for name, _ in models], "rows": rows, "figure_episode": index,
               "seconds": time.perf_counter() - started, "config": recipe}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str), encoding="utf-8")
    print(f"eval: wrote table1.csv, table1.md, features.png, trajectories.png, episodes.png, summary.json "
          f"to {out} in {summary['seconds']:.1f} s")
    return 0


def __getattr__(name: str):
    # the command line is torchrl_crowd._cli.eval (library modules hold no argparse); the old name still imports
    if name == "main":
        from torchrl_crowd._cli.eval import main

        return main
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
