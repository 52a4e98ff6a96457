"""Interaction-episode extraction on hand-made walks (known answers) and on zara01; what each rule rejects,
switching rules off, and the options as eval-recipe keys."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

import yaml

from torchrl_crowd.cli import main as cli_main
from torchrl_crowd.data import (
    REJECTION_RULES,
    InteractionEpisodes,
    Trajectories,
    extract_interactions,
    load_trajectories,
    validate_interaction_options,
)
from torchrl_crowd.eval.runner import load_eval_recipe
from torchrl_crowd.recipes import RecipeError

DATA = Path(__file__).parent / "data"
DT = 0.4


def _recording(tracks: dict[int, np.ndarray], n_frames: int) -> Trajectories:
    """``tracks``: person id -> ``[n_frames, 2]`` positions (NaN rows = absent)."""
    ids = sorted(tracks)
    positions = torch.tensor(np.stack([tracks[i] for i in ids], axis=1), dtype=torch.float32)
    present = ~torch.isnan(positions).any(-1)
    times = torch.arange(n_frames, dtype=torch.float64) * DT
    return Trajectories(positions, present, times, torch.tensor(ids), DT, "hand_made.txt")


def _line(start, velocity, n_frames):
    return np.asarray(start, float) + np.outer(np.arange(n_frames) * DT, np.asarray(velocity, float))


N = 16


def _head_on(**extra_tracks) -> Trajectories:
    # two people 0.4 m apart laterally, walking at 1 m/s towards each other along x
    tracks = {1: _line((-3.0, 0.2), (1.0, 0.0), N), 2: _line((3.0, -0.2), (-1.0, 0.0), N)}
    tracks.update({int(k): v for k, v in extra_tracks.items()})
    return _recording(tracks, N)


def test_head_on_pass_gives_one_episode_with_window_entry_and_exit():
    episodes = extract_interactions(_head_on())
    assert len(episodes) == 1
    assert episodes.active[0].tolist() == [True, True, False]
    # window centred on the crossing, side 3.5 m: inside while |x| <= 1.75, i.e. frames 4..11
    assert episodes.starts[0, :2].flatten().tolist() == pytest.approx([-1.4, 0.2, 1.4, -0.2], abs=1e-5)
    assert episodes.goals[0, :2].flatten().tolist() == pytest.approx([1.4, 0.2, -1.4, -0.2], abs=1e-5)
    assert episodes.arrival_steps[0].tolist() == [7, 7, 0]
    assert episodes.headings[0, :2].tolist() == pytest.approx([0.0, math.pi], abs=1e-5)
    assert episodes.v_pref[0, :2].tolist() == pytest.approx([1.0, 1.0], abs=1e-4)
    assert episodes.radii[0].tolist() == pytest.approx([0.3, 0.3, 0.3])
    assert episodes.valid[0, :, 0].tolist() == [True] * 8 + [False] * (episodes.num_steps - 8)
    assert not episodes.valid[0, :, 2].any()
    assert episodes.start_times[0].item() == pytest.approx(4 * DT)
    assert episodes.scenes == ["hand_made"]
    assert episodes.person_ids[0].tolist() == [1, 2, -1]


def test_people_far_away_do_not_matter_but_a_close_newcomer_rejects():
    far = _line((10.0, 10.0), (0.0, 1.0), N)
    assert len(extract_interactions(_head_on(**{"3": far}))) == 1
    # enters the window late (not there at the start) and comes close: the replay could not include them
    newcomer = np.full((N, 2), np.nan)
    newcomer[8:] = _line((0.0, -1.6), (0.0, 0.5), N - 8)
    assert len(extract_interactions(_head_on(**{"3": newcomer}))) == 0


def test_third_person_inside_from_the_start_joins_the_episode():
    third = _line((-1.0, -1.5), (0.25, 0.6), N)  # walks up through the crossing
    episodes = extract_interactions(_head_on(**{"3": third}), min_travel=0.5, min_duration=1.0)
    assert len(episodes) == 1
    assert int(episodes.active.sum()) == 3
    assert extract_interactions(_head_on(**{"3": third}), max_agents=2, min_travel=0.5).starts.shape[0] == 0


def test_groups_and_static_people_are_excluded():
    together = _recording({1: _line((-3.0, 0.3), (1.0, 0.0), N), 2: _line((-3.0, -0.3), (1.0, 0.0), N)}, N)
    assert len(extract_interactions(together, min_duration=1.0)) == 0
    # the group thresholds are what decide
    assert len(extract_interactions(together, min_duration=1.0, group_distance=0.1)) == 1
    standing = _recording({1: _line((-3.0, 0.2), (1.0, 0.0), N), 2: np.tile([[0.0, -0.3]], (N, 1))}, N)
    assert len(extract_interactions(standing, min_travel=0.0)) == 0


def test_zara01_episodes_are_consistent():
    episodes = extract_interactions(load_trajectories(DATA / "crowds_zara01.txt"))
    assert len(episodes) >= 3
    counts = episodes.active.sum(-1)
    assert bool(((counts >= 2) & (counts <= 3)).all())
    half = episodes.window_size / 2
    real = episodes.positions[episodes.valid]
    assert bool((real.abs() <= half + 1e-5).all())  # every evaluated point lies in the window
    steps = torch.arange(episodes.num_steps).view(1, -1, 1)
    expected_valid = episodes.active.unsqueeze(1) & (steps <= episodes.arrival_steps.unsqueeze(1))
    assert torch.equal(episodes.valid, expected_valid)
    at_arrival = episodes.positions.gather(1, episodes.arrival_steps.view(len(episodes), 1, -1, 1).expand(-1, 1, -1, 2)).squeeze(1)
    assert torch.equal(at_arrival[episodes.active], episodes.goals[episodes.active])
    assert torch.equal(episodes.positions[:, 0][episodes.active], episodes.starts[episodes.active])
    assert 0.8 < float(episodes.v_pref[episodes.active].mean()) < 2.0


def test_select_and_concatenate_repad():
    one = extract_interactions(_head_on())
    zara = extract_interactions(load_trajectories(DATA / "crowds_zara01.txt"), max_agents=2)
    both = InteractionEpisodes.concatenate([zara, one])
    assert len(both) == len(zara) + 1
    assert both.num_agents == 3 and both.num_steps == max(zara.num_steps, one.num_steps)
    assert torch.equal(both.select([len(zara)]).starts, one.starts)
    assert both.scenes[-1] == "hand_made"
    assert len(extract_interactions(load_trajectories(DATA / "crowds_zara01.txt"), max_episodes=1)) == 1


@pytest.mark.parametrize("kwargs, match", [
    (dict(window_size=0.0), "window_size"),
    (dict(dt=-0.4), "dt"),
    (dict(min_agents=1), "min_agents"),
    (dict(min_agents=3, max_agents=2), "min_agents"),
    (dict(v_pref_quantile=1.5), "v_pref_quantile"),
    (dict(static_speed=float("nan")), "static_speed"),
    (dict(scene_names=["a", "b"]), "scene_names"),
])
def test_bad_parameters_fail_clearly(kwargs, match):
    with pytest.raises(ValueError, match=match):
        extract_interactions(_head_on(), **kwargs)


# ---------------------------------------------------------------------------------------------
# the extraction explains itself; every rule can be switched off

def _head_on_and_a_group() -> Trajectories:
    """A head-on pass (an episode) and, 20 m away, two people walking side by side (a group)."""
    return _head_on(**{"3": _line((-3.0, 20.3), (1.0, 0.0), N), "4": _line((-3.0, 19.7), (1.0, 0.0), N)})


def test_verbose_reports_what_each_rule_rejected(capsys):
    episodes, report = extract_interactions(_head_on_and_a_group(), min_duration=1.0, verbose=True, return_report=True)
    assert len(episodes) == 1
    assert report.pairs == [6] and report.seeds == [2] and report.episodes == [1]
    assert report.totals() == {"interaction_distance": 4, "walking_together": 1}
    printed = capsys.readouterr().out.splitlines()
    assert printed == [
        "extract_interactions: hand_made (hand_made.txt): 1 episode from 2 seed pairs (of 6 pairs seen together); "
        "rejected: walking_together 1",
        "extract_interactions: 1 episode (1 with 2 people)",
    ]
    assert extract_interactions(_head_on_and_a_group(), min_duration=1.0, return_report=False).starts.shape[0] == 1
    assert capsys.readouterr().out == ""  # quiet unless asked


def test_every_seed_is_counted_once_on_zara01():
    episodes, report = extract_interactions(load_trajectories(DATA / "crowds_zara01.txt"), return_report=True)
    [rejected] = report.rejected
    assert report.pairs[0] == report.seeds[0] + rejected["interaction_distance"]
    assert report.seeds[0] == len(episodes) + sum(count for rule, count in rejected.items() if rule != "interaction_distance")
    assert set(rejected) == set(REJECTION_RULES)
    # dense zara01: most seeds have more than three people close by
    assert max(report.totals().items(), key=lambda item: item[1] if item[0] != "interaction_distance" else -1)[0] == "crowded"


@pytest.mark.parametrize("off", [0, 0.0, None])
def test_every_rule_can_be_switched_off(off):
    together = _recording({1: _line((-3.0, 0.3), (1.0, 0.0), N), 2: _line((-3.0, -0.3), (1.0, 0.0), N)}, N)
    assert len(extract_interactions(together, min_duration=1.0)) == 0
    assert len(extract_interactions(together, min_duration=1.0, group_distance=off)) == 1
    assert len(extract_interactions(together, min_duration=1.0, group_velocity_difference=off)) == 1
    standing = _recording({1: _line((-3.0, 0.2), (1.0, 0.0), N), 2: np.tile([[0.0, -0.3]], (N, 1))}, N)
    assert len(extract_interactions(standing, min_travel=off)) == 0  # still static
    assert len(extract_interactions(standing, min_travel=off, static_speed=off)) == 1
    assert len(extract_interactions(_head_on(), min_duration=100.0)) == 0
    assert len(extract_interactions(_head_on(), min_duration=off)) == 1
    assert len(extract_interactions(_head_on(), min_travel=100.0)) == 0
    assert len(extract_interactions(_head_on(), min_travel=off)) == 1
    newcomer = np.full((N, 2), np.nan)
    newcomer[8:] = _line((0.0, -1.6), (0.0, 0.5), N - 8)
    assert len(extract_interactions(_head_on(**{"3": newcomer}))) == 0
    episodes = extract_interactions(_head_on(**{"3": newcomer}), ignore_distance=off)
    assert len(episodes) == 1 and episodes.person_ids[0].tolist() == [1, 2, -1]  # the seed pair only


def test_interaction_distance_none_makes_every_pair_a_seed():
    apart = _recording({1: _line((-3.0, 1.5), (1.0, 0.0), N), 2: _line((3.0, -1.5), (-1.0, 0.0), N)}, N)  # 3 m apart
    assert len(extract_interactions(apart)) == 0
    episodes, report = extract_interactions(apart, interaction_distance=None, return_report=True)
    assert len(episodes) == 1 and report.seeds == [1]
    with pytest.raises(ValueError, match=r"interaction_distance must be > 0 m \(null: every pair"):
        extract_interactions(apart, interaction_distance=0)


def test_no_episode_explains_the_rule_and_the_option_to_relax():
    _, report = extract_interactions(_head_on_and_a_group(), min_travel=100.0, return_report=True)
    text = report.explain("interactions.")
    # the group is inside for 1.6 s (< min_duration), the pass travels 2.8 m (< min_travel): a tie, in rule order
    assert text.startswith("of 2 seed pairs (closer than 2.0 m), 1 was rejected by 'min_duration' (a participant is "
                           "inside for less than min_duration (or a single frame)): lower interactions.min_duration "
                           "(now 2.0 s); 0 or null switches the rule off")
    assert "the last rule to reject any, after they passed the others, is 'min_travel'" in text
    assert "interactions.min_travel (now 100.0 m); 0 or null switches the rule off" in text
    assert "All rejections: min_duration 1, min_travel 1." in text
    assert "interactions.verbose=true" in text
    _, report = extract_interactions(_head_on(), interaction_distance=0.1, return_report=True)
    assert report.explain("interactions.") == (
        "no pair of the 1 seen together comes closer than interactions.interaction_distance=0.1 m; raise "
        "interactions.interaction_distance (now 0.1 m); null makes every pair seen together a seed")


def test_zero_episodes_through_the_eval_recipe_say_which_rule(tmp_path, capsys):
    recipe = {"data": {"root": str(DATA), "scenes": {"zara1": ["crowds_zara01.txt"]}},
              "interactions": {"min_travel": 100.0},
              "models": {"rule_based": ["constant_velocity"], "learned": [], "learned_glob": None}}
    path = tmp_path / "recipe.yaml"
    path.write_text(yaml.safe_dump(recipe))
    assert cli_main(["eval", str(path), "--out", str(tmp_path / "out")]) == 2
    error = capsys.readouterr().err
    assert "no interaction episode in data.scenes" in error and "rejected by 'crowded'" in error
    assert "is 'min_travel'" in error and "lower interactions.min_travel (now 100.0 m)" in error


def test_summary_counts_episodes_by_their_real_sizes():
    third = _line((-1.0, -1.5), (0.25, 0.6), N)
    fourth = _line((1.0, 1.5), (-0.25, -0.6), N)
    four = extract_interactions(_head_on(**{"3": third, "4": fourth}), max_agents=4, min_travel=0.5, min_duration=1.0)
    assert four.active.sum(-1).tolist() == [4]
    assert four.summary() == "1 episode (1 with 4 people)"
    two = extract_interactions(_head_on())
    both = InteractionEpisodes.concatenate([two, four, two])
    assert both.summary() == "3 episodes (2 with 2 people, 1 with 4)"
    assert extract_interactions(_head_on(), min_travel=100.0).summary() == "0 episodes"


@pytest.mark.parametrize("options, match", [
    (dict(group_distance=True), r"extract_interactions: group_distance must be a finite number, got True"),
    (dict(min_agents=2.0), r"min_agents must be an int"),
    (dict(max_episodes=1.5), r"max_episodes must be an int"),
    (dict(static_speed=-0.1), r"static_speed must be >= 0 m/s \(0 or null: the rule is off\)"),
    (dict(radius=0), r"radius must be > 0 m"),
    (dict(verbose="yes"), r"verbose must be true or false"),
    (dict(window=3.5), r"window: unknown option"),
])
def test_options_are_checked_with_their_names(options, match):
    with pytest.raises(ValueError, match=match):
        validate_interaction_options(options)
    with pytest.raises(RecipeError, match=match.replace("extract_interactions: ", "").replace(r"^", "")):
        validate_interaction_options(options, key_prefix="interactions.", error=RecipeError)


def test_eval_recipe_interaction_keys_are_checked_up_front(tmp_path):
    path = tmp_path / "recipe.yaml"
    path.write_text(yaml.safe_dump({"data": {"root": str(DATA), "scenes": {"zara1": ["crowds_zara01.txt"]}}}))
    recipe, _ = load_eval_recipe(path, ["interactions.group_distance=null", "interactions.verbose=true",
                                        "interactions.ignore_distance=0"])
    assert recipe["interactions"]["group_distance"] is None and recipe["interactions"]["verbose"] is True
    for override, match in [("interactions.group_distance=-1", r"interactions\.group_distance must be >= 0"),
                            ("interactions.min_agents=2.5", r"interactions\.min_agents must be an int"),
                            ("interactions.verbose=maybe", r"interactions\.verbose must be true or false"),
                            ("interactions.dt=0", r"interactions\.dt must be > 0 s")]:
        with pytest.raises(RecipeError, match=match):
            load_eval_recipe(path, [override])
