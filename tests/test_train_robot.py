"""The one runner trains a robot among any crowd: it learns, resumes exactly, refuses a mismatched crowd."""
from __future__ import annotations

import csv
from pathlib import Path

import pytest
import torch

from torchrl_crowd.hooks import Checkpointer
from torchrl_crowd.recipes import RecipeError, load_recipe
from torchrl_crowd.robots import RobotPolicy
from torchrl_crowd.train import LEARNERS, train

ROBOT_RECIPES = Path(__file__).resolve().parent.parent / "recipes" / "robot"

# A tiny robot run: 1 ORCA human in the open room, 64-ray scans, small batches.
TINY_ROBOT = [
    "run.threads=1", "env.scenario=open_room", "env.n_humans=1", "env.num_envs=4", "env.n_rays=64",
    "collector.rollout_steps=8", "optim.ppo_epochs=2", "optim.num_minibatches=2", "logging.progress_bar=false",
    "checkpoint.every=1", "crowd=orca",
]


def _quiet(*_):
    pass


def test_every_robot_recipe_resolves_with_its_crowd():
    for path in sorted(ROBOT_RECIPES.glob("*.yaml")):
        recipe = load_recipe(path)
        assert recipe.run.learner == "robot" and recipe.crowd.name, path
        assert recipe.env.scenario == "square_cross" and recipe.env.n_humans == 4, path  # the paper's protocol


def test_robot_learns_to_reach_its_goal(tmp_path):
    """Among one ORCA human, a few thousand frames of PPO beat the untrained robot's success by a margin."""
    recipe = load_recipe(ROBOT_RECIPES / "dmca_sfm_c.yaml", TINY_ROBOT + [
        "env.num_envs=16", "collector.rollout_steps=32", "collector.total_frames=60000", "optim.actor_lr=1e-3",
        "optim.critic_lr=1e-3", "checkpoint.every=50", "logging.success_window=3",
        # noise wide enough that the untrained robot rarely arrives (success 0.06-0.33 over its first iterations),
        # narrow enough that it does not learn to stand still: sigma = 0.37 learned in each of seeds 0-3 (final
        # success 0.85-0.97); sigma = 0.61 froze the default seed on one machine and not on another
        "robot.init_log_std=-1.0",
        # without a time cost this tiny run can learn to keep away until the time limit (the freezing robot,
        # docs/robots.md) from a one-ulp change of the collision distances; with it, getting through pays
        "robot.time_penalty=0.5",
    ])
    summary = train(recipe, tmp_path, echo=_quiet)
    rows = list(csv.DictReader(open(tmp_path / "metrics.csv")))
    untrained = sum(float(r["success_rate"] or 0) for r in rows[:3]) / 3
    print(f"robot success: untrained {untrained:.2f} -> {summary['success_rate']:.2f} after {summary['frames']} frames")
    assert summary["learner"] == "robot"
    assert summary["success_rate"] >= untrained + 0.3, summary


@pytest.mark.parametrize("crowd", ["orca", "proposed_3c/open_room"])
def test_robot_resume_continues_exactly(tmp_path, crowd):
    """Two iterations + resume + one = three straight, bit for bit (rule-based and learned, stateful crowds)."""
    extra = ["env.n_rays=720", "env.kwargs={human_fov_deg: 110.0}"] if "/" in crowd else []
    overrides = TINY_ROBOT + [f"crowd={crowd}"] + extra
    straight = load_recipe(ROBOT_RECIPES / "dmca_sfm_c.yaml", overrides + ["run.max_iterations=3"])
    train(straight, tmp_path / "straight", echo=_quiet)
    first = load_recipe(ROBOT_RECIPES / "dmca_sfm_c.yaml", overrides + ["run.max_iterations=2"])
    train(first, tmp_path / "resumed", echo=_quiet)
    train(straight, tmp_path / "resumed", resume=True, echo=_quiet)
    a = Checkpointer.load(tmp_path / "straight" / "checkpoints" / "last.pt")
    b = Checkpointer.load(tmp_path / "resumed" / "checkpoints" / "last.pt")
    assert a["iteration"] == b["iteration"] == 3
    for key, value in a["model"].items():
        assert torch.equal(value, b["model"][key]), key
    policy = RobotPolicy.load(tmp_path / "straight")
    env = policy.make_env(num_envs=2)
    rollout = env.rollout(5, policy)
    assert rollout.get(("robot", "action")).shape == (2, 5, 1, 2)


def test_robot_recipe_refuses_a_crowd_that_does_not_fit_the_env(tmp_path):
    # a learned crowd trained with 720-ray scans on a 64-ray env: both values named
    recipe = load_recipe(ROBOT_RECIPES / "dmca_sfm_c.yaml", TINY_ROBOT + ["crowd=proposed_3c/open_room"])
    with pytest.raises(RecipeError, match=r"n_rays=720.*n_rays=64"):
        train(recipe, tmp_path, echo=_quiet)
    # a holonomic ORCA driving unicycle humans
    recipe = load_recipe(ROBOT_RECIPES / "dmca_sfm_c.yaml", TINY_ROBOT + ["crowd.kwargs={kinematics: holonomic}"])
    with pytest.raises(RecipeError, match=r"'holonomic'.*'unicycle'"):
        train(recipe, tmp_path / "b", echo=_quiet)
    with pytest.raises(RecipeError, match="crowd.name"):
        load_recipe(ROBOT_RECIPES / "dmca_sfm_c.yaml", ["crowd=null"])
    with pytest.raises(RecipeError, match="not a rule-based model"):
        train(load_recipe(ROBOT_RECIPES / "dmca_sfm_c.yaml", TINY_ROBOT + ["crowd=orcaa"]), tmp_path / "c", echo=_quiet)


def test_crowd_recipes_refuse_a_crowd_entry():
    with pytest.raises(RecipeError, match="run.learner=robot"):
        load_recipe("smoke", ["crowd=sfm_c"])
    assert set(LEARNERS) == {"humans", "robot"}


def test_recipe_base_chain_merges_sections_and_refuses_cycles(tmp_path):
    (tmp_path / "a.yaml").write_text(f"base: {ROBOT_RECIPES / 'dmca_sfm_c.yaml'}\nrun: {{name: a}}\ncrowd: orca\n")
    recipe = load_recipe(tmp_path / "a.yaml")
    assert (recipe.run.name, recipe.run.learner, recipe.crowd.name, recipe.env.n_humans) == ("a", "robot", "orca", 4)
    (tmp_path / "b.yaml").write_text("base: c.yaml\n")
    (tmp_path / "c.yaml").write_text("base: b.yaml\n")
    with pytest.raises(RecipeError, match="cycle"):
        load_recipe(tmp_path / "b.yaml")
    (tmp_path / "d.yaml").write_text("base: missing.yaml\n")
    with pytest.raises(RecipeError, match="no such file"):
        load_recipe(tmp_path / "d.yaml")


def test_drl_vo_robot_trains_with_its_reward_and_resumes(tmp_path):
    overrides = TINY_ROBOT + ["env.n_rays=80", "optim.ppo_epochs=1", "optim.num_minibatches=1",
                              "collector.rollout_steps=4", "env.num_envs=2"]
    recipe = load_recipe(ROBOT_RECIPES / "drl_vo_sfm_c.yaml", overrides + ["run.max_iterations=2"])
    assert (recipe.robot.network, recipe.robot.variant, recipe.robot.reward) == ("drl_vo", "narrow", "drl_vo")
    summary = train(load_recipe(ROBOT_RECIPES / "drl_vo_sfm_c.yaml", overrides + ["run.max_iterations=1"]),
                    tmp_path, echo=_quiet)
    assert summary["iterations"] == 1
    summary = train(recipe, tmp_path, resume=True, echo=_quiet)
    assert summary["iterations"] == 2
    state = Checkpointer.load(tmp_path / "checkpoints" / "last.pt")
    assert any(key.startswith("critic_net.") for key in state["model"])
    batch_reward_terms = RobotPolicy.load(tmp_path).make_env(num_envs=2).rollout(3).get(
        ("next", "robot", "info", "drl_vo_reward_vo"))
    assert batch_reward_terms.shape == (2, 3, 1, 1)


def test_the_runner_trains_in_the_randomized_room_and_evaluates_in_the_plain_one():
    from torchrl_crowd.recipes import build_robot_env
    from torchrl_crowd.scenarios import RoomJitter, SquareCross
    from torchrl_crowd.train import build_robot_learner

    recipe = load_recipe(ROBOT_RECIPES / "dmca_sfm_c_room_jitter.yaml",
                         overrides=["env.num_envs=4", "env.n_rays=64", "model.pool_bins=32"])
    learner = build_robot_learner(recipe, torch.device("cpu"), seed=0)
    assert isinstance(learner.env.base_env.scenario, RoomJitter)
    assert learner.env.base_env.scenario.max_shift == 2.5 and learner.env.base_env.scenario.open_fraction == 0.2
    assert type(build_robot_env(recipe).base_env.scenario) is SquareCross


def test_robot_init_from_starts_from_trained_weights_and_refuses_another_architecture(tmp_path):
    """robot.init_from copies every weight of a trained robot; a run directory of another stack is refused by name."""
    source = tmp_path / "source"
    train(load_recipe(ROBOT_RECIPES / "dmca_sfm_c.yaml", TINY_ROBOT + ["run.max_iterations=1"]), source, echo=_quiet)
    trained = Checkpointer.load(source / "checkpoints" / "last.pt")["model"]

    fresh = LEARNERS["robot"](load_recipe(ROBOT_RECIPES / "dmca_sfm_c.yaml", TINY_ROBOT), torch.device("cpu"), 1)
    assert any(not torch.equal(v, trained[k]) for k, v in fresh.networks.state_dict().items())
    tuned = load_recipe(ROBOT_RECIPES / "dmca_sfm_c.yaml", TINY_ROBOT + [f"robot.init_from={source}",
                                                                          "robot.init_log_std=1.0"])
    started = LEARNERS["robot"](tuned, torch.device("cpu"), 1).networks.state_dict()
    assert started.keys() == trained.keys()
    assert all(torch.equal(v, trained[k]) for k, v in started.items())  # the log-std too, not init_log_std

    summary = train(load_recipe(ROBOT_RECIPES / "dmca_sfm_c.yaml", TINY_ROBOT + [
        f"robot.init_from={source}", "run.max_iterations=1"]), tmp_path / "tuned", echo=_quiet)
    assert summary["iterations"] == 1
    moved = tmp_path / "moved"
    source.rename(moved)  # a resumed run restores its own weights: it needs its init_from source no more
    summary = train(load_recipe(ROBOT_RECIPES / "dmca_sfm_c.yaml", TINY_ROBOT + [
        f"robot.init_from={source}", "run.max_iterations=2"]), tmp_path / "tuned", resume=True, echo=_quiet)
    assert summary["iterations"] == 2
    source = moved

    with pytest.raises(RecipeError, match=r"robot.init_from: .*model.n_stack=3.* have 1"):
        LEARNERS["robot"](load_recipe(ROBOT_RECIPES / "dmca_sfm_c.yaml", TINY_ROBOT + [
            f"robot.init_from={source}", "model.n_stack=1"]), torch.device("cpu"), 1)
    with pytest.raises(RecipeError, match="robot.init_from: .*no checkpoint"):
        LEARNERS["robot"](load_recipe(ROBOT_RECIPES / "dmca_sfm_c.yaml", TINY_ROBOT + [
            f"robot.init_from={tmp_path / 'nowhere'}"]), torch.device("cpu"), 1)
