"""Writing the model zoos: a training run into ``torchrl_crowd/zoo`` with its model card, and the card's figures.

:func:`export_to_zoo` copies a run's last checkpoint (only what
:meth:`LearnedCrowd.load <torchrl_crowd.crowds.LearnedCrowd.load>` needs) into the zoo and writes
its card; :func:`evaluate_for_card` measures the card's figures (success, latent identifiability,
head-on diversity). They read checkpoints, recipes and run the evaluation, so they live above
those layers; the registry that reads the zoo is :mod:`torchrl_crowd.crowds.zoo`. The command line
is ``torchrl-crowd zoo export RUN_DIR NAME [--evaluate]`` (:mod:`torchrl_crowd._cli.zoo`).

Example:
    >>> from torchrl_crowd.zoo_export import export_to_zoo
    >>> export_to_zoo("runs/p3", "proposed_3c/circle_cross", overwrite=True)  # doctest: +SKIP
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import torch

from torchrl_crowd.crowds.zoo import FORMAT, ZooError, _check_name, _json_value, zoo_dir
from torchrl_crowd.hooks.checkpoint import Checkpointer
from torchrl_crowd.recipes import load_recipe_dict

__all__ = ["export_to_zoo", "evaluate_for_card", "trained_group"]


def _source_checkpoint(checkpoint_or_run_dir: str | os.PathLike) -> Path:
    path = Path(checkpoint_or_run_dir)
    if path.is_dir():
        path = path / "checkpoints" / "last.pt"
    if not path.is_file():
        raise ZooError(
            f"export_to_zoo: no checkpoint at {str(path)!r}. Fix: pass a run directory of `torchrl-crowd train` "
            f"(it holds checkpoints/last.pt) or a checkpoint file."
        )
    return path


def _training_window(state: dict) -> dict[str, float | None]:
    """Success / collision / timeout rates of the checkpoint's success window (training episodes)."""
    window = state.get("window") or []
    finished = sum(c["finished"] for c in window)
    if not finished:
        return {"train_success_rate": None, "train_collision_rate": None, "train_episodes_in_window": 0}
    return {"train_success_rate": sum(c["success"] for c in window) / finished,
            "train_collision_rate": sum(c["collision"] for c in window) / finished,
            "train_episodes_in_window": int(finished)}


def export_to_zoo(checkpoint_or_run_dir: str | os.PathLike, name: str, *, half: bool = True,
                  card_extra: dict[str, Any] | None = None, directory: str | os.PathLike | None = None,
                  overwrite: bool = False) -> Path:
    """Write a training checkpoint into the zoo as ``NAME.pt`` + ``NAME.json`` (model card).

    Args:
        checkpoint_or_run_dir: a run directory (its ``checkpoints/last.pt``) or a checkpoint file.
        name: zoo name, ``/``-separated (``"proposed_3c/circle_cross"``).
        half: store floating weights in fp16 (half the size; ``LearnedCrowd.load`` casts them back
            to fp32). Raises when a weight does not fit fp16's range.
        card_extra: measured figures to put in the card under ``"evaluation"`` (JSON data, e.g. the
            dicts returned by :func:`torchrl_crowd.eval.crowd_success`).
        directory: zoo root (default :func:`zoo_dir`, the package's ``torchrl_crowd/zoo``).
        overwrite: replace an existing model of that name.

    Returns:
        The path of the written ``NAME.pt``.

    Raises:
        ZooError: bad name, missing or non-training checkpoint, existing target without
            ``overwrite``, fp16 overflow, card data that is not JSON.
    """
    _check_name(name)
    source = _source_checkpoint(checkpoint_or_run_dir)
    root = Path(directory) if directory is not None else zoo_dir()
    target = root / f"{name}.pt"
    card_path = root / f"{name}.json"
    if not overwrite and (target.exists() or card_path.exists()):
        raise ZooError(f"export_to_zoo: {target} already exists. Fix: pass overwrite=True (CLI: --overwrite) or "
                       f"choose another name.")
    extra = _json_value("card_extra", dict(card_extra or {}))
    state = Checkpointer.load(source)
    if "recipe" not in state or "model" not in state:
        raise ZooError(f"export_to_zoo: {source} is not a training checkpoint (no recipe / model).")
    recipe = load_recipe_dict(state["recipe"], source=str(source))  # validates it as LearnedCrowd.load will
    weights = {}
    stored: dict[tuple, torch.Tensor] = {}  # a module registered twice shares its weights: store them once
    for key, value in state["model"].items():
        alias = (value.data_ptr(), tuple(value.shape), tuple(value.stride()), value.dtype)
        if alias in stored:
            weights[key] = stored[alias]
            continue
        if half and value.is_floating_point():
            converted = value.detach().to(torch.float16)
            if not bool(torch.isfinite(converted).all()):
                raise ZooError(f"export_to_zoo: weight {key!r} overflows fp16 (|w| max {float(value.abs().max()):.3g}). "
                               f"Fix: export with half=False (CLI: --full).")
            weights[key] = converted.cpu()
        else:
            weights[key] = value.detach().cpu().clone()
        stored[alias] = weights[key]
    payload = {"format": FORMAT, "recipe": recipe.to_dict(), "model": weights, "iteration": int(state["iteration"]),
               "dtype": "float16" if half else "float32"}
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".tmp_{os.getpid()}_{target.name}")
    torch.save(payload, tmp)
    os.replace(tmp, target)

    summary_path = source.parent.parent / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    if summary.get("iterations") != state["iteration"]:  # the run went on (or was resumed) past this checkpoint
        summary = {}
    n_agents = 1 if recipe.run.learner == "robot" else recipe.env.n_humans
    card = {
        "name": name,
        "recipe": recipe.run.name,
        "learner": recipe.run.learner,
        "crowd": recipe.crowd.name,
        "scenario": recipe.env.scenario,
        "n_humans": recipe.env.n_humans,
        "n_codes": recipe.latent.n_codes,
        "seed": recipe.run.seed,
        "lagrangian_mode": recipe.lagrangian.mode,
        "algorithm": recipe.loss.algorithm,
        "frames": int(state.get("frames", 0)),
        "agent_transitions": int(state.get("frames", 0)) * n_agents,
        "iterations": int(state["iteration"]),
        "wall_clock_s": _json_value("wall_clock_s", float(state.get("wall_time_s", float("nan")))),
        **_training_window(state),
        "stopped_because": summary.get("stopped_because"),
        "source_checkpoint": _display_path(source),
        "dtype": payload["dtype"],
        "file_bytes": target.stat().st_size,
        "exported": time.strftime("%Y-%m-%d %H:%M:%S"),
        "evaluation": extra,
    }
    card_path.write_text(json.dumps(card, indent=2) + "\n")
    return target


def _display_path(path: Path) -> str:
    """``path`` relative to the working directory when inside it (cards stay machine-independent), else absolute."""
    resolved = path.resolve()
    try:
        return resolved.relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return str(resolved)


def evaluate_for_card(crowd, episodes: int = 500, identifiability_episodes: int = 100, head_on_samples: int = 20,
                      seed: int = 0, figure: str | os.PathLike | None = None, echo=print,
                      head_on_conditions: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """The measured figures of a model card: success (P4), latent identifiability and head-on diversity.

    The head-on crossings run for every crowd kind over its conditions: every code z (proposed),
    CCP's weight sets, P-RL's speed ratios (:func:`~torchrl_crowd.eval.learned_crowd.default_conditions`),
    one row for a crowd without condition inputs — per condition the passing sides, clearance and
    speed / v_pref.

    Args:
        crowd: a :class:`~torchrl_crowd.crowds.LearnedCrowd`.
        episodes: episodes of :func:`~torchrl_crowd.eval.crowd_success` on the training scenario.
        identifiability_episodes: episodes of :func:`~torchrl_crowd.eval.latent_identifiability`
            (skipped without latent codes).
        head_on_samples: crossings per condition of :func:`~torchrl_crowd.eval.head_on_diversity`.
        seed: evaluation seed.
        figure: PNG path of the head-on trajectories, one panel per condition (``None``: no figure).
        echo: where progress lines go.
        head_on_conditions: the head-on conditions (``None``: the crowd's default grid).

    Returns:
        ``{"success": ..., "identifiability": ... | None, "head_on": ...}`` (JSON data; ``head_on``
        holds ``per_condition``, and ``per_z`` for codes).
    """
    from torchrl_crowd.eval.learned_crowd import crowd_success, head_on_diversity, latent_identifiability

    env = crowd.recipe["env"]
    out: dict[str, Any] = {}
    start = time.perf_counter()
    out["success"] = crowd_success(crowd, env["scenario"], env["n_humans"], episodes=episodes, seed=seed)
    echo(f"success {out['success']['success']:.3f} over {episodes} episodes ({time.perf_counter() - start:.0f} s)")
    out["identifiability"] = None
    if crowd.n_codes >= 2:
        start = time.perf_counter()
        out["identifiability"] = latent_identifiability(crowd, env["scenario"], env["n_humans"],
                                                        episodes=identifiability_episodes, seed=seed + 1)
        ident = out["identifiability"]
        echo(f"identifiability: held-out step accuracy {ident['step_accuracy']:.3f}, episode accuracy "
             f"{ident['episode_accuracy']:.3f}, motion-feature accuracy {ident['motion_accuracy']:.3f} "
             f"({time.perf_counter() - start:.0f} s)")
    start = time.perf_counter()
    head_on = head_on_diversity(crowd, samples=head_on_samples, seed=seed + 2, figure=figure,
                                conditions=head_on_conditions)
    out["head_on"] = dict(head_on, figure=str(figure) if figure is not None else None)
    echo(f"head-on ({head_on['kind']}): " + "; ".join(
        f"{label}: right {r['right']}, left {r['left']}, clearance {r['min_separation_mean']:.2f} m, "
        f"speed/v_pref {r['speed_ratio_median']:.2f}" for label, r in head_on["per_condition"].items())
        + f" ({time.perf_counter() - start:.0f} s)")
    return _json_value("evaluation", out)


def trained_group(checkpoint_or_run_dir) -> str:
    """``run.learner`` of a checkpoint or run directory (``"humans"`` for checkpoints older than the key)."""
    state = Checkpointer.load(_source_checkpoint(checkpoint_or_run_dir))
    return state.get("recipe", {}).get("run", {}).get("learner", "humans")
