"""Success, z-identifiability and head-on diversity per condition of a crowd (tiny untrained networks, a shipped
model, rule-based references)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch

from torchrl_crowd.crowds import ConstantVelocity, LearnedCrowd
from torchrl_crowd.eval import crowd_success, head_on_diversity, latent_identifiability
from torchrl_crowd.eval.figures import fig4
from torchrl_crowd.eval.learned_crowd import default_conditions
from torchrl_crowd.recipes import load_recipe
from torchrl_crowd.train import train

from _tiny_recipe import train_tiny  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
#: one iteration of the CCP / P-RL recipes with a network of a few thousand weights, 2 humans in the open room
TINY_CONDITIONED = [
    "run.max_iterations=1", "env.num_envs=4", "collector.rollout_steps=8", "logging.progress_bar=false",
    "run.threads=1", "run.target_success=null", "env.n_rays=64", "env.compile_raycast=false", "env.time_limit=4.0",
    "env.n_humans=2", "env.scenario=open_room", "model.pool_bins=16", "model.channels=[4,4]",
    "model.scan_out_dim=16", "model.hidden_size=16", "model.actor_hidden=[16]", "model.critic_hidden=[16]",
    "optim.ppo_epochs=1", "optim.sequence_length=4",
]


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def crowd(tmp_path_factory):
    out = train_tiny(tmp_path_factory.mktemp("eval_learned"), ["env.time_limit=4.0"])
    return LearnedCrowd.load(out, seed=0)


@pytest.fixture(scope="module")
def conditioned(tmp_path_factory):
    """{"ccp": crowd, "p_rl": crowd}: tiny one-iteration CCP and P-RL checkpoints."""
    crowds = {}
    for name in ("ccp", "p_rl"):
        out = tmp_path_factory.mktemp(name)
        train(load_recipe(ROOT / "recipes" / "crowd" / f"{name}.yaml", TINY_CONDITIONED), out, echo=lambda *_: None)
        crowds[name] = LearnedCrowd.load(out, seed=0)
    return crowds


def test_success_counts_known_outcomes():
    # a lone goal-directed walker always arrives; two of them walking head-on always collide
    alone = crowd_success(ConstantVelocity(), "open_room", 1, episodes=8, seed=0)
    assert alone["success"] == 1.0 and alone["collision"] == 0.0 and alone["human_episodes"] == 8
    assert 1.0 < alone["mean_time_to_goal_s"] < 25.0
    # it walks the straight line: its path is the start-to-goal distance, straight at the goal
    assert alone["path_ratio"] == pytest.approx(1.0, abs=0.05) and alone["goal_angle_deg"] < 2.0
    head_on = head_on_diversity(ConstantVelocity(), samples=3, seed=0)["per_z"]["none"]
    assert head_on["collision"] == 1.0 and head_on["none"] == 3 and head_on["min_separation_min"] <= 0.0


def test_success_of_a_learned_crowd(crowd):
    result = crowd_success(crowd, episodes=12, seed=3)
    assert result["episodes"] == 12 and result["n_humans"] == 2 and result["human_episodes"] == 24
    assert math.isclose(result["success"] + result["collision"] + result["timeout"], 1.0)
    assert all(0.0 <= result[k] <= 1.0 for k in ("success", "collision", "timeout"))
    assert set(result["per_z"]) == {0, 1, 2}
    assert sum(v["human_episodes"] for v in result["per_z"].values()) == 24  # every code 8 times
    assert all(v["human_episodes"] == 8 for v in result["per_z"].values())
    again = crowd_success(crowd, episodes=12, seed=3)
    assert {k: v for k, v in again.items() if k != "wall_s"} == {k: v for k, v in result.items() if k != "wall_s"}
    one_code = crowd_success(crowd, episodes=6, seed=3, z=2)
    assert set(one_code["per_z"]) == {2} and one_code["per_z"][2]["human_episodes"] == 12


def test_success_bad_input(crowd):
    with pytest.raises(ValueError, match="episodes"):
        crowd_success(crowd, episodes=0)
    with pytest.raises(ValueError, match="z must be"):
        crowd_success(crowd, episodes=2, z=3)
    with pytest.raises(ValueError, match="z must be"):
        crowd_success(crowd, episodes=2, z=1.5)
    with pytest.raises(ValueError, match="z must be"):
        crowd_success(crowd, episodes=2, z=torch.tensor([0, 1, 2]))  # 3 codes for 2 humans
    with pytest.raises(ValueError):
        crowd_success(crowd, "open_room", 7, episodes=2)  # open_room holds at most 3 humans
    with pytest.raises(ValueError, match="no latent codes"):
        crowd_success(ConstantVelocity(), "open_room", 1, episodes=2, z=0)


def test_latent_identifiability(crowd):
    result = latent_identifiability(crowd, episodes=10, seed=1, steps=50)
    assert result["train_episodes"] == 7 and result["test_episodes"] == 3 and result["test_human_episodes"] == 6
    for key in ("step_accuracy", "episode_accuracy", "motion_accuracy", "train_step_accuracy", "rollout_success"):
        assert 0.0 <= result[key] <= 1.0, key
    assert result["chance"] == pytest.approx(1 / 3)
    confusion = torch.tensor(result["confusion"])
    assert confusion.shape == (3, 3) and int(confusion.sum()) > 0
    assert float(confusion.diagonal().sum() / confusion.sum()) == pytest.approx(result["step_accuracy"])
    again = latent_identifiability(crowd, episodes=10, seed=1, steps=50)
    assert {k: v for k, v in again.items() if k != "wall_s"} == {k: v for k, v in result.items() if k != "wall_s"}
    with pytest.raises(ValueError, match="episodes"):
        latent_identifiability(crowd, episodes=3)
    with pytest.raises(ValueError, match="train_fraction"):
        latent_identifiability(crowd, episodes=6, train_fraction=1.0)
    with pytest.raises(ValueError, match="latent codes"):
        latent_identifiability(ConstantVelocity(), "open_room", 2, episodes=6)


class _SpeedByCode(LearnedCrowd):
    """z sets the walking speed (30 %, 65 %, 100 % of the policy's): behaviour that identifies z."""

    def forward(self, tensordict):
        tensordict = super().forward(tensordict)
        scale = torch.tensor([0.3, 0.65, 1.0])[tensordict.get(("humans", "crowd_latent"))]
        action = tensordict.get(("humans", "action"))
        tensordict.set(("humans", "action"), torch.stack([action[..., 0] * scale, action[..., 1]], -1))
        return tensordict


class _IgnoresCode(LearnedCrowd):
    """Acts with code 0 whatever code it is given: nothing identifies z."""

    def forward(self, tensordict):
        codes = tensordict.get(("humans", "crowd_latent")).clone()
        tensordict.set(("humans", "crowd_latent"), torch.zeros_like(codes))
        tensordict = super().forward(tensordict)
        tensordict.set(("humans", "crowd_latent"), codes)
        return tensordict


def test_identifiability_tells_informative_from_uninformative_codes(crowd):
    options = dict(episodes=60, seed=2, steps=300, env_overrides={"on_done": "stop"})
    informative = latent_identifiability(_SpeedByCode(crowd.networks, crowd.recipe, seed=0), **options)
    # chance is 1/3; a 16-unit untrained f_beta carries the speed less sharply than the positions do
    assert informative["motion_accuracy"] >= 0.8 and informative["episode_accuracy"] >= 0.65, informative
    uninformative = latent_identifiability(_IgnoresCode(crowd.networks, crowd.recipe, seed=0), **options)
    # held-out accuracy stays near chance (1/3) although the classifier may fit its training episodes
    assert uninformative["episode_accuracy"] < 0.6 and uninformative["motion_accuracy"] < 0.6, uninformative


def test_head_on_diversity(crowd, tmp_path):
    figure = tmp_path / "fig4.png"
    result = head_on_diversity(crowd, samples=3, seed=0, figure=figure)
    assert set(result["per_z"]) == {0, 1, 2}
    for row in result["per_z"].values():
        assert row["right"] + row["left"] + row["none"] == 3
        assert 0.0 <= row["success"] <= 1.0 and row["min_separation_min"] <= row["min_separation_mean"]
    assert 0.0 <= result["side_spread"] <= 1.0 and result["clearance_spread"] >= 0.0
    from matplotlib.image import imread

    image = imread(figure)
    assert image.ndim == 3 and image.shape[1] > image.shape[0]  # three panels side by side
    again = head_on_diversity(crowd, samples=3, seed=0)
    assert again["per_z"] == result["per_z"]  # the seed fixes the speeds and the sampled actions
    assert set(head_on_diversity(crowd, z_values=[1], samples=2, seed=0)["per_z"]) == {1}
    with pytest.raises(ValueError, match="not codes"):
        head_on_diversity(crowd, z_values=[5])
    with pytest.raises(ValueError, match="samples"):
        head_on_diversity(crowd, samples=0)
    with pytest.raises(ValueError, match="half_distance"):
        head_on_diversity(crowd, half_distance=3.0)


# ----------------------------------------------------------------------------- head-on per condition
_OLD_KEYS = ("right", "left", "none", "right_fraction", "winding_mean", "min_separation_mean", "min_separation_min",
             "success", "collision")


def test_code_path_reproduces_the_shipped_card():
    """The numbers of the card's head-on evaluation (made before conditions existed), per z, at its seed."""
    name = "proposed_3c/open_room"
    card = json.loads((ROOT / "torchrl_crowd" / "zoo" / f"{name}.json").read_text())["evaluation"]["head_on"]
    result = head_on_diversity(LearnedCrowd.load(name, seed=0), samples=card["samples"], seed=card["seed"])
    assert result["kind"] == "code" and list(result["per_condition"]) == ["z=0", "z=1", "z=2"]
    assert set(result["per_z"]) == {0, 1, 2}
    for z, row in result["per_z"].items():
        reference = card["per_z"][str(z)]
        assert {k: row[k] for k in _OLD_KEYS} == pytest.approx({k: reference[k] for k in _OLD_KEYS}, abs=1e-6), z
        assert row is result["per_condition"][f"z={z}"] and row["condition"] == {"latent": z}
        assert 0.0 < row["speed_median"] < 2.0 and 0.0 < row["speed_ratio_median"] <= 1.0 + 1e-4
    assert result["side_spread"] == pytest.approx(card["side_spread"])
    assert result["clearance_spread"] == pytest.approx(card["clearance_spread"])


def test_code_conditions_equal_the_z_path(crowd):
    by_z = head_on_diversity(crowd, samples=3, seed=4)
    as_conditions = head_on_diversity(crowd, samples=3, seed=4, conditions=[{"latent": z} for z in range(3)])
    assert as_conditions["per_condition"] == by_z["per_condition"] and as_conditions["per_z"] == by_z["per_z"]
    assert head_on_diversity(crowd, [0, 1, 2], samples=3, seed=4)["per_z"] == by_z["per_z"]
    labelled = head_on_diversity(crowd, samples=2, seed=0, conditions=[{"latent": 1, "label": "one"},
                                                                         {"latent": [0, 2]}, {}])
    assert list(labelled["per_condition"]) == ["one", "z=[0, 2]", "none"] and "per_z" not in labelled


def test_conditions_of_a_ccp_crowd_give_one_row_each(conditioned):
    crowd = conditioned["ccp"]
    assert default_conditions(crowd) == [{"reward_weights": w} for w in ([1.0, 0.2], [0.2, 1.0], [1.0, 1.0], [0.5, 0.5])]
    result = head_on_diversity(crowd, samples=3, seed=0)
    assert result["kind"] == "ccp" and "per_z" not in result
    assert list(result["per_condition"]) == ["w_g=1, w_ca=0.2", "w_g=0.2, w_ca=1", "w_g=1, w_ca=1", "w_g=0.5, w_ca=0.5"]
    for row in result["per_condition"].values():
        assert row["right"] + row["left"] + row["none"] == 3
        assert row["right_fraction"] + row["left_fraction"] + row["none_fraction"] == pytest.approx(1.0)
        assert row["min_separation_min"] <= row["min_separation_mean"] and 0.0 <= row["collision"] <= 1.0
        assert row["speed_median"] >= 0.0 and 0.0 <= row["speed_ratio_median"] <= 1.0 + 1e-4
    for key, value in (("side_spread", "right_fraction"), ("clearance_spread", "min_separation_mean"),
                       ("speed_spread", "speed_ratio_median")):
        values = [row[value] for row in result["per_condition"].values()]
        assert result[key] == pytest.approx(max(values) - min(values)), key
    again = head_on_diversity(crowd, samples=3, seed=0)
    assert again["per_condition"] == result["per_condition"]  # seeded
    two = head_on_diversity(crowd, samples=3, seed=0, conditions=[{"reward_weights": [1.0, 0.2], "label": "goal"},
                                                                   {"reward_weights": [[0.2, 1.0], [1.0, 0.2]]}],
                            trajectories=True)
    assert list(two["per_condition"]) == ["goal", "reward_weights=[[0.2, 1], [1, 0.2]]"]
    assert two["per_condition"]["goal"]["condition"] == {"reward_weights": [1.0, 0.2]}
    # the same weights in a batch of other conditions: the same crossings (per-env conditions, one batch)
    assert two["per_condition"]["goal"]["right"] == result["per_condition"]["w_g=1, w_ca=0.2"]["right"]
    paths = two["trajectories"]["goal"]
    assert paths["position"].shape[:3] == (3, paths["walking"].shape[1], 2) and paths["goal"].shape == (3, 2, 2)


def test_speed_conditions_of_a_p_rl_crowd(conditioned):
    crowd = conditioned["p_rl"]
    grid = default_conditions(crowd)  # v_max in [0.5, 1.5], rho in [0.7, 1.0] (recipes/crowd/p_rl.yaml)
    assert grid == [{"speed": [0.7, 1.0]}, {"speed": [0.85, 1.0]}, {"speed": [1.0, 1.0]}]
    result = head_on_diversity(crowd, samples=3, seed=0)
    assert result["kind"] == "p_rl" and list(result["per_condition"]) == [
        "v_pref=0.7, v_max=1", "v_pref=0.85, v_max=1", "v_pref=1, v_max=1"]
    for row, (v_pref, _) in zip(result["per_condition"].values(), (c["speed"] for c in grid)):
        assert row["preferred_speed_mean"] == pytest.approx(v_pref)  # speed / v_pref is relative to the condition
        assert row["speed_median"] <= 1.0 + 1e-4  # v_max, the env's speed limit in these crossings
    slow = head_on_diversity(crowd, samples=3, seed=0, conditions=[{"speed": [0.45, 0.6]}])
    assert slow["per_condition"]["v_pref=0.45, v_max=0.6"]["speed_median"] <= 0.6 + 1e-4


@pytest.mark.parametrize("conditions, match", [
    ([{"reward_weights": [1.0, 2.0]}], r"condition #0 \{'reward_weights': \[1.0, 2.0\]\}: .*w_ca = 2 is out of range"),
    ([{"reward_weights": [1.0, 0.2]}, {"speed": [1.0, 1.0]}], r"condition #1 .*'speed' is not an input of this crowd"),
    ([{"latent": 0}], r"'latent' is not an input of this crowd; it reads \['reward_weights'\]"),
    ([{"reward_weights": [1.0]}], r"condition #0 .*expected 2 values"),
    ([{"reward_weights": [1.0, 0.5]}, {"reward_weights": [1.0, 0.5]}], "label 'w_g=1, w_ca=0.5' is used twice"),
    (["w_g=1"], "not a dict"),
    ([], "at least one"),
])
def test_bad_conditions_raise_naming_them(conditioned, conditions, match):
    with pytest.raises(ValueError, match=match):
        head_on_diversity(conditioned["ccp"], samples=1, conditions=conditions)


def test_bad_code_conditions_raise(crowd):
    with pytest.raises(ValueError, match=r"condition #1 \{'latent': 3\}: 'latent' must be a code in \[0, 2\]"):
        head_on_diversity(crowd, samples=1, conditions=[{"latent": 0}, {"latent": 3}])
    with pytest.raises(ValueError, match="not both"):
        head_on_diversity(crowd, [0], samples=1, conditions=[{"latent": 0}])
    with pytest.raises(ValueError, match="no latent codes"):
        head_on_diversity(ConstantVelocity(), z_values=[0])


def test_fig4_writes_a_png(crowd, conditioned, tmp_path):
    from matplotlib.image import imread

    path = fig4({"proposed (tiny)": (crowd, None),
                 "CCP (tiny)": (conditioned["ccp"], [{"reward_weights": [1.0, 0.2]}, {"reward_weights": [0.2, 1.0]}]),
                 "constant velocity": (ConstantVelocity(), None)}, tmp_path / "fig4.png", samples=2, drawn=1)
    assert path == tmp_path / "fig4.png"
    image = imread(path)
    assert image.ndim == 3 and image.shape[0] > 1000 and image.shape[1] > 1000  # 3 rows x 3 columns
    with pytest.raises(ValueError, match="pair"):
        fig4({"bad": crowd}, tmp_path / "bad.png")
