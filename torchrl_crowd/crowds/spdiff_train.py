"""Training of :class:`~torchrl_crowd.crowds.SPDiff` on real trajectories (``recipes/crowd/spdiff.yaml``).

``torchrl-crowd train recipes/crowd/spdiff.yaml [key=value ...] [--out DIR] [--resume]`` lands
here (the recipe's ``run.learner: spdiff``). The loop, top to bottom:

1. :func:`build_samples` turns every recording (``data.train``; ``data.val`` for the validation
   loss) into one sample per person and data step ``t`` that has a velocity before and after
   ``t``: the last ``K`` velocities, a destination, ``v_pref``, the ``M`` nearest neighbours at
   ``t`` and the target acceleration ``a_t = (v_{t→t+1} − v_{t−1→t}) / Δ``.
2. Each gradient step draws a batch, a diffusion step ``t ~ U{1…T}`` and Gaussian noise per
   sample and regresses the clean acceleration (the original's ``x₀`` objective, MSE in units of
   the training data's acceleration std).
3. Every iteration (``optim.steps_per_iteration`` steps) appends a row to ``metrics.csv``
   (train loss, validation loss at fixed steps and noise, ``τ``, samples seen, wall-clock) and
   writes ``checkpoints/last.pt`` (weights, optimizer, RNG); ``--resume`` continues from it.
   The checkpoint with the lowest validation loss is also kept as ``checkpoints/best.pt``: with
   44 k training samples the model overfits after ~20 minutes (the validation loss rises again).
4. :func:`export_to_zoo` writes the fp16 weights of ``best.pt`` and a JSON card into the package zoo.

Destinations: the original reads each person's next way-point; here, with probability
``data.final_goal_fraction`` the end of the person's track, otherwise its position
``U{goal_horizon}`` steps ahead (clipped to the track's end), so that the model learns to walk to
near goals (the replay's goals are where people leave a 3.5 m window) as well as far ones.
"""
from __future__ import annotations

import copy
import json
import math
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import torch
import yaml

from torchrl_crowd._nested_recipe import apply_override, merge_defaults
from torchrl_crowd.crowds.spdiff import SPDiff, SPDiffConfig, SPDiffDenoiser, NoiseSchedule, neighbour_context, FORMAT

__all__ = ["DEFAULT_RECIPE", "load_spdiff_recipe", "build_samples", "SampleSet", "diffusion_loss", "train_spdiff",
           "export_to_zoo", "is_spdiff_recipe"]

#: every key of an SPDiff recipe, with its default
DEFAULT_RECIPE: dict[str, Any] = {
    "run": {"name": "spdiff_ucy", "learner": "spdiff", "out_dir": "runs/spdiff/ucy", "seed": 0, "threads": 1,
            "max_minutes": 40.0, "device": "cpu"},
    "data": {
        "root": "../shared/data/eth_ucy",
        "train": ["raw/train/crowds_zara01_train.txt", "raw/train/crowds_zara02_train.txt",
                  "raw/train/students001_train.txt", "raw/train/students003_train.txt"],
        "val": ["raw/val/crowds_zara01_val.txt", "raw/val/crowds_zara02_val.txt",
                "raw/val/students001_val.txt", "raw/val/students003_val.txt"],
        "goal_horizon": [3, 15],
        "final_goal_fraction": 0.5,
        "v_pref_quantile": 0.9,
    },
    "model": {k: v for k, v in asdict(SPDiffConfig()).items() if k not in ("acceleration_scale",)},
    "optim": {"lr": 1.0e-3, "weight_decay": 1.0e-5, "batch_size": 512, "steps_per_iteration": 200, "iterations": 60,
              "val_samples": 4096},
    "checkpoint": {"keep": 3},
}


class SpdiffRecipeError(ValueError):
    """A bad SPDiff recipe key or value; the message names it and the fix."""


def is_spdiff_recipe(path: str | Path) -> bool:
    """Whether a YAML file is an SPDiff recipe (``run.learner: spdiff``)."""
    try:
        user = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):  # the recipe loader reports these with the key
        return False
    return isinstance(user, Mapping) and isinstance(user.get("run"), Mapping) and user["run"].get("learner") == "spdiff"


def load_spdiff_recipe(path: str | Path, overrides: Sequence[str] = ()) -> dict:
    """Reads an SPDiff recipe, fills in :data:`DEFAULT_RECIPE` and applies ``key.path=value`` overrides.

    Raises:
        SpdiffRecipeError: an unknown key, a malformed override or a bad value (named in the message).
    """
    user = yaml.safe_load(Path(path).read_text(encoding="utf-8")) or {}
    if not isinstance(user, Mapping):
        raise SpdiffRecipeError(f"spdiff recipe {path}: must hold a YAML mapping")
    recipe = merge_defaults(DEFAULT_RECIPE, user, what="spdiff recipe", error=SpdiffRecipeError)
    for override in overrides:
        apply_override(recipe, override, what="spdiff recipe", example="optim.iterations=5", error=SpdiffRecipeError)
    _validate(recipe)
    return recipe


def _validate(recipe: dict) -> None:
    data, optim = recipe["data"], recipe["optim"]
    if recipe["run"]["learner"] != "spdiff":
        raise SpdiffRecipeError(f"run.learner must be 'spdiff' in an SPDiff recipe, got {recipe['run']['learner']!r}")
    for key in ("train", "val"):
        files = data[key]
        if not isinstance(files, list) or not all(isinstance(f, str) and f for f in files) or (key == "train" and not files):
            raise SpdiffRecipeError(f"data.{key} must be a list of recording files under data.root, got {files!r}")
    horizon = data["goal_horizon"]
    if not (isinstance(horizon, list) and len(horizon) == 2 and all(isinstance(h, int) and h >= 1 for h in horizon)
            and horizon[0] <= horizon[1]):
        raise SpdiffRecipeError(f"data.goal_horizon must be [low, high] data steps with 1 <= low <= high, got {horizon!r}")
    if not 0.0 <= float(data["final_goal_fraction"]) <= 1.0:
        raise SpdiffRecipeError(f"data.final_goal_fraction must lie in [0, 1], got {data['final_goal_fraction']!r}")
    if not 0.0 < float(data["v_pref_quantile"]) <= 1.0:
        raise SpdiffRecipeError(f"data.v_pref_quantile must lie in (0, 1], got {data['v_pref_quantile']!r}")
    for key in ("batch_size", "steps_per_iteration", "iterations", "val_samples"):
        if isinstance(optim[key], bool) or not isinstance(optim[key], int) or optim[key] < 1:
            raise SpdiffRecipeError(f"optim.{key} must be a positive int, got {optim[key]!r}")
    if not float(optim["lr"]) > 0:
        raise SpdiffRecipeError(f"optim.lr must be > 0, got {optim['lr']!r}")
    if not float(recipe["run"]["max_minutes"]) > 0:
        raise SpdiffRecipeError(f"run.max_minutes must be > 0, got {recipe['run']['max_minutes']!r}")
    try:
        SPDiffConfig(**recipe["model"])
    except (TypeError, ValueError) as err:
        raise SpdiffRecipeError(f"model: {err}") from None


# ------------------------------------------------------------------------------ data
class SampleSet(dict):
    """Training samples, a dict of tensors with a common first dimension ``N``.

    Keys: ``position [N, 2]``, ``goal [N, 2]``, ``v_pref [N]``, ``history [N, K, 2]``,
    ``neighbour_position [N, M, 2]``, ``neighbour_velocity [N, M, 2]``, ``neighbour_mask [N, M]``,
    ``acceleration [N, 2]`` (m/s², the target) — metres and seconds, each recording's own frame.
    """

    def __len__(self) -> int:  # noqa: D105 - the number of samples, not of keys
        return int(self["position"].shape[0])

    def take(self, index: torch.Tensor) -> dict[str, torch.Tensor]:
        """The samples at ``index`` (``[n]`` int64)."""
        return {key: value[index] for key, value in self.items()}


def _run_ends(present: np.ndarray) -> np.ndarray:
    """``[T, P]`` int: the last frame of the unbroken presence run holding each present ``(t, p)``."""
    n_frames = present.shape[0]
    ends = np.full(present.shape, -1, dtype=np.int64)
    ends[-1] = np.where(present[-1], n_frames - 1, -1)
    for t in range(n_frames - 2, -1, -1):
        ends[t] = np.where(present[t], np.where(present[t + 1], ends[t + 1], t), -1)
    return ends


def build_samples(recordings: Sequence, config: SPDiffConfig, goal_horizon: Sequence[int] = (3, 15),
                  final_goal_fraction: float = 0.5, v_pref_quantile: float = 0.9, seed: int = 0) -> SampleSet:
    """One sample per person and data step with a velocity before and after it (module docstring).

    Args:
        recordings: :class:`~torchrl_crowd.data.Trajectories`, resampled to ``config.model_dt`` here.
        config: the model's input sizes (``history``, ``neighbours``, ``neighbour_radius``, ``model_dt``).
        goal_horizon: ``[low, high]`` data steps ahead of a near destination.
        final_goal_fraction: probability that the destination is the end of the person's track.
        v_pref_quantile: ``v_pref`` is this quantile of the person's step speeds over its track.
        seed: seeds the destination draws.

    Returns:
        :class:`SampleSet`.
    """
    rng = np.random.default_rng(seed)
    parts: list[dict[str, torch.Tensor]] = []
    dt = config.model_dt
    for recording in recordings:
        recording = recording.resample(dt)
        present = recording.present.numpy()
        positions = torch.nan_to_num(recording.positions.float(), nan=0.0)
        n_frames, n_people = present.shape
        if n_frames < 3:
            continue
        # velocity[t] is the step t -> t+1
        moving = present[1:] & present[:-1]  # [T-1, P]
        velocity = (positions[1:] - positions[:-1]) / dt
        velocity = velocity * torch.as_tensor(moving).unsqueeze(-1)
        speeds = velocity.norm(dim=-1).numpy()
        v_pref = np.array([np.quantile(speeds[moving[:, p], p], v_pref_quantile) if moving[:, p].any() else 0.0
                           for p in range(n_people)], dtype=np.float32)
        ends = _run_ends(present)
        # decision frames t (1 … T-2) with a velocity before (t-1 -> t) and after (t -> t+1)
        valid = moving[:-1] & moving[1:]  # [T-2, P] for t = 1 … T-2
        frames, people = np.nonzero(valid)
        frames = frames + 1
        if frames.size == 0:
            continue
        # history: velocities t-K … t-1, oldest first, a gap repeats the oldest velocity seen
        history = torch.zeros(frames.size, config.history, 2)
        current = velocity[frames - 1, people]
        history[:, -1] = current
        chain = np.ones(frames.size, dtype=bool)
        for back in range(2, config.history + 1):
            index = frames - back
            ok = chain & (index >= 0)
            ok[ok] = moving[index[ok], people[ok]]
            previous = history[:, -back + 1]
            taken = velocity[np.clip(index, 0, None), people]
            history[:, -back] = torch.where(torch.as_tensor(ok).unsqueeze(-1), taken, previous)
            chain = ok
        acceleration = (velocity[frames, people] - current) / dt
        # destinations
        end = ends[frames, people]
        near = np.minimum(frames + rng.integers(goal_horizon[0], goal_horizon[1] + 1, size=frames.size), end)
        goal_frame = np.where(rng.random(frames.size) < final_goal_fraction, end, near)
        goal = positions[goal_frame, people]
        # neighbours at t: everyone present at t with a velocity t-1 -> t
        has_velocity = torch.zeros(n_frames, n_people, dtype=torch.bool)
        has_velocity[1:] = torch.as_tensor(moving)
        frame_velocity = torch.zeros(n_frames, n_people, 2)
        frame_velocity[1:] = velocity
        unique_frames = np.unique(frames)
        neighbour_position = torch.zeros(frames.size, config.neighbours, 2)
        neighbour_velocity = torch.zeros(frames.size, config.neighbours, 2)
        neighbour_mask = torch.zeros(frames.size, config.neighbours, dtype=torch.bool)
        chunk = max(1, 2_000_000 // max(1, n_people * n_people))
        for start in range(0, unique_frames.size, chunk):
            block = torch.as_tensor(unique_frames[start:start + chunk])
            n_pos, n_vel, n_mask, _ = neighbour_context(positions[block], frame_velocity[block], has_velocity[block],
                                                     n_people, config.neighbours, config.neighbour_radius)
            lookup = np.searchsorted(unique_frames[start:start + chunk], frames)
            inside = (lookup < block.numel()) & (unique_frames[start:start + chunk][np.clip(lookup, 0, block.numel() - 1)] == frames)
            rows = np.nonzero(inside)[0]
            neighbour_position[rows] = n_pos[lookup[rows], people[rows]]
            neighbour_velocity[rows] = n_vel[lookup[rows], people[rows]]
            neighbour_mask[rows] = n_mask[lookup[rows], people[rows]]
        parts.append({
            "position": positions[frames, people], "goal": goal, "v_pref": torch.as_tensor(v_pref[people]),
            "history": history, "neighbour_position": neighbour_position, "neighbour_velocity": neighbour_velocity,
            "neighbour_mask": neighbour_mask, "acceleration": acceleration,
        })
    if not parts:
        raise ValueError("build_samples: no person has three consecutive rows in these recordings; nothing to train on")
    return SampleSet({key: torch.cat([part[key] for part in parts]) for key in parts[0]})


# ------------------------------------------------------------------------------ loss
def diffusion_loss(denoiser: SPDiffDenoiser, schedule: NoiseSchedule, batch: Mapping[str, torch.Tensor],
                   step: torch.Tensor | None = None, noise: torch.Tensor | None = None,
                   generator: torch.Generator | None = None) -> torch.Tensor:
    """Mean squared error of the clean-acceleration estimate (diffusion units) on one batch.

    Args:
        denoiser: the network.
        schedule: its noise schedule.
        batch: :class:`SampleSet` entries for ``n`` samples.
        step: ``[n]`` diffusion steps (default: uniform in ``1 … T``).
        noise: ``[n, 2]`` Gaussian noise (default: drawn).
        generator: RNG of the default draws.

    Returns:
        Scalar loss.
    """
    clean = batch["acceleration"] / denoiser.config.acceleration_scale
    n = clean.shape[0]
    if step is None:
        step = torch.randint(1, schedule.steps + 1, (n,), generator=generator, device=clean.device)
    if noise is None:
        noise = torch.randn(clean.shape, generator=generator, device=clean.device)
    noisy = schedule.add_noise(clean, step, noise)
    estimate = denoiser(noisy, step, batch["position"], batch["goal"], batch["v_pref"], batch["history"],
                        batch["neighbour_position"], batch["neighbour_velocity"], batch["neighbour_mask"])
    return (estimate - clean).pow(2).sum(-1).mean()


# ------------------------------------------------------------------------------ the loop
def _load_recordings(root: Path, files: Sequence[str]) -> list:
    from torchrl_crowd.data import load_trajectories

    if not root.is_dir():
        raise FileNotFoundError(f"spdiff: data.root {str(root)!r} does not exist; pass data.root=/path/to/eth_ucy")
    return [load_trajectories(root / file) for file in files]


def _project_root(recipe_path: Path | None) -> Path:
    if recipe_path is not None:
        for parent in recipe_path.resolve().parents:
            if (parent / "pyproject.toml").is_file():
                return parent
    return Path.cwd()


def _without_budget(recipe: dict) -> dict:
    """The recipe without the keys a resumed run may extend (``optim.iterations``, ``run.max_minutes``, ``run.out_dir``)."""
    stripped = copy.deepcopy(recipe)
    stripped["optim"].pop("iterations", None)
    stripped["run"].pop("max_minutes", None)
    stripped["run"].pop("out_dir", None)  # a run directory may be moved
    return stripped


def train_spdiff(recipe: dict, out_dir: str | Path, resume: bool = False, recipe_path: str | Path | None = None,
                 progress: bool = True) -> dict[str, Any]:
    """Trains an SPDiff denoiser as the recipe says; see the module docstring.

    Args:
        recipe: from :func:`load_spdiff_recipe`.
        out_dir: run directory (``recipe.yaml``, ``metrics.csv``, ``checkpoints/``).
        resume: continue from ``out_dir/checkpoints/last.pt`` (same recipe).
        recipe_path: the recipe file; relative data paths are taken from its project root.
        progress: print one line per iteration.

    Returns:
        Summary: iterations, samples seen, final train / validation loss, wall-clock seconds.
    """
    from torchrl_crowd.hooks.checkpoint import Checkpointer, restore_rng_state
    from torchrl_crowd.logging import RunLogger

    run, data, optim_cfg = recipe["run"], recipe["data"], recipe["optim"]
    out_dir = Path(out_dir)
    device = torch.device(run["device"])
    torch.set_num_threads(int(run["threads"]))
    torch.manual_seed(int(run["seed"]))
    root = Path(data["root"]).expanduser()
    if not root.is_absolute():
        root = _project_root(Path(recipe_path) if recipe_path else None) / root
    checkpointer = Checkpointer(out_dir / "checkpoints", every=1, keep=int(recipe["checkpoint"]["keep"]))
    state = None
    if resume:
        _, state = checkpointer.load_latest(map_location=device)
        if state.get("format") != FORMAT:
            raise ValueError(f"spdiff: {out_dir} does not hold an SPDiff checkpoint")
        if _without_budget(state["recipe"]) != _without_budget(recipe):
            raise ValueError("spdiff: --resume with a recipe other than the run's (only optim.iterations, "
                             "run.max_minutes and run.out_dir may change); resume with the run's recipe.yaml and overrides")
    elif checkpointer.last_path.exists():
        raise FileExistsError(f"spdiff: {out_dir} already holds a run; pass --resume to continue it or another --out")
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "recipe.yaml").write_text(yaml.safe_dump(recipe, sort_keys=False), encoding="utf-8")

    started = time.perf_counter()
    base_config = SPDiffConfig(**recipe["model"])
    train_set = build_samples(_load_recordings(root, data["train"]), base_config, data["goal_horizon"],
                              data["final_goal_fraction"], data["v_pref_quantile"], seed=int(run["seed"]))
    val_set = build_samples(_load_recordings(root, data["val"]), base_config, data["goal_horizon"],
                            data["final_goal_fraction"], data["v_pref_quantile"], seed=int(run["seed"]) + 1) \
        if data["val"] else None
    prep_seconds = time.perf_counter() - started
    scale = float(state["config"]["acceleration_scale"]) if state else float(train_set["acceleration"].std())
    config = SPDiffConfig(**{**recipe["model"], "acceleration_scale": scale})
    denoiser = SPDiffDenoiser(config).to(device)
    schedule = NoiseSchedule(config.diffusion_steps, config.beta_start, config.beta_end).to(device)
    optimizer = torch.optim.Adam(denoiser.parameters(), lr=float(optim_cfg["lr"]), weight_decay=float(optim_cfg["weight_decay"]))
    train_set = SampleSet({k: v.to(device) for k, v in train_set.items()})
    # fixed validation draws: the curve compares like with like
    val_batch = val_step = val_noise = None
    if val_set is not None and len(val_set):
        picker = torch.Generator().manual_seed(12345)
        index = torch.randperm(len(val_set), generator=picker)[:int(optim_cfg["val_samples"])]
        val_batch = {k: v.to(device) for k, v in val_set.take(index).items()}
        val_step = torch.randint(1, config.diffusion_steps + 1, (index.numel(),), generator=picker).to(device)
        val_noise = torch.randn(index.numel(), 2, generator=picker).to(device)
    iteration, samples_seen, wall_before, best_val = 0, 0, 0.0, math.inf
    if state is not None:
        best_val = float(state.get("best_val_loss", math.inf))
        denoiser.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        iteration, samples_seen, wall_before = state["iteration"], state["samples_seen"], state["wall_seconds"]
        restore_rng_state(state["rng"])
    logger = RunLogger(out_dir, backends=["csv"], config=recipe, resume_from_iteration=iteration if resume else None)
    if progress:
        print(f"spdiff: {len(train_set)} training samples, {len(val_set) if val_set is not None else 0} validation "
              f"(data ready in {prep_seconds:.1f} s); acceleration std {scale:.3f} m/s²", flush=True)
    batch_size, steps_per_iteration = int(optim_cfg["batch_size"]), int(optim_cfg["steps_per_iteration"])
    deadline = started + float(run["max_minutes"]) * 60.0 - wall_before
    train_loss = val_loss = math.nan
    stopped_because = "iterations"
    try:
        while iteration < int(optim_cfg["iterations"]):
            if time.perf_counter() > deadline:
                stopped_because = "max_minutes"
                break
            denoiser.train()
            total = 0.0
            for _ in range(steps_per_iteration):
                index = torch.randint(0, len(train_set), (batch_size,), device=device)
                loss = diffusion_loss(denoiser, schedule, train_set.take(index))
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                total += loss.item()
            iteration += 1
            samples_seen += batch_size * steps_per_iteration
            train_loss = total / steps_per_iteration
            denoiser.eval()
            if val_batch is not None:
                with torch.no_grad():
                    val_loss = float(diffusion_loss(denoiser, schedule, val_batch, val_step, val_noise))
            wall = wall_before + time.perf_counter() - started
            logger.log(iteration, {"samples": samples_seen, "train_loss": train_loss, "val_loss": val_loss,
                                   "tau": denoiser.tau.item(), "wall_seconds": wall})
            payload = {"format": FORMAT, "config": asdict(config), "model": denoiser.state_dict(),
                       "optimizer": optimizer.state_dict(), "recipe": recipe, "samples_seen": samples_seen,
                       "wall_seconds": wall, "card": {}, "best_val_loss": min(best_val, val_loss)}
            checkpointer.save(payload, iteration)
            if val_loss < best_val:  # the exported model: the lowest validation loss (the data set is small)
                best_val = val_loss
                checkpointer.save_named(payload, iteration, "best.pt")
            if progress:
                print(f"spdiff: iteration {iteration}  train {train_loss:.4f}  val {val_loss:.4f}  "
                      f"tau {denoiser.tau.item():.3f} s  ({wall:.0f} s)", flush=True)
    finally:
        logger.close()
    return {"iterations": iteration, "samples_seen": samples_seen, "train_loss": train_loss, "val_loss": val_loss,
            "best_val_loss": best_val,
            "wall_seconds": wall_before + time.perf_counter() - started, "stopped_because": stopped_because,
            "train_samples": len(train_set), "acceleration_scale": scale}


def export_to_zoo(run_dir: str | Path, name: str = "spdiff/ucy", card: Mapping[str, Any] | None = None,
                  zoo: str | Path | None = None, checkpoint: str = "best.pt") -> Path:
    """Writes ``zoo/NAME.pt`` (fp16 weights, config, card) and ``zoo/NAME.json`` from a run's checkpoint.

    Args:
        run_dir: the training run directory.
        checkpoint: ``"best.pt"`` (lowest validation loss, the default) or ``"last.pt"``.
        name: zoo name, e.g. ``"spdiff/ucy"``.
        card: measured figures to add to the card.
        zoo: zoo root (default: the package's).

    Returns:
        The ``.pt`` path.
    """
    run_dir = Path(run_dir)
    source = run_dir / "checkpoints" / checkpoint
    state = torch.load(source, map_location="cpu", weights_only=False)
    if state.get("format") != FORMAT:
        raise ValueError(f"export_to_zoo: {run_dir} does not hold an SPDiff checkpoint")
    model = SPDiff(SPDiffDenoiser(SPDiffConfig(**state["config"])))
    model.denoiser.load_state_dict(state["model"])
    recipe = state["recipe"]
    model.card = {"name": name, "model": "spdiff", "recipe": recipe["run"]["name"], "learner": "spdiff",
                  "train_files": recipe["data"]["train"], "val_files": recipe["data"]["val"],
                  "iterations": state["iteration"], "samples_seen": state["samples_seen"],
                  "wall_clock_s": state["wall_seconds"], "source_checkpoint": str(source),
                  "val_loss": state.get("best_val_loss"),
                  "config": state["config"], "dtype": "float16", **dict(card or {})}
    root = Path(zoo) if zoo is not None else Path(__file__).resolve().parent.parent / "zoo"
    target = root / f"{name}.pt"
    target.parent.mkdir(parents=True, exist_ok=True)
    torch.save(model.state_dict_payload(half=True), target)
    model.card["file_bytes"] = target.stat().st_size
    (root / f"{name}.json").write_text(json.dumps(model.card, indent=2) + "\n", encoding="utf-8")
    return target


def cli(recipe_path: str, overrides: Sequence[str], out: str | None, resume: bool) -> int:
    """What ``torchrl-crowd train RECIPE`` runs for an SPDiff recipe; returns the exit status."""
    import sys

    try:
        recipe = load_spdiff_recipe(recipe_path, overrides)
    except SpdiffRecipeError as err:
        print(f"torchrl-crowd train: {err}", file=sys.stderr)
        return 2
    out_dir = Path(out) if out else _project_root(Path(recipe_path)) / recipe["run"]["out_dir"]
    try:
        summary = train_spdiff(recipe, out_dir, resume=resume, recipe_path=recipe_path)
    except (FileExistsError, FileNotFoundError, ValueError) as err:
        print(f"torchrl-crowd train: {err}", file=sys.stderr)
        return 2
    print(f"spdiff: done, {json.dumps(summary)}")
    return 0
