"""Where a crowd model's Table I error comes from: per scene, one sample against the best of k, and sample spread.

Table I scores every real person by ADE_k, the *best* of the model's ``k`` re-enactments. That one
number mixes how close a typical sample is with how widely the samples spread: a model can win by
being accurate or by covering the real walk with many different ones. This script replays the
Table I episodes with each model (the eval recipe's protocol, seeds and options) and splits the
error, per real person and then averaged, all on positions:

* ``ADE_k`` / ``FDE_k`` — Table I's numbers (minimum over samples);
* ``ADE_1`` — the mean over samples of the per-sample ADE: the error of one draw;
* ``gain`` — ``ADE_1 − ADE_k``: what the best-of-k pick removes;
* ``spread`` — the mean distance of each sample's final position to the samples' mean final
  position (m): how different the re-enactments of one person are;
* ``speed`` — mean walking speed over the real walking time (m/s; real people 1.21 on the five test
  scenes);
* ``goal_angle`` — the mean angle (degrees) between each data step of a sample and the direction to
  its goal (:func:`~torchrl_crowd.eval.metrics.goal_heading_error`): how straight at its goal it walks
  (the real people's value is printed above the table);
* one ``ADE_k`` column per scene;
* with ``--per-step N``: the mean distance of a sample to the real person after each of the first
  ``N`` data steps (m, over all samples and the people still walking), how fast a walk drifts away;
* with ``--per-code``: a second table with every code of each learned crowd on its own (every
  person given that code, deterministic actions, so one sample is the whole distribution).

Usage (the models as in ``recipes/eval/table1.yaml``: rule-based names, zoo names or checkpoints)::

    python benchmarks/table1_breakdown.py --rule-based orca pt_orca --data-driven spdiff/ucy \\
        --learned proposed_6c_pace/open_room [--markdown runs/eval/table1_breakdown.md]

The eval recipe (``--recipe``, default ``recipes/eval/table1.yaml``) gives the data, the episodes
and the replay options; ``key=value`` overrides go after ``--``.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]


def sample_statistics(evaluation, episodes) -> dict[str, torch.Tensor]:
    """Per real person: ``ade_k``, ``fde_k``, ``ade_1`` (mean over samples) and ``spread`` (m), each ``[N_humans]``;
    ``error_per_step`` ``[T]``: the mean distance to the real position after each data step (m);
    ``goal_angle`` ``[N_humans]``: the mean over samples of :func:`goal_heading_error` (rad).

    ``evaluation.replay.positions`` is ``[E, K, T, A, 2]``; the people are the ``episodes.active``
    slots in episode order, as in :class:`~torchrl_crowd.eval.runner.CrowdEvaluation`.
    """
    from torchrl_crowd.eval.metrics import displacement_errors, goal_heading_error, last_valid_step

    positions = evaluation.replay.positions
    real = episodes.to(positions.device)
    ade, _ = displacement_errors(positions, real.positions, real.valid)  # [E, K, A]
    last = last_valid_step(real.valid).clamp(min=0)  # [E, A]
    index = last.view(last.shape[0], 1, 1, last.shape[1], 1).expand(-1, positions.shape[1], 1, -1, 2)
    final = positions.gather(2, index).squeeze(2)  # [E, K, A, 2]
    spread = (final - final.mean(1, keepdim=True)).norm(dim=-1).mean(1)  # [E, A]
    active = real.active
    error = (positions - real.positions.unsqueeze(1)).norm(dim=-1)  # [E, K, T, A]
    walking = (real.valid & active.unsqueeze(1)).unsqueeze(1).expand_as(error)
    per_step = (error * walking).sum((0, 1, 3)) / walking.sum((0, 1, 3)).clamp(min=1)  # [T]
    valid = real.valid.unsqueeze(1).expand(-1, positions.shape[1], -1, -1)
    goal_angle = goal_heading_error(positions, real.goals.unsqueeze(1), valid).nanmean(1)  # [E, A]
    return {"ade_k": evaluation.ade, "fde_k": evaluation.fde, "ade_1": ade.mean(1)[active], "spread": spread[active],
            "error_per_step": per_step, "goal_angle": goal_angle[active]}


def real_goal_angle(episodes) -> float:
    """The real people's mean :func:`goal_heading_error` over the episodes (degrees)."""
    from torchrl_crowd.eval.metrics import goal_heading_error

    return math.degrees(goal_heading_error(episodes.positions, episodes.goals, episodes.valid)[episodes.active].nanmean().item())


def breakdown_rows(episodes, models, options: dict) -> list[dict]:
    """One row per ``(name, model)``: the columns of the module docstring (metres, m/s)."""
    from torchrl_crowd.eval import evaluate_crowd

    person_scene = [episodes.scenes[e] for e in episodes.active.nonzero(as_tuple=True)[0].tolist()]
    scenes = list(dict.fromkeys(episodes.scenes))
    rows = []
    for name, model in models:
        start = time.perf_counter()
        evaluation = evaluate_crowd(episodes, model, name=name, **options)
        stats = sample_statistics(evaluation, episodes)
        row = {"model": name, "ADE_k": stats["ade_k"].mean().item(), "FDE_k": stats["fde_k"].mean().item(),
               "ADE_1": stats["ade_1"].mean().item(), "spread": stats["spread"].mean().item(),
               "speed": evaluation.speed, "goal_angle": math.degrees(stats["goal_angle"].nanmean().item())}
        row["gain"] = row["ADE_1"] - row["ADE_k"]
        row["error_per_step"] = stats["error_per_step"].tolist()
        for scene in scenes:
            mask = torch.tensor([s == scene for s in person_scene])
            row[f"ADE_k {scene}"] = stats["ade_k"][mask].mean().item()
        rows.append(row)
        print(f"breakdown: {name:<28} ADE_k {row['ADE_k']:.3f}  ADE_1 {row['ADE_1']:.3f}  spread {row['spread']:.3f} m"
              f"  ({time.perf_counter() - start:.1f} s)", flush=True)
    return rows


def per_code_rows(episodes, models, options: dict) -> list[dict]:
    """:func:`breakdown_rows` of every code of every learned crowd among ``models``: the crowd's own networks with
    that code given to every person and deterministic actions."""
    from torchrl_crowd.crowds import LearnedCrowd

    one = dict(options, samples=1)  # a fixed code and deterministic actions: every sample is the same
    coded = [(f"{name} z={z}", LearnedCrowd(model.networks, model.recipe, z=z, sample=False))
             for name, model in models if isinstance(model, LearnedCrowd) for z in range(model.n_codes)]
    return breakdown_rows(episodes, coded, one)


def markdown(rows: list[dict], samples: int) -> str:
    columns = ["model", "ADE_k", "FDE_k", "ADE_1", "gain", "spread", "speed", "goal_angle"] + [c for c in rows[0] if c.startswith("ADE_k ")]
    head = [c.replace("_k", str(samples)) if c.startswith(("ADE_k", "FDE_k")) else c for c in columns]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(columns)]
    for row in rows:
        lines.append("| " + " | ".join(row[c] if c == "model" else f"{row[c]:.3f}" for c in columns) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--recipe", type=Path, default=ROOT / "recipes" / "eval" / "table1.yaml")
    parser.add_argument("--rule-based", nargs="*", default=["orca", "pt_orca"])
    parser.add_argument("--data-driven", nargs="*", default=[])
    parser.add_argument("--learned", nargs="*", default=[])
    parser.add_argument("--markdown", type=Path, default=None, help="also write the table here")
    parser.add_argument("--per-step", type=int, default=0, metavar="N",
                        help="also print the mean error after each of the first N data steps")
    parser.add_argument("--per-code", action="store_true",
                        help="also score each code of every learned crowd on its own (one deterministic sample)")
    parser.add_argument("overrides", nargs="*", help="eval recipe overrides, key=value")
    args = parser.parse_args(argv)

    from torchrl_crowd.eval.runner import _load_episodes, _load_models, load_eval_recipe, replay_options

    overrides = list(args.overrides) + [
        f"models.rule_based=[{', '.join(args.rule_based)}]",
        f"models.data_driven=[{', '.join(args.data_driven)}]",
        f"models.learned=[{', '.join(args.learned)}]",
        "models.learned_glob=null",
    ]
    recipe, root = load_eval_recipe(args.recipe, overrides)
    replay = recipe["replay"]
    torch.manual_seed(replay["seed"])
    episodes = _load_episodes(recipe, root)
    models = _load_models(recipe, root, replay["device"])
    options = replay_options(recipe)
    rows = breakdown_rows(episodes, models, options)
    table = markdown(rows, replay["samples"])
    print(f"\n{len(episodes)} episodes, {int(episodes.active.sum())} people, k = {replay['samples']}; the real people "
          f"walk {real_goal_angle(episodes):.1f} degrees off the line to their goal (goal_angle)\n\n{table}")
    if args.per_step:
        steps = min(args.per_step, len(rows[0]["error_per_step"]) - 1)
        print(f"\nmean error [m] after each data step ({episodes.dt:g} s):\n")
        print("| model | " + " | ".join(f"{(t + 1) * episodes.dt:.1f} s" for t in range(steps)) + " |")
        print("|---|" + "---|" * steps)
        for row in rows:
            print(f"| {row['model']} | " + " | ".join(f"{e:.3f}" for e in row["error_per_step"][1:steps + 1]) + " |")
    if args.per_code:
        print(f"\neach code on its own (deterministic actions, one sample):\n\n"
              f"{markdown(per_code_rows(episodes, models, options), 1)}")
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(table + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
