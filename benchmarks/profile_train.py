"""Where a training iteration's time goes: a torch-profiler breakdown of the real ``train()`` loop.

Runs ``torchrl_crowd.train.train`` for ``--warmup + --active`` iterations of a recipe into a
temporary directory, profiles the ``--active`` ones, and prints the wall time per iteration of
each labelled phase (``train.collect`` → ``collect.policy`` / ``collect.env_step``,
``train.reward_aux``, ``train.advantages``, ``train.stage1_values``, ``train.update`` →
``happo.actor_forward`` / ``happo.actor_backward_step`` / ``happo.log_prob`` /
``happo.critic_features`` / ``happo.critic_update``), then the operators with the most self time.
Run it as a script (torchrl installs a top-level package named ``benchmarks``):

    python benchmarks/profile_train.py                          # proposed_3c, 5 humans, circle_cross
    python benchmarks/profile_train.py env.n_humans=10 --active 3
    python benchmarks/profile_train.py --recipe optimal --json /tmp/profile.json

``proposed_*`` recipes need V*: the stage-1 run of ``optimal.yaml`` when it exists under
``runs/crowd/``, else ``lagrangian.v_star=5.0`` is added (the stage-1 critic pass is then not
profiled; say so when comparing).
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time

import torch

#: (label, indent) in the order of an iteration.
PHASES = (
    ("train.collect", 0), ("collect.policy", 1), ("collect.env_step", 1),
    ("train.reward_aux", 0), ("train.advantages", 0), ("train.stage1_values", 0),
    ("train.update", 0), ("happo.actor_forward", 1), ("happo.actor_backward_step", 1),
    ("happo.log_prob", 1), ("happo.critic_features", 1), ("happo.critic_update", 1),
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("overrides", nargs="*", help="recipe overrides key=value")
    parser.add_argument("--recipe", default="proposed_3c")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (run.threads)")
    parser.add_argument("--warmup", type=int, default=2, help="iterations before profiling (compile, caches)")
    parser.add_argument("--active", type=int, default=4, help="profiled iterations")
    parser.add_argument("--top", type=int, default=15, help="operators listed by self time")
    parser.add_argument("--json", help="also write the breakdown to this file")
    parser.add_argument("--chunk-rows", default="512",
                        help="rows per cache-sized chunk of f_β's per-step CNN on CPU, or 'none' for one pass "
                             "(the behaviour before chunking; compare the two)")
    args = parser.parse_args()
    if args.warmup < 1 or args.active < 1:
        parser.error("--warmup and --active must be >= 1")

    from torchrl_crowd.modules import row_chunks
    from torchrl_crowd.recipes import RecipeError, load_recipe, resolve_stage1_checkpoint
    from torchrl_crowd.train import train, tune_malloc

    tune_malloc()
    row_chunks.DEFAULT_CPU_CHUNK_ROWS = None if args.chunk_rows.lower() == "none" else int(args.chunk_rows)
    overrides = [f"run.threads={args.threads}", f"run.max_iterations={args.warmup + args.active}",
                 "run.target_success=null", "logging.backends=[csv]", "logging.progress_bar=false",
                 *args.overrides]
    recipe = load_recipe(args.recipe, overrides)
    try:
        stage1 = resolve_stage1_checkpoint(recipe)
        stage1_note = f"stage-1 critic {stage1}" if stage1 is not None else "not needed or given"
    except RecipeError:  # no stage-1 run here: a fixed V* keeps the rest of the loop identical
        recipe = load_recipe(args.recipe, [*overrides, "lagrangian.v_star=5.0"])
        stage1_note = "lagrangian.v_star=5.0 (no stage-1 run found; its critic pass is not profiled)"
    learning_agents = 1 if recipe.run.learner == "robot" else recipe.env.n_humans  # the robot, or every human
    agent_steps = recipe.env.num_envs * recipe.collector.rollout_steps * learning_agents
    print(f"recipe {args.recipe}: {recipe.env.scenario}, {recipe.env.n_humans} humans, B={recipe.env.num_envs}, "
          f"T={recipe.collector.rollout_steps}, ppo_epochs={recipe.optim.ppo_epochs}, "
          f"minibatches={recipe.optim.num_minibatches}, threads={args.threads}, chunk rows={args.chunk_rows}; "
          f"V*: {stage1_note}")

    schedule = torch.profiler.schedule(wait=0, warmup=args.warmup, active=args.active, repeat=1)
    with tempfile.TemporaryDirectory() as out_dir, torch.profiler.profile(
        activities=[torch.profiler.ProfilerActivity.CPU], schedule=schedule
    ) as profiler:
        start = time.perf_counter()
        train(recipe, out_dir, echo=lambda _: None, on_iteration=lambda _: profiler.step())
        total = time.perf_counter() - start
    events = profiler.key_averages()
    by_name = {event.key: event for event in events}
    per_iteration = {name: by_name[name].cpu_time_total / 1e3 / args.active for name, _ in PHASES if name in by_name}
    iteration_ms = per_iteration.get("train.collect", 0.0) + sum(
        per_iteration.get(name, 0.0) for name in ("train.reward_aux", "train.advantages", "train.stage1_values", "train.update"))
    print(f"\n{args.active} profiled iterations ({agent_steps} agent-transitions each); whole run {total:.1f} s\n")
    print(f"{'phase':34s} {'ms / iteration':>15s} {'share':>7s}")
    for name, indent in PHASES:
        if name in per_iteration:
            ms = per_iteration[name]
            print(f"{'  ' * indent + name:34s} {ms:15.1f} {100 * ms / iteration_ms:6.1f}%")
    print(f"{'iteration (sum of top-level phases)':34s} {iteration_ms:15.1f}   "
          f"→ {agent_steps / (iteration_ms / 1e3):,.0f} agent-transitions/s")
    operators = sorted((e for e in events if not e.key.startswith(("train.", "collect.", "happo.", "ProfilerStep"))),
                       key=lambda e: e.self_cpu_time_total, reverse=True)[: args.top]
    print(f"\n{'operator (self time)':44s} {'ms / iteration':>15s} {'calls / iter':>13s}")
    for event in operators:
        print(f"{event.key[:44]:44s} {event.self_cpu_time_total / 1e3 / args.active:15.1f} "
              f"{event.count / args.active:13.0f}")
    if args.json:
        with open(args.json, "w") as handle:
            json.dump({"recipe": args.recipe, "overrides": args.overrides, "threads": args.threads,
                       "agent_transitions_per_iteration": agent_steps, "ms_per_iteration": per_iteration,
                       "operators_ms_per_iteration": {e.key: e.self_cpu_time_total / 1e3 / args.active for e in operators}},
                      handle, indent=2)


if __name__ == "__main__":
    main()
