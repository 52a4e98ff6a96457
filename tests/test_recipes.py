"""Recipes: YAML + overrides, schema validation with errors that name the key path and the fix."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from torchrl_crowd.recipes import (
    SCHEMA,
    RecipeError,
    find_recipe,
    load_recipe,
    load_recipe_dict,
    parse_overrides,
    resolve_stage1_checkpoint,
    schema_keys,
)

RECIPE_DIR = Path(__file__).resolve().parent.parent / "recipes" / "crowd"
# every crowd recipe of the HAPPO schema (spdiff.yaml has its own, tested in test_crowds_spdiff*.py)
SHIPPED = sorted(p.stem for p in RECIPE_DIR.glob("*.yaml") if p.stem != "spdiff")


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_recipe_validates(name):
    recipe = load_recipe(RECIPE_DIR / f"{name}.yaml")
    assert recipe.run.name == name
    # The resolved recipe holds every schema key.
    assert sorted(_flat_keys(recipe.to_dict())) == sorted(schema_keys())


def _flat_keys(tree, prefix=""):
    for key, value in tree.items():
        if isinstance(value, dict) and key != "kwargs":
            yield from _flat_keys(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}"


def test_recipes_differ_where_the_paper_says():
    optimal, p3, p6, p24 = (load_recipe(RECIPE_DIR / f"{n}.yaml") for n in ("optimal", "proposed_3c", "proposed_6c", "proposed_24c"))
    assert (optimal.latent.n_codes, optimal.lagrangian.mode) == (0, "none")
    assert (p3.latent.n_codes, p6.latent.n_codes, p24.latent.n_codes) == (3, 6, 24)
    assert {p3.lagrangian.mode, p6.lagrangian.mode, p24.lagrangian.mode} == {"pi"}
    fixed = load_recipe(RECIPE_DIR / "fixed_lambda.yaml")
    assert fixed.lagrangian.mode == "fixed"
    no_ctde = load_recipe(RECIPE_DIR / "no_ctde.yaml")
    assert (no_ctde.model.centralised_critic, no_ctde.loss.algorithm) == (False, "ippo")
    assert p3.model.centralised_critic and p3.loss.algorithm == "happo"
    p_rl = load_recipe(RECIPE_DIR / "p_rl.yaml")
    assert (p_rl.latent.n_codes, p_rl.lagrangian.mode, p_rl.env.kwargs["human_v_pref"]) == (0, "none", [0.5, 1.5])
    smoke = load_recipe(RECIPE_DIR / "smoke.yaml")
    assert smoke.env.scenario == "open_room" and 1 <= smoke.env.n_humans <= 2
    m3, m6, pace = (load_recipe(RECIPE_DIR / f"{n}.yaml")
                    for n in ("proposed_3c_motion", "proposed_6c_motion", "proposed_3c_pace"))
    assert (m3.latent.n_codes, m6.latent.n_codes, pace.latent.n_codes) == (3, 6, 3)
    for motion in (m3, m6, pace):  # the paper's method plus the options of docs/training.md
        assert (motion.model.discriminator_input, motion.model.critic_latent) == ("motion", True)
        assert motion.lagrangian.constraint_states == "episode_return"
    assert (m3.env.human_time_penalty, m6.env.human_time_penalty, pace.env.human_time_penalty) == (1.0, 1.0, 2.0)
    assert "optimal_tp2-" in pace.lagrangian.stage1_checkpoint  # stage 1 with the same time cost
    straight = load_recipe(RECIPE_DIR / "proposed_6c_straight.yaml")  # pace with six codes and a detour cost
    assert (straight.latent.n_codes, straight.env.human_time_penalty, straight.env.human_detour_penalty) == (6, 2.0, 10.0)
    assert "optimal_tp2_detour10-" in straight.lagrangian.stage1_checkpoint and pace.env.human_detour_penalty == 0.0
    assert (p3.model.discriminator_input, p3.model.critic_latent, p3.env.human_time_penalty) == ("feature", False, 0.0)


def test_overrides_are_typed_by_the_schema():
    recipe = load_recipe(
        RECIPE_DIR / "proposed_3c.yaml",
        ["env.scenario=square_cross", "env.n_humans=10", "optim.actor_lr=1e-4", "model.channels=[16,16]",
         "lagrangian.v_star=12.5", "run.target_success=null", "env.kwargs.foo=1"],
    )
    assert recipe.env.scenario == "square_cross" and recipe.env.n_humans == 10
    assert isinstance(recipe.optim.actor_lr, float) and recipe.optim.actor_lr == pytest.approx(1e-4)
    assert recipe.model.channels == [16, 16]
    assert recipe.lagrangian.v_star == 12.5 and recipe.run.target_success is None
    assert recipe.env.kwargs == {"foo": 1}
    assert recipe.get("env.n_humans") == 10
    assert str(recipe.out_dir) == "runs/crowd/proposed_3c-square_cross-10h"


def test_sequence_length_multiplies_the_sequences_minibatches_can_split():
    recipe = load_recipe_dict({"env": {"num_envs": 2}, "optim": {"num_minibatches": 8, "sequence_length": 16}})
    assert recipe.optim.num_minibatches == 8  # 2 envs x 64 steps / 16 = 8 sequences


def test_int_where_a_float_is_expected_becomes_a_float():
    recipe = load_recipe_dict({"loss": {"huber_delta": 5}})
    assert recipe.loss.huber_delta == 5.0 and isinstance(recipe.loss.huber_delta, float)


@pytest.mark.parametrize(
    "user, overrides, fragments",
    [
        ({"env": {"n_humanz": 5}}, [], ["env.n_humanz", "unknown key", "did you mean 'env.n_humans'"]),
        ({}, ["optim.ppo_epoch=3"], ["optim.ppo_epoch", "did you mean 'optim.ppo_epochs'"]),
        ({}, ["envv.n_humans=3"], ["envv.n_humans", "did you mean 'env.n_humans'"]),
        ({"env": {"n_humans": "five"}}, [], ["env.n_humans", "expected an integer", "Fix"]),
        ({"env": {"n_humans": 2.5}}, [], ["env.n_humans", "expected an integer"]),
        ({"model": {"shared_actor": "yes"}}, [], ["model.shared_actor", "true or false"]),
        ({"optim": {"actor_lr": "fast"}}, [], ["optim.actor_lr", "a number"]),
        ({"optim": {"actor_lr": -1.0}}, [], ["optim.actor_lr", "out of range", "> 0"]),
        ({"loss": {"gamma": 1.5}}, [], ["loss.gamma", "<= 1"]),
        ({"robot": {"init_speed": 1.0}}, [], ["robot.init_speed", "out of range", "< 1.0"]),
        ({"robot": {"goal_steer": -0.5}}, [], ["robot.goal_steer", ">= 0"]),
        ({"env": {"scenario": "circle_crss"}}, [], ["env.scenario", "did you mean 'circle_cross'"]),
        ({"logging": {"backends": ["csv", "tensorbord"]}}, [], ["logging.backends[1]", "tensorboard"]),
        ({"model": {"channels": [16, 0]}}, [], ["model.channels[1]", ">= 1"]),
        ({"model": {"channels": 16}}, [], ["model.channels", "a list"]),
        ({"env": {"n_humans": None}}, [], ["env.n_humans", "null is not allowed"]),
        ({"env": 5}, [], ["env", "expected a mapping"]),
        ({}, ["env.n_humans"], ["env.n_humans", "key=value"]),
        ({}, ["env=3"], ["env", "is a section"]),
        ({}, ["env.n_humans.x=3"], ["env.n_humans", "is a value, not a section"]),
        ({"run": {"out_dir": "runs/{env.scenari}"}}, [], ["run.out_dir", "{env.scenari}", "did you mean 'env.scenario'"]),
        ({"latent": {"n_codes": 0}}, [], ["lagrangian.mode", "latent.n_codes=0"]),
        ({"lagrangian": {"mode": "none"}}, [], ["lagrangian.mode", "latent.n_codes=3"]),
        ({"latent": {"n_codes": 1}}, [], ["latent.n_codes", "1 code"]),
        ({"env": {"num_envs": 2}, "optim": {"num_minibatches": 9}}, [], ["optim.num_minibatches", "8 sequences"]),
        ({"optim": {"sequence_length": 10}}, [], ["optim.sequence_length", "collector.rollout_steps=64"]),
    ],
)
def test_bad_recipes_name_the_key_path_and_the_fix(user, overrides, fragments):
    with pytest.raises(RecipeError) as info:
        load_recipe_dict(user, overrides)
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, message


def test_missing_stage1_checkpoint_tells_which_recipe_to_run(tmp_path):
    recipe = load_recipe(
        RECIPE_DIR / "proposed_3c.yaml",
        ["env.scenario=square_cross", f"lagrangian.stage1_checkpoint={tmp_path}/missing/last.pt"],
    )
    with pytest.raises(RecipeError) as info:
        resolve_stage1_checkpoint(recipe)
    message = str(info.value)
    assert "lagrangian.stage1_checkpoint" in message
    assert "recipes/crowd/optimal.yaml env.scenario=square_cross env.n_humans=5" in message
    assert "lagrangian.v_star" in message


def test_stage1_checkpoint_resolution(tmp_path):
    ckpt = tmp_path / "optimal-circle_cross-5h" / "checkpoints" / "last.pt"
    ckpt.parent.mkdir(parents=True)
    ckpt.write_bytes(b"x")
    template = f"{tmp_path}/optimal-{{env.scenario}}-{{env.n_humans}}h/checkpoints/last.pt"
    recipe = load_recipe(RECIPE_DIR / "proposed_3c.yaml", [f"lagrangian.stage1_checkpoint={template}"])
    assert resolve_stage1_checkpoint(recipe) == ckpt
    # A given V* or a mode without constraint needs no checkpoint.
    assert resolve_stage1_checkpoint(load_recipe(RECIPE_DIR / "proposed_3c.yaml", ["lagrangian.v_star=3.0"])) is None
    assert resolve_stage1_checkpoint(load_recipe(RECIPE_DIR / "fixed_lambda.yaml")) is None
    assert resolve_stage1_checkpoint(load_recipe(RECIPE_DIR / "optimal.yaml")) is None


def test_resolved_yaml_round_trips(tmp_path):
    recipe = load_recipe(RECIPE_DIR / "proposed_6c.yaml", ["env.n_humans=10", "optim.actor_lr=2e-4"])
    path = tmp_path / "recipe.yaml"
    path.write_text(recipe.to_yaml())
    again = load_recipe(path)
    assert again.to_dict() == recipe.to_dict()


def test_file_errors(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("env: [unclosed\n")
    with pytest.raises(RecipeError, match="not valid YAML"):
        load_recipe(bad)
    with pytest.raises(RecipeError, match="no such file"):
        load_recipe(tmp_path / "nope.yaml")
    assert find_recipe("smoke") == RECIPE_DIR / "smoke.yaml"


def test_override_values_are_parsed_as_yaml():
    assert parse_overrides(["a.b=[1, 2]", "c.d=null", "e.f=true", "g.h=text", "i.j="]) == [
        ("a.b", [1, 2]), ("c.d", None), ("e.f", True), ("g.h", "text"), ("i.j", ""),
    ]


def test_schema_defaults_are_admissible():
    # A recipe that omits a key gets its default: each default must pass its own field's check.
    recipe = load_recipe_dict({})
    for path in schema_keys():
        field = SCHEMA
        for part in path.split("."):  # sections may nest (collector.ray.address)
            field = field[part]
        assert recipe.get(path) == field.default
    assert load_recipe_dict(yaml.safe_load(recipe.to_yaml())).to_dict() == recipe.to_dict()


def test_human_time_penalty_is_off_by_default_and_reaches_the_env():
    from torchrl_crowd.recipes import build_env

    base = {"env": {"scenario": "open_room", "n_humans": 2, "num_envs": 2, "n_rays": 16}, "model": {"pool_bins": 16},
            "latent": {"n_codes": 0}, "lagrangian": {"mode": "none"}}
    assert build_env(load_recipe_dict(base)).base_env.rewards["humans"].time_penalty == 0.0
    penalised = load_recipe_dict({**base, "env": {**base["env"], "human_time_penalty": 0.5}})
    rewards = build_env(penalised).base_env.rewards
    assert rewards["humans"].time_penalty == 0.5 and rewards["humans"].goal == 10.0 and rewards["robot"].time_penalty == 0.0
    with pytest.raises(RecipeError, match="human_time_penalty"):
        load_recipe_dict({**base, "env": {**base["env"], "human_time_penalty": -1.0}})
    both = load_recipe_dict({**base, "env": {**base["env"], "human_time_penalty": 0.5,
                                             "kwargs": {"human_reward": [10, -20, 0, 2, 0]}}})
    with pytest.raises(RecipeError, match="both set the human reward"):
        build_env(both)


def test_human_turn_and_detour_penalties_reach_the_human_reward_with_the_time_penalty():
    from torchrl_crowd.recipes import build_env

    base = {"env": {"scenario": "open_room", "n_humans": 2, "num_envs": 2, "n_rays": 16}, "model": {"pool_bins": 16},
            "latent": {"n_codes": 0}, "lagrangian": {"mode": "none"}}
    assert build_env(load_recipe_dict(base)).base_env.rewards["humans"].turn_penalty == 0.0
    costs = load_recipe_dict({**base, "env": {**base["env"], "human_turn_penalty": 0.3, "human_time_penalty": 2.0,
                                              "human_detour_penalty": 10.0}})
    rewards = build_env(costs).base_env.rewards
    assert rewards["humans"].turn_penalty == 0.3 and rewards["humans"].time_penalty == 2.0
    assert rewards["humans"].detour_penalty == 10.0 and rewards["humans"].goal == 10.0
    assert rewards["robot"].turn_penalty == 0.0
    with pytest.raises(RecipeError, match="human_turn_penalty"):
        load_recipe_dict({**base, "env": {**base["env"], "human_turn_penalty": -0.1}})
    clash = load_recipe_dict({**base, "env": {**base["env"], "human_turn_penalty": 0.3,
                                              "kwargs": {"human_reward": [10, -20, 0, 2, 0]}}})
    with pytest.raises(RecipeError, match="env.human_turn_penalty and env.kwargs.human_reward both set"):
        build_env(clash)


def test_robot_time_penalty_reaches_only_the_robot_reward():
    from torchrl_crowd.recipes import build_robot_env

    base = {"run": {"learner": "robot"}, "env": {"scenario": "open_room", "n_humans": 2, "num_envs": 2, "n_rays": 16},
            "crowd": {"name": "constant_velocity"}, "latent": {"n_codes": 0}, "lagrangian": {"mode": "none"},
            "model": {"n_stack": 3}}
    assert build_robot_env(load_recipe_dict(base)).base_env.rewards["robot"].time_penalty == 0.0
    penalised = load_recipe_dict({**base, "robot": {"time_penalty": 0.5}})
    rewards = build_robot_env(penalised).base_env.rewards
    assert rewards["robot"].time_penalty == 0.5 and rewards["robot"].collision == -20.0
    assert rewards["robot"].comfort_distance == 1.0 and rewards["humans"].time_penalty == 0.0
    with pytest.raises(RecipeError, match="robot.reward=paper"):  # refused when the recipe loads
        load_recipe_dict({**base, "robot": {"time_penalty": 0.5, "reward": "drl_vo"}})
    both = load_recipe_dict({**base, "robot": {"time_penalty": 0.5},
                             "env": {**base["env"], "kwargs": {"robot_reward": [10, -20, 1, 2, 0.2]}}})
    with pytest.raises(RecipeError, match="both set the robot reward"):
        build_robot_env(both)


def test_room_randomization_applies_to_training_envs_only_and_is_validated():
    from torchrl_crowd.recipes import build_env, build_robot_env
    from torchrl_crowd.scenarios import RoomJitter, SquareCross

    robot = {"run": {"learner": "robot"}, "env": {"scenario": "square_cross", "n_humans": 2, "num_envs": 2, "n_rays": 16,
                                                  "wall_shift": 1.0, "open_fraction": 0.5,
                                                  "kwargs": {"scenario_kwargs": {"width": 4.0}}},
             "crowd": {"name": "constant_velocity"}, "latent": {"n_codes": 0}, "lagrangian": {"mode": "none"},
             "model": {"n_stack": 3}}
    recipe = load_recipe_dict(robot)
    trained = build_robot_env(recipe, training=True).base_env.scenario
    assert isinstance(trained, RoomJitter) and trained.base.width == 4.0  # scenario_kwargs reach the wrapped room
    assert (trained.max_shift, trained.open_fraction) == (1.0, 0.5)
    assert isinstance(build_robot_env(recipe).base_env.scenario, SquareCross)  # evaluation keeps the room
    plain_room = load_recipe_dict({**robot, "env": {**robot["env"], "kwargs": {}}})
    tested_elsewhere = build_robot_env(plain_room, training=True, scenario="circle_cross").base_env.scenario
    assert tested_elsewhere.name == "circle_cross" and not isinstance(tested_elsewhere, RoomJitter)
    crowd = {"env": {"scenario": "circle_cross", "n_humans": 2, "num_envs": 2, "n_rays": 16, "wall_shift": 0.5},
             "model": {"pool_bins": 16}, "latent": {"n_codes": 0}, "lagrangian": {"mode": "none"}}
    assert isinstance(build_env(load_recipe_dict(crowd), training=True).base_env.scenario, RoomJitter)
    assert not isinstance(build_env(load_recipe_dict(crowd)).base_env.scenario, RoomJitter)
    from torchrl_crowd.scenarios import HeadingJitter

    heading = load_recipe_dict({**robot, "env": {**robot["env"], "heading_noise": 1.5, "kwargs": {}}})
    wrapped = build_robot_env(heading, training=True).base_env.scenario
    assert isinstance(wrapped, RoomJitter) and isinstance(wrapped.base, HeadingJitter)
    assert wrapped.base.agents == "robot" and wrapped.base.max_angle == 1.5  # the robot learner turns the robot
    crowd_heading = load_recipe_dict({**crowd, "env": {**crowd["env"], "wall_shift": 0.0, "heading_noise": 0.5}})
    turned = build_env(crowd_heading, training=True).base_env.scenario
    assert isinstance(turned, HeadingJitter) and turned.agents == "humans"
    from torchrl_crowd.scenarios import Mirror

    mirrored = load_recipe_dict({**robot, "env": {**robot["env"], "heading_noise": 1.5, "mirror": "xy", "kwargs": {}}})
    innermost = build_robot_env(mirrored, training=True).base_env.scenario.base
    assert isinstance(innermost, HeadingJitter) and isinstance(innermost.base, Mirror) and innermost.base.axes == "xy"
    assert isinstance(build_robot_env(mirrored).base_env.scenario, SquareCross)  # evaluation keeps the room
    with pytest.raises(RecipeError, match="env.mirror"):
        load_recipe_dict({**crowd, "env": {**crowd["env"], "mirror": "yes"}})
    with pytest.raises(RecipeError, match="heading_noise"):
        load_recipe_dict({**crowd, "env": {**crowd["env"], "heading_noise": 4.0}})
    with pytest.raises(RecipeError, match="open_fraction"):
        load_recipe_dict({**crowd, "env": {**crowd["env"], "open_fraction": 2.0}})
    with pytest.raises(RecipeError, match="env.wall_shift / env.open_fraction: RoomJitter needs a room of 4 walls"):
        load_recipe_dict({**crowd, "env": {**crowd["env"], "scenario": "open_room"}})
