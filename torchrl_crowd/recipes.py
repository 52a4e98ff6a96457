"""Training recipes: YAML files + ``key=value`` overrides, validated against one schema.

A recipe is a nested mapping of sections (``run``, ``env``, ``model``, ``latent``, ``loss``,
``optim``, ``collector``, ``lagrangian``, ``logging``, ``checkpoint``). A YAML file lists only
the keys it changes; every other key takes the schema default, so the *resolved* recipe
(:meth:`Recipe.to_yaml`) always holds every key and is what a run directory stores.

Overrides use dotted key paths typed by the schema: ``env.scenario=square_cross``,
``optim.actor_lr=1e-4``, ``model.channels=[16,16]``, ``lagrangian.v_star=null``.

Every problem raises :class:`RecipeError` with the key path, what is wrong and how to fix it:

>>> load_recipe_dict({"env": {"n_humanz": 5}})
Traceback (most recent call last):
...
torchrl_crowd.recipes.RecipeError: env.n_humanz: unknown key; did you mean 'env.n_humans'? ...

Example:
    >>> recipe = load_recipe("recipes/crowd/proposed_3c.yaml", ["env.n_humans=10"])  # doctest: +SKIP
    >>> recipe.env.n_humans  # doctest: +SKIP
    10
"""
from __future__ import annotations

import copy
import difflib
import math
import os
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import torch
import yaml
from torch import nn

__all__ = [
    "CrowdNetworks",
    "condition_spaces",
    "build_env",
    "build_robot_env",
    "build_networks",
    "check_out_dir",
    "Field",
    "Recipe",
    "RecipeError",
    "SCHEMA",
    "find_recipe",
    "load_recipe",
    "load_recipe_dict",
    "parse_overrides",
    "resolve_stage1_checkpoint",
    "fill_placeholders",
    "schema_keys",
]


class RecipeError(ValueError):
    """A recipe file, an override or a resolved value is invalid; the message names the key path and the fix."""


@dataclass(frozen=True)
class Field:
    """One recipe key: its type, default and admissible values.

    Args:
        kind: one of ``"int"``, ``"float"``, ``"str"``, ``"bool"``, ``"bool_or_auto"``, ``"int_list"``, ``"float_list"``,
            ``"str_list"``, ``"mapping"`` (a free mapping handed to a constructor that validates it).
        default: the value used when the recipe does not set the key.
        doc: one line saying what the key holds (shown in errors and in docs).
        choices: admissible values (for ``str`` / ``str_list``), or ``None``.
        minimum: smallest admissible number (inclusive unless ``exclusive_minimum``), or ``None``.
        maximum: largest admissible number (inclusive unless ``exclusive_maximum``), or ``None``.
        exclusive_minimum: ``minimum`` itself is not admissible.
        exclusive_maximum: ``maximum`` itself is not admissible.
        nullable: ``null`` (``None``) is admissible.
    """

    kind: str
    default: Any
    doc: str
    choices: tuple | None = None
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    exclusive_maximum: bool = False
    nullable: bool = False


_SCENARIOS = ("circle_cross", "square_cross", "open_room")
#: the agent groups a recipe can train
LEARNERS = ("humans", "robot")

#: The one schema every recipe is validated against. Sections are nested dicts; leaves are Fields.
SCHEMA: dict[str, Any] = {
    "run": {
        "name": Field("str", "run", "name of the experiment (used in the default out_dir)"),
        "out_dir": Field(
            "str", "runs/crowd/{run.name}-{env.scenario}-{env.n_humans}h",
            "run directory; {section.key} placeholders are filled from the recipe",
        ),
        "seed": Field("int", 0, "seed of torch, the env generator and the latent codes", minimum=0),
        "device": Field("str", "cpu", "torch device of env, networks and losses (cpu, cuda, cuda:1, ...)"),
        "threads": Field(
            "int", 1, "torch intra-op threads; 1 is robust on shared machines, 0 keeps torch's default", minimum=0,
        ),
        "target_success": Field(
            "float", None, "stop early once the windowed success rate reaches this value",
            minimum=0.0, maximum=1.0, nullable=True,
        ),
        "max_iterations": Field(
            "int", None, "stop after this many iterations (null: until collector.total_frames)",
            minimum=1, nullable=True,
        ),
        "learner": Field(
            "str", "humans",
            "the group that learns: humans (HAPPO over the crowd) or robot (PPO over the robot among crowd.name)",
            choices=LEARNERS,
        ),
    },
    "env": {
        "scenario": Field("str", "circle_cross", "scenario name", choices=_SCENARIOS),
        "n_humans": Field("int", 5, "number of humans (learning agents)", minimum=1),
        "num_envs": Field("int", 32, "batched environments B", minimum=1),
        "n_rays": Field("int", 720, "rays of each scan", minimum=1),
        "max_range": Field("float", 6.0, "scan range in metres", minimum=0.0, exclusive_minimum=True),
        "dt": Field("float", 0.1, "integration step in seconds", minimum=0.0, exclusive_minimum=True),
        "time_limit": Field("float", 25.0, "episode time limit in seconds", minimum=0.0, exclusive_minimum=True),
        "on_done": Field("str", "leave", "what a finished agent does", choices=("leave", "stop", "new_goal")),
        "human_kinematics": Field("str", "unicycle", "human motion model", choices=("unicycle", "holonomic")),
        "compile_raycast": Field(
            "bool_or_auto", "auto",
            "torch.compile the ray cast: true, false, or auto (compile where a step casts enough rays to pay, "
            "see CrowdEnv; eager with a warning if compiling fails)",
        ),
        "human_time_penalty": Field(
            "float", 0.0, "time cost c_t per second of every walking human step (r -= c_t*dt; not in the paper, "
            "whose r_main has no time cost beyond the discount): 0 keeps the paper's reward", minimum=0.0,
        ),
        "human_turn_penalty": Field(
            "float", 0.0, "turning cost c_omega per radian of every walking human step's heading change "
            "(r -= c_omega*|dtheta|; not in the paper, whose r_main pays a straight walk and an arc alike): "
            "0 keeps the paper's reward", minimum=0.0,
        ),
        "human_detour_penalty": Field(
            "float", 0.0, "detour cost c_p per metre a walking human step is longer than the progress it makes to "
            "the goal (r -= c_p*(|dp| - progress); summed, c_p times the path beyond the straight line; not in the "
            "paper): 0 keeps the paper's reward", minimum=0.0,
        ),
        "wall_shift": Field(
            "float", 0.0, "training only: largest outward move (m) of each wall of the scenario's rectangular room, "
            "drawn per wall and episode (scenarios.RoomJitter; evaluation keeps the room): 0 keeps the room",
            minimum=0.0,
        ),
        "open_fraction": Field(
            "float", 0.0, "training only: share of episodes whose walls are moved out of scan range (an open room; "
            "scenarios.RoomJitter)", minimum=0.0, maximum=1.0,
        ),
        "heading_noise": Field(
            "float", 0.0, "training only: the learning agents start turned away from their goal by U(-h, h) rad "
            "(scenarios.HeadingJitter; pi: any heading); 0 starts them facing it", minimum=0.0, maximum=math.pi,
        ),
        "mirror": Field(
            "str", "none", "training only: reflect each episode across x (x -> -x), y, or each of both, with "
            "probability 1/2 per axis (scenarios.Mirror; in square_cross the robot then starts in any corner)",
            choices=("none", "x", "y", "xy"),
        ),
        "kwargs": Field("mapping", {}, "extra keyword arguments of CrowdEnv (validated by CrowdEnv)"),
    },
    "model": {
        "n_stack": Field("int", 3, "scans stacked as CNN channels (DMCA uses 3)", minimum=1),
        "pool_bins": Field(
            "int", 80, "min-pool the rays to this many bins before the CNN (null: raw rays)",
            minimum=1, nullable=True,
        ),
        "channels": Field("int_list", [32, 32], "Conv1d channels of the scan encoder"),
        "scan_out_dim": Field("int", 256, "width of the scan embedding", minimum=1),
        "hidden_size": Field("int", 128, "GRU width = trajectory-feature width f_beta", minimum=1),
        "actor_hidden": Field("int_list", [128, 128], "actor MLP widths"),
        "critic_hidden": Field("int_list", [256, 256], "critic MLP widths"),
        "discriminator_hidden": Field("int_list", [128], "discriminator MLP widths"),
        "centralised_critic": Field("bool", True, "critic reads all humans' features (CTDE); false: own feature only"),
        "discriminator_input": Field(
            "str", "feature", "what q(z|s) reads: feature = f_beta (the paper; L_ce also trains f_beta), motion = "
            "the onlooker's view of the walk (route offset, progress, speeds, nearest neighbour: MotionFeature)",
            choices=("feature", "motion"),
        ),
        "critic_latent": Field("bool", False, "critic's own input also holds the one-hot z (V_aux can predict log q(z|s))"),
        "shared_actor": Field("bool", True, "one actor shared by the homogeneous humans; false: one per human"),
    },
    "crowd": {
        "name": Field(
            "str", None,
            "what moves the humans when run.learner=robot: a rule-based model (sfm_a, sfm_c, orca, pt_orca, "
            "constant_velocity), a zoo model (e.g. proposed_3c/square_cross) or a checkpoint path",
            nullable=True,
        ),
        "kwargs": Field("mapping", {}, "keyword arguments of the crowd model (e.g. z: 1 or sample: false for a zoo model)"),
    },
    "robot": {
        "network": Field("str", "dmca", "robot policy network (run.learner=robot)", choices=("dmca", "drl_vo")),
        "variant": Field(
            "str", "original", "network size: original (the published widths) or narrow (lighter, for CPUs)",
            choices=("original", "narrow"),
        ),
        "reward": Field(
            "str", "paper", "robot reward: paper (eq. 1-2 with [10, -20, 1.0, 2, 0.2]) or drl_vo (DRL-VO's reward)",
            choices=("paper", "drl_vo"),
        ),
        "time_penalty": Field(
            "float", 0.0, "time cost c_t per second of every step of the robot's episode (r -= c_t*dt; not in the paper): "
            "makes keeping away from the crowd until the time limit cost more than getting through "
            "(docs/robots.md, the freezing robot); 0 keeps the paper's reward; reward=paper only", minimum=0.0,
        ),
        "init_log_std": Field("float", -0.5, "initial log standard deviation of the Gaussian robot policy"),
        "init_speed_log_std": Field(
            "float", None, "initial log standard deviation of the speed command alone (the turn command keeps "
            "init_log_std): speeds explored widely without the heading random walk of a wide turn noise "
            "(docs/robots.md); null: init_log_std for both", nullable=True,
        ),
        "init_speed": Field(
            "float", None, "normalized speed the untrained robot commands (the speed output's bias at its logit; "
            "not in DMCA or DRL-VO): null keeps 0.5, the sigmoid of the near-zero initial output (docs/robots.md); "
            "ignored with init_from", nullable=True, minimum=0.0, maximum=1.0, exclusive_minimum=True,
            exclusive_maximum=True,
        ),
        "goal_steer": Field(
            "float", 0.0, "gain k of a steering prior in the actor, not in DMCA or DRL-VO: mean turn "
            "tanh(raw + k*h_g), h_g the goal's bearing (rad), so the untrained robot turns towards its goal and "
            "learns the departures from it (docs/robots.md); 0 keeps the papers' head", minimum=0.0,
        ),
        "init_from": Field(
            "str", None, "start the robot's networks (actor, critic and sigma) from a robot-zoo name, a robot "
            "run directory or a checkpoint instead of at random (fine-tuning, curricula); the optimizers start fresh "
            "and init_log_std / init_speed_log_std are ignored; the network, variant, n_rays, max_range and n_stack must match",
            nullable=True,
        ),
        "v_pref": Field("float", 1.0, "the robot's preferred (maximum) speed in m/s", minimum=0.0, exclusive_minimum=True),
    },
    "latent": {
        "n_codes": Field("int", 3, "size N of the latent code set z in {0..N-1}; 0: no latent, no discriminator", minimum=0),
        # The per-human, per-episode condition of the policy (DESIGN §7; torchrl_crowd.transforms.condition).
        "kind": Field(
            "str", "code",
            "what conditions the human policy per human and episode: code (the proposed z of latent.n_codes values; "
            "0 codes: nothing), ccp (CCP's reward weights [w_g, w_ca]), p_rl (P-RL's speeds [v_pref, v_max])",
            choices=("code", "ccp", "p_rl"),
        ),
        "w_goal": Field("float_list", [0.0, 1.0], "ccp: range [low, high] of w_g (scales r_g and the progress term), "
                        "drawn uniformly per human and episode"),
        "w_collision": Field("float_list", [0.0, 1.0], "ccp: range [low, high] of w_ca (scales r_c and the "
                             "discomfort term), drawn uniformly per human and episode"),
        "v_pref_ratio": Field("float_list", [0.5, 1.0], "p_rl: range [low, high] of v_pref / v_max, drawn uniformly; "
                              "v_max is the env's per-human v_pref (env.kwargs.human_v_pref), the action's scale"),
        "speed_weight": Field("float", 4.0, "p_rl: alpha_v of the speed term -alpha_v*|v - v_pref|*dt while walking "
                              "freely (> progress_weight alpha1 = 2 makes v_pref the free-walking optimum)", minimum=0.0),
        "free_distance": Field("float", 1.0, "p_rl: the speed term applies while the nearest other agent is at least "
                               "this far (m, surface to surface)", minimum=0.0),
    },
    "loss": {
        "algorithm": Field(
            "str", "happo", "happo: sequential per-agent update with factor M; ippo: independent PPO",
            choices=("happo", "ippo"),
        ),
        "clip_epsilon": Field("float", 0.2, "PPO ratio clip", minimum=0.0, exclusive_minimum=True),
        "clip_anchor": Field(
            "str", "auto", "what the ratio clip is centred on: behaviour (the policy that collected the batch, "
            "standard PPO), proximal (the policy at the start of the update, the behaviour ratio as a weight: "
            "decoupled PPO, for collector.overlap's one-iteration lag), auto (proximal with collector.overlap, "
            "behaviour otherwise)", choices=("auto", "behaviour", "proximal"),
        ),
        "max_behaviour_weight": Field(
            "float", 2.0, "loss.clip_anchor=proximal: upper bound of the weight pi_prox / pi_behaviour (null: none)",
            minimum=1.0, nullable=True,
        ),
        "entropy_coef": Field("float", 0.01, "entropy bonus weight", minimum=0.0),
        "value_clip": Field("float", 0.2, "value clip around the old value", minimum=0.0, exclusive_minimum=True),
        "huber_delta": Field("float", 10.0, "Huber delta of the value loss", minimum=0.0, exclusive_minimum=True),
        "gamma": Field("float", 0.99, "discount", minimum=0.0, maximum=1.0),
        "gae_lambda": Field("float", 0.95, "GAE lambda", minimum=0.0, maximum=1.0),
    },
    "optim": {
        "actor_lr": Field("float", 5e-4, "actor (and encoder) learning rate", minimum=0.0, exclusive_minimum=True),
        "critic_lr": Field("float", 5e-4, "critic learning rate", minimum=0.0, exclusive_minimum=True),
        "discriminator_lr": Field("float", 5e-4, "discriminator learning rate", minimum=0.0, exclusive_minimum=True),
        "ppo_epochs": Field("int", 5, "passes over each collected batch", minimum=1),
        "num_minibatches": Field("int", 1, "minibatches per pass (split over sequences)", minimum=1),
        "sequence_length": Field(
            "int", 16, "train f_beta's GRU on chunks of this many steps, each starting from its "
            "collection-time hidden state (truncated BPTT; null: whole rollouts)", minimum=1, nullable=True,
        ),
        "max_grad_norm": Field("float", 10.0, "gradient-norm clip", minimum=0.0, exclusive_minimum=True),
    },
    "collector": {
        "kind": Field(
            "str", "rollout",
            "rollout: the in-process step loop; collector: one in-process torchrl.collectors.Collector; "
            "multi_sync: torchrl's MultiSyncCollector, num_workers processes on this machine; ray: torchrl's "
            "RayCollector, num_workers Ray actors (docs/scaling.md)",
            choices=("rollout", "collector", "multi_sync", "ray"),
        ),
        "num_workers": Field(
            "int", 1, "worker processes / Ray actors of multi_sync and ray; each steps env.num_envs / num_workers "
            "envs", minimum=1,
        ),
        "worker_threads": Field("int", 1, "torch intra-op threads of each multi_sync worker", minimum=1),
        "overlap": Field(
            "bool", False, "multi_sync / ray: the workers collect the next batch while the learner updates on this "
            "one, acting with the weights from before the update (a one-iteration policy lag; docs/scaling.md)",
        ),
        "ray": {
            "address": Field("str", "", "Ray cluster to join (e.g. 'auto' or 'ray://host:10001'); empty: start a "
                             "local cluster for this run"),
            "num_cpus_per_worker": Field("float", 1.0, "CPUs Ray reserves for each collector actor", minimum=0.0),
            "num_gpus_per_worker": Field("float", 0.0, "GPUs (fractions allowed) Ray reserves for each collector actor",
                                         minimum=0.0),
        },
        "rollout_steps": Field("int", 64, "env steps T per iteration (batch [num_envs, T])", minimum=1),
        "total_frames": Field("int", 4_000_000, "env frames (num_envs x steps) to train for", minimum=1),
    },
    "lagrangian": {
        "mode": Field(
            "str", "pi", "pi: PI-controlled lambda (eq. 9); fixed: lambda = lambda_init; none: main reward only",
            choices=("pi", "fixed", "none"),
        ),
        "kp": Field("float", 0.1, "proportional gain K_p", minimum=0.0),
        "ki": Field("float", 0.01, "integral gain K_i", minimum=0.0),
        "alpha": Field("float", 0.9, "relaxation coefficient alpha of eq. (3)", minimum=0.0, maximum=1.0),
        "lambda_max": Field("float", 10.0, "upper clamp of lambda", minimum=0.0, exclusive_minimum=True),
        "lambda_init": Field("float", 1.0, "initial lambda (the fixed weight when mode=fixed)", minimum=0.0),
        "v_star": Field("float", None, "V* as a given number instead of the stage-1 critic", nullable=True),
        "stage1_checkpoint": Field(
            "str", "runs/crowd/optimal-{env.scenario}-{env.n_humans}h/checkpoints/last.pt",
            "stage-1 (optimal.yaml) checkpoint whose critic gives V* (used when mode=pi and v_star is null)",
        ),
        "constraint_states": Field(
            "str", "all",
            "what the PI error alpha*V* - V_main compares: the critics' values on all visited agent-steps, or on "
            "episode_start states (V* there does not drift with the current policy), or episode_return: the "
            "measured mean r_main return of the episodes of the success window against stage 1's own (read from "
            "its checkpoint, or lagrangian.v_star), with no critic in the constraint",
            choices=("all", "episode_start", "episode_return"),
        ),
    },
    "logging": {
        "backends": Field("str_list", ["csv"], "loggers", choices=("csv", "wandb", "tensorboard")),
        "wandb_project": Field("str", "torchrl_crowd", "wandb project"),
        "wandb_mode": Field("str", "offline", "wandb mode", choices=("offline", "online", "disabled")),
        "progress_bar": Field("bool", True, "show a tqdm progress bar"),
        "success_window": Field("int", 5, "iterations whose finished episodes make the success rate", minimum=1),
    },
    "checkpoint": {
        "every": Field("int", 10, "save a checkpoint every this many iterations", minimum=1),
        "keep": Field("int", 3, "numbered checkpoints kept besides last.pt", minimum=1),
        "best_min_success": Field(
            "float", 0.95,
            "best.pt: among iterations whose windowed success is >= this, the one with the highest "
            "discriminator accuracy (stage 1: the highest success); null: no best.pt",
            nullable=True, minimum=0.0, maximum=1.0,
        ),
    },
}


def schema_keys(schema: Mapping[str, Any] = SCHEMA, prefix: str = "") -> list[str]:
    """Every dotted key path of the schema, e.g. ``["run.name", ..., "checkpoint.keep"]``."""
    keys: list[str] = []
    for name, node in schema.items():
        path = f"{prefix}{name}"
        if isinstance(node, Field):
            keys.append(path)
        else:
            keys += schema_keys(node, prefix=f"{path}.")
    return keys


def _closest(path: str, candidates: Iterable[str]) -> str:
    candidates = list(candidates)
    match = difflib.get_close_matches(path, candidates, n=1, cutoff=0.5)
    if not match:  # compare the last component only, e.g. "ppo_epoch" -> "optim.ppo_epochs"
        leaf = path.rsplit(".", 1)[-1]
        by_leaf = {c.rsplit(".", 1)[-1]: c for c in candidates}
        leaf_match = difflib.get_close_matches(leaf, list(by_leaf), n=1, cutoff=0.6)
        match = [by_leaf[leaf_match[0]]] if leaf_match else []
    return f"did you mean {match[0]!r}? " if match else ""


def _unknown_key(path: str, schema_node: Mapping[str, Any], prefix: str) -> RecipeError:
    valid = [f"{prefix}{k}" for k in schema_node]
    hint = _closest(path, schema_keys() or valid)
    return RecipeError(
        f"{path}: unknown key; {hint}valid keys here are {sorted(valid)}. "
        f"Fix the spelling or remove the key."
    )


def _coerce(path: str, field: Field, value: Any) -> Any:
    """Check ``value`` against ``field`` and return it in canonical form (int -> float for floats, str numbers parsed)."""
    def fail(expected: str) -> RecipeError:
        return RecipeError(
            f"{path}: expected {expected}, got {value!r} ({type(value).__name__}). "
            f"Fix: set {path} to {expected} (default {field.default!r}; {field.doc})."
        )

    if value is None:
        if field.nullable:
            return None
        raise fail(f"a {field.kind.replace('_', ' ')} (null is not allowed)")
    kind = field.kind
    if kind == "bool":
        if not isinstance(value, bool):
            raise fail("true or false")
        out = value
    elif kind == "bool_or_auto":
        if not (isinstance(value, bool) or value == "auto"):
            raise fail("true, false or auto")
        out = value
    elif kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise fail("an integer")
        out = value
    elif kind == "float":
        if isinstance(value, str):
            # YAML 1.1 reads "1e-3" as a string; accept it as the number it spells.
            try:
                value = float(value)
            except ValueError:
                raise fail("a number") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise fail("a number")
        out = float(value)
        if not math.isfinite(out):
            raise fail("a finite number")
    elif kind == "str":
        if not isinstance(value, str):
            raise fail("a string")
        out = value
    elif kind in ("int_list", "float_list", "str_list"):
        if not isinstance(value, (list, tuple)):
            raise fail(f"a list of {kind.split('_')[0]}s, e.g. [32, 32]")
        item_field = Field(kind.split("_")[0], None, field.doc, choices=field.choices,
                           minimum=1 if kind == "int_list" else None)
        out = [_coerce(f"{path}[{i}]", item_field, item) for i, item in enumerate(value)]
        if not out:
            raise fail("a non-empty list")
        return out
    elif kind == "mapping":
        if not isinstance(value, Mapping):
            raise fail("a mapping {key: value}")
        return dict(value)
    else:  # pragma: no cover - schema authoring error
        raise AssertionError(f"unknown field kind {kind!r}")

    if field.choices is not None and out not in field.choices:
        hint = _closest(str(out), field.choices)
        raise RecipeError(
            f"{path}: {out!r} is not one of {list(field.choices)}; {hint}"
            f"Fix: set {path} to one of them."
        )
    if field.minimum is not None and isinstance(out, (int, float)):
        too_small = out <= field.minimum if field.exclusive_minimum else out < field.minimum
        if too_small:
            op = ">" if field.exclusive_minimum else ">="
            raise RecipeError(f"{path}: {out!r} is out of range; Fix: set {path} {op} {field.minimum} ({field.doc}).")
    if field.maximum is not None and isinstance(out, (int, float)):
        too_large = out >= field.maximum if field.exclusive_maximum else out > field.maximum
        if too_large:
            op = "<" if field.exclusive_maximum else "<="
            raise RecipeError(f"{path}: {out!r} is out of range; Fix: set {path} {op} {field.maximum} ({field.doc}).")
    return out


def _validate(user: Mapping[str, Any], schema_node: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Merge ``user`` over the schema defaults, checking every key and value."""
    if not isinstance(user, Mapping):
        raise RecipeError(
            f"{prefix.rstrip('.') or '<recipe>'}: expected a mapping of keys, got {type(user).__name__}. "
            f"Fix: write it as 'key: value' lines."
        )
    for key in user:
        if not isinstance(key, str) or key not in schema_node:
            raise _unknown_key(f"{prefix}{key}", schema_node, prefix)
    resolved: dict[str, Any] = {}
    for name, node in schema_node.items():
        path = f"{prefix}{name}"
        if isinstance(node, Field):
            value = user[name] if name in user else copy.deepcopy(node.default)
            resolved[name] = _coerce(path, node, value) if name in user else value
        else:
            resolved[name] = _validate(user.get(name) or {}, node, prefix=f"{path}.")
    return resolved


def _check_device(value: str) -> None:
    """``run.device`` must name a torch device present on this machine."""
    from torchrl_crowd.envs.crowd_env import device_problem

    _, problem = device_problem(value, runs_what="training runs")
    if problem:
        raise RecipeError(f"run.device: {value!r}{problem}. Fix: set run.device=cpu (or an available cuda:N).")


def _check_scan_model(env: Mapping[str, Any], model: Mapping[str, Any]) -> None:
    """The crowd's scan encoder (``model.channels``, ``model.pool_bins``) must fit ``env.n_rays``."""
    if len(model["channels"]) != 2:
        raise RecipeError(f"model.channels: the scan encoder has two convolutions, so it takes two channel counts "
                          f"[conv1, conv2], got {model['channels']}. Fix: e.g. model.channels=[32,32].")
    n_rays, pool_bins = env["n_rays"], model["pool_bins"]
    if pool_bins is not None and pool_bins > n_rays:
        raise RecipeError(f"model.pool_bins: {pool_bins} bins cannot be min-pooled from env.n_rays={n_rays} rays. "
                          f"Fix: set model.pool_bins <= {n_rays}, or null to feed the raw rays.")
    width = pool_bins or n_rays
    if width < 9:  # Conv1d(k5, s2) then Conv1d(k3, s2) need 9 inputs
        key = "model.pool_bins" if pool_bins is not None else "env.n_rays"
        raise RecipeError(f"{key}: the scan encoder needs at least 9 bins for its two convolutions, got {width}. "
                          f"Fix: set {key} >= 9.")


def _check_scenario(resolved: Mapping[str, Any]) -> None:
    """``env.n_humans`` within the scenario's capacity and ``env.kwargs.radius`` within its clearance, so a run
    fails here rather than after its directory is written."""
    from torchrl_crowd import scenarios

    env = resolved["env"]
    kwargs = env["kwargs"]
    options = kwargs.get("scenario_kwargs") or {}
    if not isinstance(options, Mapping):
        raise RecipeError(f"env.kwargs.scenario_kwargs: expected a mapping, got {options!r}. Fix: write it as key: value.")
    try:
        scenario = scenarios.get(env["scenario"], **options)
    except (TypeError, ValueError) as err:
        raise RecipeError(f"env.kwargs.scenario_kwargs: scenario {env['scenario']!r} rejected {dict(options)} ({err}). "
                          "Fix: remove or correct the option.") from None
    robot = resolved["run"]["learner"] == "robot"
    if env["wall_shift"] > 0 or env["open_fraction"] > 0:
        try:
            scenarios.RoomJitter(scenario, env["wall_shift"], env["open_fraction"]).sample(
                1, min(env["n_humans"], scenario.capacity(robot)), robot, torch.Generator().manual_seed(0), "cpu")
        except ValueError as err:
            raise RecipeError(f"env.wall_shift / env.open_fraction: {err}") from None
    try:
        scenario.check_humans(env["n_humans"], robot)
    except ValueError as err:
        raise RecipeError(f"env.n_humans: {err}. Fix: lower env.n_humans or choose a larger env.scenario.") from None
    radius = kwargs.get("radius")
    if radius is not None:
        if isinstance(radius, bool) or not isinstance(radius, (int, float)) or not math.isfinite(radius) or radius <= 0:
            raise RecipeError(f"env.kwargs.radius: expected a positive number of metres, got {radius!r}.")
        try:
            scenario.check_radius(float(radius), env["n_humans"] + int(robot), robot)
        except ValueError as err:
            raise RecipeError(f"env.kwargs.radius: {err}") from None


def _check_consistency(resolved: dict[str, Any]) -> None:
    """Rules that involve several keys."""
    lag, latent = resolved["lagrangian"], resolved["latent"]
    learner, crowd = resolved["run"]["learner"], resolved["crowd"]["name"]
    _check_device(resolved["run"]["device"])
    if learner == "humans":
        _check_scan_model(resolved["env"], resolved["model"])
    _check_scenario(resolved)
    if learner == "robot":
        if crowd is None:
            raise RecipeError(
                "crowd.name: run.learner=robot needs a crowd to move the humans. Fix: set crowd.name to a rule-based "
                "model (sfm_c, sfm_a, orca, pt_orca, constant_velocity) or a zoo model (e.g. proposed_3c/square_cross)."
            )
        if latent["kind"] != "code":
            raise RecipeError(
                f"latent.kind: {latent['kind']!r} conditions a learning crowd, but run.learner=robot trains the robot "
                "(a conditioned crowd moves the humans through crowd.name). Fix: set latent.kind=code."
            )
        if latent["n_codes"] or lag["mode"] != "none":
            raise RecipeError(
                f"latent.n_codes / lagrangian.mode: the robot learns on its own reward only (got n_codes="
                f"{latent['n_codes']}, mode={lag['mode']!r}). Fix: set latent.n_codes=0 and lagrangian.mode=none."
            )
        if resolved["loss"]["algorithm"] != "happo":
            raise RecipeError("loss.algorithm: the robot is one agent, so HAPPO is PPO; 'ippo' adds nothing. "
                              "Fix: set loss.algorithm=happo.")
        if resolved["robot"]["time_penalty"] > 0 and resolved["robot"]["reward"] != "paper":
            raise RecipeError(
                f"robot.time_penalty={resolved['robot']['time_penalty']} adds a time cost to the paper's reward, but "
                f"robot.reward={resolved['robot']['reward']!r}. Fix: set robot.reward=paper or robot.time_penalty=0."
            )
        if resolved["robot"]["network"] == "drl_vo" and resolved["model"]["n_stack"] != 10:
            raise RecipeError(
                f"model.n_stack: DRL-VO reads a 10-scan lidar history (tiled to its 80 x 80 input), got "
                f"{resolved['model']['n_stack']}. Fix: set model.n_stack=10."
            )
        if resolved["robot"]["network"] == "drl_vo" and resolved["env"]["n_rays"] % 80:
            raise RecipeError(
                f"env.n_rays: DRL-VO pools each scan to 80 bins, so n_rays must be a multiple of 80, got "
                f"{resolved['env']['n_rays']}. Fix: set env.n_rays=720 (or 80, 160, ...)."
            )
    elif crowd is not None:
        raise RecipeError(
            f"crowd.name: {crowd!r} moves the humans around a learning robot, but run.learner=humans trains the "
            "humans themselves. Fix: set run.learner=robot, or drop crowd.name."
        )
    _check_condition(latent)
    if latent["n_codes"] == 1:
        raise RecipeError(
            "latent.n_codes: 1 code carries no information (log N = 0, the discriminator is trivially right). "
            "Fix: set latent.n_codes=0 (no latent, main reward only) or >= 2."
        )
    if latent["n_codes"] == 0 and lag["mode"] != "none":
        raise RecipeError(
            f"lagrangian.mode: {lag['mode']!r} balances A_main against A_aux, but latent.n_codes=0 has no "
            "auxiliary reward. Fix: set lagrangian.mode=none (stage 1) or latent.n_codes >= 2."
        )
    if lag["mode"] == "none" and latent["n_codes"] != 0:
        raise RecipeError(
            f"lagrangian.mode: 'none' trains on r_main only, but latent.n_codes={latent['n_codes']} asks for "
            "a discriminator reward. Fix: set latent.n_codes=0 or lagrangian.mode=pi / fixed."
        )
    if lag["mode"] == "pi" and lag["lambda_init"] > lag["lambda_max"]:
        raise RecipeError(
            "lagrangian.lambda_init: larger than lagrangian.lambda_max. Fix: lower lambda_init or raise lambda_max."
        )
    _check_collector(resolved)
    steps, chunk = resolved["collector"]["rollout_steps"], resolved["optim"]["sequence_length"]
    if chunk is not None and steps % chunk:
        raise RecipeError(
            f"optim.sequence_length: {chunk} does not divide collector.rollout_steps={steps}. "
            f"Fix: choose a divisor of {steps} (or null for whole rollouts)."
        )
    sequences = resolved["env"]["num_envs"] * (steps // chunk if chunk else 1)
    if resolved["optim"]["num_minibatches"] > sequences:
        raise RecipeError(
            f"optim.num_minibatches: {resolved['optim']['num_minibatches']} minibatches cannot split "
            f"{sequences} sequences (env.num_envs x rollout_steps / sequence_length; minibatches keep whole "
            "sequences). Fix: lower optim.num_minibatches or raise env.num_envs."
        )
    # Fail now, not hours later, on a placeholder that names no key.
    fill_placeholders(resolved["run"]["out_dir"], resolved, "run.out_dir")
    fill_placeholders(resolved["lagrangian"]["stage1_checkpoint"], resolved, "lagrangian.stage1_checkpoint")


def _check_collector(resolved: Mapping[str, Any]) -> None:
    """``collector.num_workers`` splits ``env.num_envs`` evenly; ``collector.kind=ray`` has Ray installed."""
    import importlib.util

    cfg, num_envs = resolved["collector"], resolved["env"]["num_envs"]
    workers = cfg["num_workers"]
    if cfg["kind"] not in ("multi_sync", "ray"):
        if workers != 1:
            raise RecipeError(
                f"collector.num_workers: {workers} workers need a multi-process collector, but collector.kind="
                f"{cfg['kind']!r} collects in this process. Fix: set collector.kind=multi_sync (or ray), or "
                f"collector.num_workers=1.")
        if cfg["overlap"]:
            raise RecipeError(
                f"collector.overlap: collection can only overlap the update when worker processes collect, but "
                f"collector.kind={cfg['kind']!r} collects in the learner's process. Fix: set collector.kind=multi_sync "
                f"(or ray), or collector.overlap=false.")
        return
    if num_envs % workers:
        raise RecipeError(
            f"collector.num_workers: {workers} workers cannot share env.num_envs={num_envs} envs evenly. Fix: set "
            f"env.num_envs to a multiple of {workers} (e.g. {num_envs + workers - num_envs % workers}) or "
            f"collector.num_workers to a divisor of {num_envs}.")
    if cfg["kind"] == "ray" and importlib.util.find_spec("ray") is None:
        raise RecipeError(
            "collector.kind: 'ray' needs Ray, which is not installed. Fix: pip install 'torchrl_crowd[distributed]' "
            "-c constraints.txt, or set collector.kind=multi_sync (worker processes on this machine).")


def _check_condition(latent: Mapping[str, Any]) -> None:
    """The ``latent.kind`` rules: one condition at a time, well-formed ranges."""
    kind = latent["kind"]
    if kind != "code" and latent["n_codes"]:
        raise RecipeError(
            f"latent.n_codes: latent.kind={kind!r} conditions the policy on {'reward weights' if kind == 'ccp' else 'speeds'} "
            f"instead of a code z, got n_codes={latent['n_codes']}. Fix: set latent.n_codes=0 (and lagrangian.mode=none)."
        )
    ranges = {"ccp": ("w_goal", "w_collision"), "p_rl": ("v_pref_ratio",)}.get(kind, ())
    for key in ranges:
        value = latent[key]
        if len(value) != 2 or value[0] > value[1]:
            raise RecipeError(f"latent.{key}: expected a range [low, high] with low <= high, got {value}. "
                              f"Fix: e.g. latent.{key}=[0.0, 1.0].")
        if value[0] < 0:
            raise RecipeError(f"latent.{key}: a weight range must be >= 0, got {value}. Fix: raise its low end to >= 0.")
    if kind == "p_rl" and not (0 < latent["v_pref_ratio"][0] and latent["v_pref_ratio"][1] <= 1):
        raise RecipeError(f"latent.v_pref_ratio: v_pref / v_max must lie in (0, 1], got {latent['v_pref_ratio']}. "
                          "Fix: e.g. latent.v_pref_ratio=[0.5, 1.0].")


def _flat(resolved: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, value in resolved.items():
        if isinstance(value, Mapping) and not (prefix and name == "kwargs"):
            out.update(_flat(value, prefix=f"{prefix}{name}."))
        else:
            out[f"{prefix}{name}"] = value
    return out


_PLACEHOLDER = re.compile(r"\{([^{}]*)\}")


def fill_placeholders(template: str, resolved: Mapping[str, Any], path: str) -> str:
    """Replace every ``{section.key}`` of ``template`` by the recipe's value at that key path."""
    flat = _flat(resolved)

    def value_of(match: re.Match) -> str:
        key = match.group(1)
        if key not in flat:
            raise RecipeError(
                f"{path}: placeholder {{{key}}} names no recipe key; {_closest(key, flat)}"
                f"Fix: use {{section.key}} with a key of the schema."
            )
        return str(flat[key])

    return _PLACEHOLDER.sub(value_of, template)


class Recipe:
    """A validated, fully resolved recipe with attribute access (``recipe.env.n_humans``).

    Args:
        resolved: the nested mapping produced by :func:`load_recipe_dict` (every schema key present).
        source: where it came from (a file path or ``"<dict>"``), for messages.
    """

    def __init__(self, resolved: Mapping[str, Any], source: str = "<dict>"):
        self._data = resolved
        self.source = source

    def __getattr__(self, name: str) -> Any:
        data = self.__dict__.get("_data")
        if data is None or name not in data:
            raise AttributeError(name)
        value = data[name]
        if isinstance(value, Mapping) and name != "kwargs":
            return Recipe(value, self.source)
        return value

    def __getitem__(self, name: str) -> Any:
        return getattr(self, name)

    def get(self, dotted: str) -> Any:
        """The value at a dotted key path, e.g. ``recipe.get("optim.actor_lr")``."""
        node: Any = self._data
        for part in dotted.split("."):
            node = node[part]
        return node

    def to_dict(self) -> dict[str, Any]:
        """A deep copy of the nested mapping (safe to mutate)."""
        return copy.deepcopy(dict(self._data))

    def to_yaml(self) -> str:
        """The resolved recipe as YAML; loading it back gives the same recipe."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    @property
    def out_dir(self) -> Path:
        """``run.out_dir`` with its ``{section.key}`` placeholders filled."""
        return Path(fill_placeholders(self._data["run"]["out_dir"], self._data, "run.out_dir"))

    def __repr__(self) -> str:
        return f"Recipe({self.source!r}, name={self._data.get('run', {}).get('name')!r})"


def load_recipe_dict(user: Mapping[str, Any], overrides: Sequence[str] = (), source: str = "<dict>") -> Recipe:
    """Validate a recipe mapping (plus overrides) against :data:`SCHEMA`.

    Args:
        user: the recipe as a nested mapping (only the keys it changes).
        overrides: ``"dotted.key=value"`` strings applied on top, values parsed as YAML.
        source: name used in messages.

    Returns:
        The resolved :class:`Recipe`.

    Raises:
        RecipeError: unknown key, wrong type, out-of-range value or inconsistent keys.
    """
    if user is not None and not isinstance(user, Mapping):
        raise RecipeError(f"{source}: expected a mapping of sections, got {type(user).__name__}. "
                          "Fix: write it as 'section:' blocks of 'key: value' lines.")
    merged = copy.deepcopy(dict(user or {}))
    if isinstance(merged.get("crowd"), str):  # `crowd: sfm_c` is short for `crowd: {name: sfm_c}`
        merged["crowd"] = {"name": merged["crowd"]}
    for path, value in parse_overrides(overrides):
        _set_dotted(merged, "crowd.name" if path == "crowd" else path, value)
    resolved = _validate(merged, SCHEMA)
    _check_consistency(resolved)
    return Recipe(resolved, source)


#: folders (under recipes/) where a bare recipe name is looked up, in order
RECIPE_FOLDERS = ("crowd", "robot", "eval")


#: the recipes an installed wheel carries (``recipes/`` copied by the build hook in setup.py)
PACKAGED_RECIPES = Path(__file__).resolve().parent / "_recipes"


def _recipe_roots() -> list[Path]:
    """Folders searched for a bare recipe name: ``./recipes`` (a user's own copy wins), the source
    checkout's ``recipes/``, then the copy inside the installed package."""
    roots = []
    for base in (Path.cwd() / "recipes", Path(__file__).resolve().parent.parent / "recipes", PACKAGED_RECIPES):
        roots += [base / folder for folder in RECIPE_FOLDERS]
    return roots


def find_recipe(name_or_path: str | os.PathLike) -> Path:
    """Locate a recipe: a path to a YAML file, or a bare name looked up under ``recipes/{crowd,robot,eval}/``.

    A bare name is looked up in ``./recipes``, then the source checkout's ``recipes/``, then the
    recipes inside the installed package (:data:`PACKAGED_RECIPES`), so ``torchrl-crowd train
    smoke`` works from an installed wheel in any directory.

    Raises:
        RecipeError: when no such file exists (the message lists the recipes found).
    """
    path = Path(name_or_path)
    candidates = [path]
    if path.suffix not in (".yaml", ".yml"):
        candidates.append(path.with_suffix(".yaml"))
    for root in _recipe_roots():
        candidates += [root / path.name, root / f"{path.name}.yaml"]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    known = sorted({p.stem for root in _recipe_roots() if root.is_dir() for p in root.glob("*.yaml")})
    raise RecipeError(
        f"recipe {str(name_or_path)!r}: no such file. Fix: give a path to a YAML recipe or one of {known}."
    )


def load_recipe(path: str | os.PathLike, overrides: Sequence[str] = ()) -> Recipe:
    """Read a YAML recipe file and apply ``key=value`` overrides.

    A file may start from another one with ``base: OTHER.yaml`` (a path relative to the file):
    the base's keys are read first and the file's own keys replace them, section by section, so a
    recipe lists only what makes it different (``recipes/robot/dmca_proposed_3c.yaml`` is
    ``dmca_sfm_c.yaml`` with another crowd).

    Args:
        path: a YAML file, or a recipe name under ``recipes/{crowd,robot,eval}/`` (e.g. ``"smoke"``).
        overrides: ``"dotted.key=value"`` strings.

    Returns:
        The validated, resolved :class:`Recipe`.

    Raises:
        RecipeError: missing or malformed file, a ``base`` cycle, or any schema violation.
    """
    file = find_recipe(path)
    return load_recipe_dict(_read_with_bases(file, ()), overrides, source=str(file))


def _read_with_bases(file: Path, chain: tuple[Path, ...]) -> dict[str, Any]:
    """The mapping of ``file`` on top of its ``base`` chain."""
    if file.resolve() in chain:
        raise RecipeError(f"{file}: base: the recipes {[str(p) for p in chain]} include each other. Fix: break the cycle.")
    try:
        text = file.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise RecipeError(f"{file}: not a text (UTF-8) file ({err.reason} at byte {err.start}). Fix: give a YAML "
                          "recipe file.") from None
    except OSError as err:
        raise RecipeError(f"{file}: cannot be read ({err.strerror or err}). Fix: check the path and its "
                          "permissions.") from None
    try:
        user = yaml.safe_load(text) or {}
    except yaml.YAMLError as err:
        raise RecipeError(f"{file}: not valid YAML ({err}). Fix the file's syntax.") from None
    if not isinstance(user, Mapping):
        raise RecipeError(f"{file}: expected a mapping of sections, got {type(user).__name__}. "
                          "Fix: write it as 'section:' blocks of 'key: value' lines.")
    user = dict(user)
    base = user.pop("base", None)
    if base is None:
        return user
    if not isinstance(base, str):
        raise RecipeError(f"{file}: base: expected a file name, got {base!r}. Fix: write base: OTHER.yaml.")
    base_file = (file.parent / base)
    if not base_file.is_file():
        raise RecipeError(f"{file}: base: no such file {str(base_file)!r}. Fix: give a path relative to {file.parent}.")
    merged = _read_with_bases(base_file, chain + (file.resolve(),))
    for section, value in user.items():
        if section == "crowd" and isinstance(value, str):
            value = {"name": value}
        if isinstance(value, Mapping) and isinstance(merged.get(section), Mapping):
            merged[section] = {**merged[section], **value}
        else:
            merged[section] = value
    return merged


def parse_overrides(overrides: Sequence[str]) -> list[tuple[str, Any]]:
    """Split ``"a.b=value"`` strings into ``(path, value)`` with the value parsed as YAML.

    Raises:
        RecipeError: an override without ``=`` or with an empty key.
    """
    parsed = []
    for item in overrides:
        if "=" not in item:
            raise RecipeError(
                f"override {item!r}: expected key=value (e.g. env.n_humans=10). Fix: add '=' and a value."
            )
        path, text = item.split("=", 1)
        path = path.strip()
        if not path or any(not part for part in path.split(".")):
            raise RecipeError(f"override {item!r}: empty key path. Fix: write section.key=value.")
        try:
            value = yaml.safe_load(text) if text.strip() else ""
        except yaml.YAMLError:
            value = text  # left as a string; the schema check reports a type mismatch if it matters
        parsed.append((path, value))
    return parsed


def _set_dotted(tree: dict[str, Any], path: str, value: Any) -> None:
    parts = path.split(".")
    node: Any = tree
    schema_node: Any = SCHEMA
    for depth, part in enumerate(parts[:-1]):
        prefix = ".".join(parts[:depth])
        if not isinstance(schema_node, Mapping) or part not in schema_node:
            raise _unknown_key(path, schema_node if isinstance(schema_node, Mapping) else {}, f"{prefix}." if prefix else "")
        schema_node = schema_node[part]
        if isinstance(schema_node, Field):
            if schema_node.kind == "mapping":  # env.kwargs.foo=1 writes into the free mapping
                sub = node.setdefault(part, {})
                if not isinstance(sub, dict):
                    raise RecipeError(f"{'.'.join(parts[:depth + 1])}: expected a mapping. Fix: write it as key: value.")
                sub_node = sub
                for inner in parts[depth + 1:-1]:
                    sub_node = sub_node.setdefault(inner, {})
                sub_node[parts[-1]] = value
                return
            raise RecipeError(
                f"{path}: {'.'.join(parts[:depth + 1])} is a value, not a section. "
                f"Fix: write {'.'.join(parts[:depth + 1])}=VALUE."
            )
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        if not isinstance(child, dict):
            raise RecipeError(f"{'.'.join(parts[:depth + 1])}: expected a mapping of keys, got {child!r} "
                              f"({type(child).__name__}), so {path} cannot be set. Fix: write it as 'key: value' lines.")
        node = child
    leaf_parent = ".".join(parts[:-1])
    if not isinstance(schema_node, Mapping) or parts[-1] not in schema_node:
        raise _unknown_key(path, schema_node if isinstance(schema_node, Mapping) else {},
                           f"{leaf_parent}." if leaf_parent else "")
    if not isinstance(schema_node[parts[-1]], Field):
        raise RecipeError(f"{path}: is a section, not a value. Fix: override one of its keys, e.g. {path}.KEY=VALUE.")
    node[parts[-1]] = value


def check_out_dir(path: str | os.PathLike) -> Path:
    """``path`` as a run directory that can be written, checked before anything is created in it.

    Raises:
        RecipeError: ``path`` (or one of its parents) is an existing file, or the nearest existing
            directory is not writable (the message names it).
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise RecipeError(f"run.out_dir: {str(path)!r} is a file, not a directory. Fix: give --out (run.out_dir) a "
                          "new directory, or the directory of a run to --resume.")
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise RecipeError(f"run.out_dir: {str(path)!r} lies under {str(existing)!r}, which is a file. Fix: give --out "
                          "(run.out_dir) a path under a directory.")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise RecipeError(f"run.out_dir: {str(existing)!r} is not writable, so {str(path)!r} cannot hold a run. Fix: "
                          "give --out (run.out_dir) a directory you can write to.")
    return path


def resolve_stage1_checkpoint(recipe: Recipe) -> Path | None:
    """The stage-1 checkpoint whose critic provides V*, or ``None`` when V* is not needed or given as a number.

    Raises:
        RecipeError: V* is needed (``lagrangian.mode=pi`` and ``lagrangian.v_star`` null) and the checkpoint is
            missing; the message tells which recipe to run first.
    """
    lag = recipe.lagrangian
    if lag.mode != "pi" or lag.v_star is not None:
        return None
    path = Path(fill_placeholders(lag.stage1_checkpoint, recipe._data, "lagrangian.stage1_checkpoint"))
    if not path.is_file():
        env = recipe.env
        raise RecipeError(
            f"lagrangian.stage1_checkpoint: no stage-1 checkpoint at {str(path)!r}. V* of eq. (9) comes from a "
            f"policy trained on r_main only. Fix: run `torchrl-crowd train recipes/crowd/optimal.yaml "
            f"env.scenario={env.scenario} env.n_humans={env.n_humans}` first, point "
            f"lagrangian.stage1_checkpoint=PATH at its checkpoints/last.pt, or give lagrangian.v_star=NUMBER."
        )
    return path


# ----------------------------------------------------------------------------- recipe -> objects
def condition_spaces(recipe: "Recipe | Mapping[str, Any]") -> list:
    """The :class:`~torchrl_crowd.transforms.ConditionSpace` of each condition vector a recipe's policy reads
    besides the code z (``latent.kind``): ``[]`` for ``code``, ``[RewardWeights]`` for ``ccp``, ``[PreferredSpeed]``
    for ``p_rl`` (its ``v_max`` range is the env's ``human_v_pref``)."""
    from torchrl_crowd.transforms import PreferredSpeed, RewardWeights

    cfg = recipe.to_dict() if isinstance(recipe, Recipe) else recipe
    latent = cfg["latent"]
    kind = latent.get("kind", "code")
    if kind == "ccp":
        return [RewardWeights(latent["w_goal"], latent["w_collision"])]
    if kind == "p_rl":
        import inspect

        from torchrl_crowd.envs import CrowdEnv

        v_max = cfg["env"]["kwargs"].get("human_v_pref", inspect.signature(CrowdEnv.__init__).parameters["human_v_pref"].default)
        v_max = (v_max, v_max) if isinstance(v_max, (int, float)) else v_max
        return [PreferredSpeed(v_max=v_max, v_pref_ratio=latent["v_pref_ratio"])]
    return []


class CrowdNetworks(nn.Module):
    """Every trainable piece of the human policy a recipe names, in one module (one ``state_dict``).

    Args:
        n_rays, max_range: the env's scan size and range (m).
        n_humans: humans per env (the centralised critic's input size depends on it).
        n_codes: latent codes N (0: unconditioned actor, no discriminator).
        model: the recipe's ``model`` section as a dict.
        device: parameter device.
        conditions: the :class:`~torchrl_crowd.transforms.ConditionSpace` of every further condition vector the
            actor reads at ``("humans", "condition", name)`` (:func:`condition_spaces` of the recipe).

    Attributes:
        encoder: f_β, a :class:`~torchrl_crowd.modules.TrajectoryEncoder`, shared by actor, critic and
            discriminator: it is trained by the actor loss and L_ce (eq. 6); the critic reads it detached.
        actor_net: the :class:`~torchrl_crowd.modules.LatentActor` MLP (feature ⊕ z ⊕ conditions).
        conditions: the condition spaces (a tuple; empty for the proposed model and stage 1).
        actor: its ``ProbabilisticActor`` wrapper (reads ``("humans", "feature")``).
        critic: the :class:`~torchrl_crowd.modules.CentralCritic` (V_main and V_aux heads).
        discriminator: q(z | s), or ``None`` when ``n_codes == 0``.
        policy: ``TensorDictSequential(encoder, actor)``, the collection policy.
    """

    def __init__(self, n_rays: int, max_range: float, n_humans: int, n_codes: int, model: Mapping[str, Any], device=None,
                 conditions: Sequence = ()):
        super().__init__()
        from tensordict.nn import TensorDictSequential

        from torchrl_crowd.modules import CentralCritic, Discriminator, LatentActor, ScanEncoder, TrajectoryEncoder

        scan_encoder = ScanEncoder(
            n_rays=n_rays, n_stack=model["n_stack"], pool_bins=model["pool_bins"],
            channels=tuple(model["channels"]), out_dim=model["scan_out_dim"], max_range=max_range, device=device,
        )
        self.encoder = TrajectoryEncoder(scan_encoder, state_dim=6, hidden_size=model["hidden_size"],
                                         group="humans", device=device)
        self.conditions = tuple(conditions)
        self.actor_net = LatentActor(feature_dim=model["hidden_size"], n_codes=n_codes,
                                     hidden=tuple(model["actor_hidden"]), group="humans", device=device,
                                     conditions={space.name: space.size for space in self.conditions})
        self.actor = self.actor_net.make_actor()
        from torchrl_crowd.transforms.motion_feature import MOTION_FEATURES

        self.critic = CentralCritic(feature_dim=model["hidden_size"], n_agents=n_humans,
                                    hidden=tuple(model["critic_hidden"]),
                                    centralised=model["centralised_critic"], group="humans", device=device,
                                    condition_dim=n_codes if model.get("critic_latent", False) else 0)
        disc_input = model.get("discriminator_input", "feature")
        self.discriminator = (
            Discriminator(feature_dim=len(MOTION_FEATURES) if disc_input == "motion" else model["hidden_size"],
                          n_codes=n_codes, hidden=tuple(model["discriminator_hidden"]), group="humans",
                          device=device, input=disc_input)
            if n_codes else None
        )
        self.policy = TensorDictSequential(self.encoder, self.actor)
        self.n_codes = int(n_codes)
        self.n_humans = int(n_humans)

    @classmethod
    def from_recipe(cls, recipe: "Recipe", device=None) -> "CrowdNetworks":
        """Build the networks of ``recipe`` on ``device`` (default ``run.device``)."""
        if not recipe.model.shared_actor:
            raise RecipeError(
                "model.shared_actor: false (one actor per human) is supported by HAPPOLoss but not by the "
                "recipe runner's collection policy. Fix: set model.shared_actor=true."
            )
        device = torch.device(recipe.run.device if device is None else device)
        return cls(recipe.env.n_rays, recipe.env.max_range, recipe.env.n_humans, recipe.latent.n_codes,
                   recipe.to_dict()["model"], device, conditions=condition_spaces(recipe))

    def multiply_adds_per_agent_step(self) -> int:
        """Multiply-adds of one forward pass of encoder + actor + critic for one agent-step."""
        def linear(module: nn.Module) -> int:
            return sum(p.numel() for name, p in module.named_parameters() if name.endswith("weight") and p.ndim == 2)

        critic = linear(self.critic)
        if self.critic.centralised:  # the f_share projection runs once per env step for all n agents
            critic -= int(self.critic.share_proj.weight.numel() * (1 - 1 / self.n_humans))
        return int(self.encoder.multiply_adds() + linear(self.actor_net) + critic)


def build_networks(recipe: "Recipe", device: Any = None) -> CrowdNetworks:
    """The :class:`CrowdNetworks` of a recipe (its ``env``, ``model`` and ``latent`` sections)."""
    return CrowdNetworks.from_recipe(recipe, device=device)


def build_env(recipe: Recipe, networks=None, *, num_envs: int | None = None, seed: int | None = None,
              latent_generator=None, fixed_code=None, device: Any = None, training: bool = False):
    """The training env of a recipe: ``CrowdEnv`` + ``InitTracker`` + the condition (``LatentCode`` or ``Condition``)
    + ``ScanStack`` + GRU primer.

    The condition follows ``latent.kind``: ``code`` draws z (``LatentCode``, when ``latent.n_codes`` > 0); ``ccp``
    draws the reward weights ``("humans", "condition", "reward_weights")``, which ``CrowdEnv`` applies to each
    human's reward; ``p_rl`` draws the speeds ``("humans", "condition", "speed")`` and adds the speed term
    (``PreferredSpeedReward``).

    Args:
        recipe: a validated recipe (``env``, ``model.n_stack``, ``latent.n_codes`` are read).
        networks: the :class:`CrowdNetworks` whose encoder's recurrent state the env must carry
            (``None``: no primer, e.g. for a rule-based policy).
        num_envs: override of ``env.num_envs``.
        seed: env seed (default ``run.seed``).
        latent_generator: ``torch.Generator`` of the latent / condition draws (default: a new one seeded from the seed).
        fixed_code: give every human this code instead of a random one (rollouts of one behaviour).
        device: env device (default ``run.device``).
        training: the training runner's env: apply ``env.mirror``, ``env.heading_noise``, ``env.wall_shift`` and ``env.open_fraction``
            (evaluation envs keep the scenario as it is).

    Returns:
        ``torchrl.envs.TransformedEnv`` with a ``base_env`` of type ``CrowdEnv``.

    Raises:
        RecipeError: ``CrowdEnv`` refuses a value (the message names the recipe key).
    """
    from torchrl.envs import InitTracker, TransformedEnv

    from torchrl_crowd.envs import CrowdEnv
    from torchrl_crowd.transforms import Condition, LatentCode, MotionFeature, PreferredSpeedReward, ScanStack

    env_cfg = recipe.to_dict()["env"]
    seed = recipe.run.seed if seed is None else seed
    device = torch.device(recipe.run.device if device is None else device)
    kwargs = _with_reward_costs(env_cfg["kwargs"], "human_reward",
                                {"time_penalty": (env_cfg["human_time_penalty"], "env.human_time_penalty"),
                                 "turn_penalty": (env_cfg["human_turn_penalty"], "env.human_turn_penalty"),
                                 "detour_penalty": (env_cfg["human_detour_penalty"], "env.human_detour_penalty")})
    scenario, kwargs = _scenario(env_cfg, kwargs, training)
    try:
        base = CrowdEnv(
            scenario=scenario, num_envs=num_envs or env_cfg["num_envs"], n_humans=env_cfg["n_humans"],
            robot=False, device=device, seed=seed, n_rays=env_cfg["n_rays"], max_range=env_cfg["max_range"],
            dt=env_cfg["dt"], time_limit=env_cfg["time_limit"], on_done=env_cfg["on_done"],
            human_kinematics=env_cfg["human_kinematics"], learning_groups=("humans",),
            compile_raycast=env_cfg["compile_raycast"], **kwargs,
        )
    except TypeError as err:
        raise RecipeError(f"env.kwargs: CrowdEnv rejected an argument ({err}). Fix: remove or rename it.") from None
    except ValueError as err:
        raise RecipeError(f"env: CrowdEnv rejected the recipe's env section ({err}). Fix the env.* key it names.") from None
    env = TransformedEnv(base, InitTracker())
    n_codes, spaces = recipe.latent.n_codes, condition_spaces(recipe)
    if (n_codes or spaces) and latent_generator is None:
        latent_generator = torch.Generator(device=device).manual_seed(seed + 1)
    if n_codes:
        env.append_transform(LatentCode(n_codes, group="humans", fixed_code=fixed_code, generator=latent_generator))
    for space in spaces:
        env.append_transform(Condition(space, group="humans", generator=latent_generator))
    if recipe.latent.kind == "p_rl":
        env.append_transform(PreferredSpeedReward(recipe.latent.speed_weight, recipe.latent.free_distance, group="humans"))
    if n_codes and recipe.model.discriminator_input == "motion":
        env.append_transform(MotionFeature(group="humans"))
    if recipe.model.n_stack > 1:
        env.append_transform(ScanStack(recipe.model.n_stack, group="humans"))
    if networks is not None:
        env.append_transform(networks.encoder.make_tensordict_primer(env_cfg["n_humans"]))
    return env


def _scenario(env_cfg: Mapping[str, Any], env_kwargs: dict, training: bool, learner: str = "humans") -> tuple[Any, dict]:
    """``(scenario, env_kwargs)`` for ``CrowdEnv``: the recipe's scenario name, or — for a training env with
    ``env.mirror`` / ``env.heading_noise`` / ``env.wall_shift`` / ``env.open_fraction`` set — the scenario wrapped in
    :class:`~torchrl_crowd.scenarios.Mirror` (innermost),
    :class:`~torchrl_crowd.scenarios.HeadingJitter` (the ``learner``'s agents) and
    :class:`~torchrl_crowd.scenarios.RoomJitter` (``scenario_kwargs`` then go to the wrapped scenario and
    leave ``env_kwargs``)."""
    room = env_cfg["wall_shift"] > 0 or env_cfg["open_fraction"] > 0
    mirror = env_cfg["mirror"] != "none"
    if not training or not (room or mirror or env_cfg["heading_noise"] > 0):
        return env_cfg["scenario"], env_kwargs
    from torchrl_crowd import scenarios

    kwargs = dict(env_kwargs)
    scenario = scenarios.get(env_cfg["scenario"], **(kwargs.pop("scenario_kwargs", None) or {}))
    if mirror:  # innermost: the heading jitter turns agents away from their reflected goals
        scenario = scenarios.Mirror(scenario, env_cfg["mirror"])
    if env_cfg["heading_noise"] > 0:
        scenario = scenarios.HeadingJitter(scenario, env_cfg["heading_noise"], agents="robot" if learner == "robot" else "humans")
    if room:
        scenario = scenarios.RoomJitter(scenario, env_cfg["wall_shift"], env_cfg["open_fraction"])
    return scenario, kwargs


def without_scenario_options(env_kwargs: Mapping[str, Any]) -> dict:
    """``env_kwargs`` less ``scenario_kwargs``: for an env built in another scenario than the recipe's,
    whose options (e.g. square_cross's ``robot_goals``) are the recipe scenario's own."""
    return {key: value for key, value in env_kwargs.items() if key != "scenario_kwargs"}


def _with_reward_costs(env_kwargs: dict, reward_key: str, costs: dict[str, tuple[float, str]]) -> dict:
    """A copy of ``env_kwargs`` with ``reward_key`` (``human_reward`` / ``robot_reward``) set to the paper's
    reward plus the costs of ``costs`` (``{RewardParams field: (value, recipe key)}``) that are > 0.

    Raises:
        RecipeError: ``env.kwargs`` sets the same reward as well (two sources for one value).
    """
    given = {name: value for name, (value, _) in costs.items() if value > 0}
    if not given:
        return dict(env_kwargs)
    from torchrl_crowd.envs import HUMAN_REWARD, ROBOT_REWARD

    if reward_key in env_kwargs:
        fields = " and ".join(costs[name][1] for name in given)
        raise RecipeError(f"{fields} and env.kwargs.{reward_key} both set the {reward_key.split('_')[0]} reward. Fix: "
                          f"give the costs as fields of env.kwargs.{reward_key} ({', '.join(given)}), or drop that key.")
    paper = HUMAN_REWARD if reward_key == "human_reward" else ROBOT_REWARD
    return {**env_kwargs, reward_key: replace(paper, **given)}


def build_robot_env(recipe: Recipe, *, num_envs: int | None = None, seed: int | None = None, device: Any = None,
                    scenario: str | None = None, crowd: str | None = None, n_humans: int | None = None,
                    training: bool = False):
    """The robot's env of a ``run.learner=robot`` recipe: its crowd drives the humans (see
    :func:`torchrl_crowd.robots.make_robot_env`); ``scenario`` / ``crowd`` / ``n_humans`` override the
    recipe's for testing the trained robot elsewhere (a given ``scenario`` is used as it is: the recipe's
    ``env.kwargs.scenario_kwargs`` belong to its own scenario and are dropped). ``training=True`` (the runner's env) applies
    ``env.mirror``, ``env.heading_noise`` (to the robot), ``env.wall_shift`` and ``env.open_fraction`` to the recipe's
    scenario; evaluation envs keep the scenario as it is.

    Raises:
        RecipeError: the env refuses a value, or the crowd is unknown or does not match the env (the message
            names the key and both values).
    """
    from torchrl_crowd.robots import CrowdMismatchError, make_robot_env

    cfg = recipe.to_dict()
    env_cfg, robot_cfg = cfg["env"], cfg["robot"]
    crowd_name = cfg["crowd"]["name"] if crowd is None else crowd
    env_kwargs = _with_reward_costs(env_cfg["kwargs"], "robot_reward",
                                    {"time_penalty": (robot_cfg["time_penalty"], "robot.time_penalty")})
    if scenario is None:
        scenario, env_kwargs = _scenario(env_cfg, env_kwargs, training, learner="robot")
    else:
        env_kwargs = without_scenario_options(env_kwargs)
    try:
        return make_robot_env(
            scenario=scenario, crowd=crowd_name,
            n_humans=env_cfg["n_humans"] if n_humans is None else n_humans,
            num_envs=num_envs or env_cfg["num_envs"], network=robot_cfg["network"], n_stack=cfg["model"]["n_stack"],
            reward=robot_cfg["reward"], seed=recipe.run.seed if seed is None else seed,
            device=torch.device(recipe.run.device if device is None else device),
            crowd_kwargs=cfg["crowd"]["kwargs"] if crowd is None else None,
            n_rays=env_cfg["n_rays"], max_range=env_cfg["max_range"], dt=env_cfg["dt"],
            time_limit=env_cfg["time_limit"], on_done=env_cfg["on_done"],
            human_kinematics=env_cfg["human_kinematics"], compile_raycast=env_cfg["compile_raycast"],
            robot_v_pref=robot_cfg["v_pref"], **env_kwargs,
        )
    except CrowdMismatchError as err:
        raise RecipeError(f"crowd.name: {crowd_name!r} does not fit this env: {err}") from None
    except TypeError as err:
        raise RecipeError(f"env.kwargs: CrowdEnv rejected an argument ({err}). Fix: remove or rename it.") from None
    except ValueError as err:
        raise RecipeError(f"crowd / env: {err} Fix the crowd.* or env.* key it names.") from None
