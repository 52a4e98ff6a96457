"""The k-sample replay: real starts and goals, truncation at the real arrival, stateful models."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from torchrl_crowd.crowds import ConstantVelocity, CrowdModel
from torchrl_crowd.data import InteractionEpisodes, extract_interactions, load_trajectories
from torchrl_crowd.eval import replay_episodes
from torchrl_crowd.eval.replay import model_needs_scans

DATA = Path(__file__).parent / "data"


def _episodes(starts, goals, arrival_steps, v_pref=1.0, dt=0.4) -> InteractionEpisodes:
    """Hand-made episodes whose 'real' walk is a straight line at constant speed to the goal."""
    starts, goals = torch.tensor(starts), torch.tensor(goals)
    arrival = torch.tensor(arrival_steps)
    n_episodes, n_agents = arrival.shape
    active = arrival > 0
    n_steps = int(arrival.max()) + 1
    t = torch.arange(n_steps).view(1, -1, 1)
    fraction = (t / arrival.clamp(min=1).unsqueeze(1)).clamp(max=1.0).unsqueeze(-1)
    positions = starts.unsqueeze(1) + fraction * (goals - starts).unsqueeze(1)
    delta = goals - starts
    return InteractionEpisodes(
        starts=starts, goals=goals, headings=torch.atan2(delta[..., 1], delta[..., 0]),
        v_pref=torch.full((n_episodes, n_agents), v_pref), radii=torch.full((n_episodes, n_agents), 0.3),
        active=active, positions=positions, valid=active.unsqueeze(1) & (t <= arrival.unsqueeze(1)),
        arrival_steps=torch.where(active, arrival, torch.zeros_like(arrival)), dt=dt, window_size=3.5,
        window_centers=torch.zeros(n_episodes, 2), start_times=torch.zeros(n_episodes, dtype=torch.float64),
        person_ids=torch.where(active, torch.arange(n_agents).expand(n_episodes, -1), -1), scenes=["test"] * n_episodes)


class Spy(ConstantVelocity):
    """Constant velocity that remembers what it saw: the env's goals and how often it was called."""

    def __init__(self):
        super().__init__()
        self.calls = 0
        self.first_goals = None

    def forward(self, tensordict):
        if self.first_goals is None:
            self.first_goals = tensordict.get(("world", "goal")).clone()
        self.calls += 1
        return super().forward(tensordict)


def test_replay_starts_from_the_real_starts_and_gets_the_real_goals():
    episodes = extract_interactions(load_trajectories(DATA / "crowds_zara01.txt"))
    spy = Spy()
    result = replay_episodes(episodes, spy, samples=3)
    active = episodes.active
    assert result.positions.shape == (len(episodes), 3, episodes.num_steps, episodes.num_agents, 2)
    for sample in range(3):
        assert torch.equal(result.positions[:, sample, 0][active], episodes.starts[active])
        assert torch.equal(spy.first_goals.view(len(episodes), 3, -1, 2)[:, sample][active], episodes.goals[active])
    # the run ends when the last real person arrives: max arrival (data steps) x 4 sim steps of 0.1 s
    assert result.sim_steps == int(episodes.episode_steps.max()) * 4
    assert spy.calls == result.sim_steps
    assert torch.equal(result.valid, episodes.valid)
    assert not model_needs_scans(spy)


def test_constant_velocity_replays_straight_real_walks_exactly():
    # two people far apart walking straight at v_pref: the constant-velocity crowd reproduces them
    episodes = _episodes([[[-1.5, -1.0], [1.5, 1.0]]], [[[1.5, -1.0], [-1.5, 1.0]]], [[5, 5]], v_pref=1.5)
    result = replay_episodes(episodes, ConstantVelocity(), samples=2)
    valid = episodes.valid[0]
    assert torch.allclose(result.positions[0, :, valid], episodes.positions[0, valid].expand(2, -1, -1), atol=1e-4)
    assert result.reached_goal.all()


def test_events_after_the_real_arrival_are_not_counted():
    # head-on on one line, meeting after ~1.2 s; episode 0 lasts 2.8 s (collision counted), episode 1 only
    # 0.8 s but runs as long as episode 0 in the same batch (its collision must not count)
    starts = [[[-1.5, 0.0], [1.5, 0.0]]] * 2
    goals = [[[1.5, 0.0], [-1.5, 0.0]]] * 2
    episodes = _episodes(starts, goals, [[7, 7], [2, 2]], v_pref=1.0)
    result = replay_episodes(episodes, ConstantVelocity(), samples=2)
    assert result.sim_steps == 28
    assert result.collisions.tolist() == [[1, 1], [0, 0]]
    assert result.collided[0].all() and not result.collided[1].any()


def test_a_pass_through_between_two_simulation_steps_counts_as_a_collision():
    # head-on at 2 m/s each with 0.4 s steps: the discs (r = 0.3) are 0.8 m apart before and after the
    # step in which they cross, so only the env's closest-approach test sees the contact
    episodes = _episodes([[[-1.2, 0.0], [1.2, 0.0]]], [[[2.8, 0.0], [-2.8, 0.0]]], [[5, 5]], v_pref=2.0)
    result = replay_episodes(episodes, ConstantVelocity(), samples=1, sim_dt=0.4)
    assert result.collisions.tolist() == [[1]]
    assert result.collided[0].all()


def test_padding_slots_stay_inactive():
    episodes = _episodes([[[-1.5, -1.0], [1.5, 1.0], [0.0, 0.0]]], [[[1.5, -1.0], [-1.5, 1.0], [0.0, 0.0]]],
                         [[5, 5, 0]], v_pref=1.5)
    result = replay_episodes(episodes, ConstantVelocity(), samples=1)
    assert torch.equal(result.positions[0, 0, :, 2], torch.zeros(episodes.num_steps, 2))
    assert not result.collided[0, 0, 2] and not result.reached_goal[0, 0, 2]


class CountingLatent(CrowdModel):
    """A stateful model: a per-run code set at reset and a step counter carried between steps."""

    state_keys = (("humans", "code"), ("humans", "steps"))

    def __init__(self):
        super().__init__()
        self.reset_masks = []
        self.seen_steps = []

    def reset(self, tensordict, reset_mask):
        self.reset_masks.append(reset_mask.clone())
        batch, n_humans = tensordict.batch_size[0], tensordict.get(("world", "position")).shape[1]
        tensordict.set(("humans", "code"), torch.randint(0, 3, (batch, n_humans)))
        tensordict.set(("humans", "steps"), torch.zeros(batch, n_humans, dtype=torch.long))
        return tensordict

    def desired_velocity(self, world, n_humans):
        return torch.zeros(world.batch_size[0], n_humans, 2)

    def forward(self, tensordict):
        steps = tensordict.get(("humans", "steps"))
        self.seen_steps.append(int(steps.max()))
        tensordict = super().forward(tensordict)
        tensordict.set(("humans", "steps"), steps + 1)
        return tensordict


def test_stateful_models_are_reset_once_and_keep_their_state():
    episodes = _episodes([[[-1.5, -1.0], [1.5, 1.0]]] * 2, [[[1.5, -1.0], [-1.5, 1.0]]] * 2, [[2, 2], [2, 1]])
    model = CountingLatent()
    replay_episodes(episodes, model, samples=3, seed=1)
    assert len(model.reset_masks) == 1 and model.reset_masks[0].shape == (6,) and model.reset_masks[0].all()
    assert model.seen_steps == list(range(8))  # the counter survived every env step


def test_bad_replay_arguments():
    episodes = _episodes([[[-1.5, -1.0], [1.5, 1.0]]], [[[1.5, -1.0], [-1.5, 1.0]]], [[5, 5]])
    with pytest.raises(ValueError, match="samples"):
        replay_episodes(episodes, ConstantVelocity(), samples=0)
    with pytest.raises(ValueError, match="integer multiple"):
        replay_episodes(episodes, ConstantVelocity(), sim_dt=0.3)
    with pytest.raises(ValueError, match="no episodes"):
        replay_episodes(episodes.select([]), ConstantVelocity())
    with pytest.raises(ValueError, match="fixed by the replay"):
        replay_episodes(episodes, ConstantVelocity(), env_kwargs={"dt": 0.2})


def test_learned_crowd_replays_with_scans_and_its_own_state():
    from torchrl_crowd.crowds import LearnedCrowd
    from torchrl_crowd.recipes import build_networks, load_recipe

    recipe = load_recipe(Path(__file__).resolve().parents[1] / "recipes" / "crowd" / "smoke.yaml")
    model = LearnedCrowd(build_networks(recipe), recipe.to_dict(), seed=0)  # untrained weights: only the wiring counts
    assert model_needs_scans(model)
    episodes = extract_interactions(load_trajectories(DATA / "crowds_zara01.txt"), max_episodes=2)
    result = replay_episodes(episodes, model, samples=2, seed=0)
    active = episodes.active
    assert torch.equal(result.positions[:, 0, 0][active], episodes.starts[active])
    assert torch.isfinite(result.positions).all()
    # z and the actions are sampled per run: the two samples of an episode differ
    assert not torch.equal(result.positions[:, 0], result.positions[:, 1])


@pytest.mark.parametrize("sample", [True, False])
def test_fast_replay_of_a_learned_crowd_equals_the_reference_loop(sample):
    """The fast loop (runs stop at their last real arrival, only walking humans are ray cast and fed to
    the networks) and the reference loop (every run to the longest episode, every row) agree on
    everything that is evaluated, with the same seed: the noise of the sampled actions is drawn for
    all rows either way."""
    from torchrl_crowd.crowds import LearnedCrowd
    from torchrl_crowd.eval.metrics import ade_fde_k

    # ETH excerpt: a 3-person episode of 10 steps and a 2-person one (one padding slot) of 5
    episodes = extract_interactions(load_trajectories(DATA / "biwi_eth_excerpt.txt"))
    assert len(episodes) == 2 and episodes.episode_steps.tolist() == [10, 5]
    results = {}
    for fast in (True, False):
        model = LearnedCrowd.load("proposed_3c/open_room", sample=sample, skip_finished=fast)
        results[fast] = replay_episodes(episodes, model, samples=6, seed=3, fast=fast, num_threads=1)
    fast, reference = results[True], results[False]
    evaluated = episodes.valid.unsqueeze(1).expand(-1, 6, -1, -1)  # [E, K, T, A]
    torch.testing.assert_close(fast.positions[evaluated], reference.positions[evaluated], rtol=0, atol=1e-5)
    (fast_ade, fast_fde), (ref_ade, ref_fde) = (ade_fde_k(r.positions, episodes.positions, episodes.valid)
                                                for r in (fast, reference))
    torch.testing.assert_close(fast_ade, ref_ade, rtol=0, atol=1e-5, equal_nan=True)  # NaN: the padding slot
    torch.testing.assert_close(fast_fde, ref_fde, rtol=0, atol=1e-5, equal_nan=True)
    assert torch.equal(fast.collisions, reference.collisions)
    assert torch.equal(fast.collided, reference.collided) and torch.equal(fast.reached_goal, reference.reached_goal)
    # the short episode's runs stopped at its last real arrival (5 data steps): they stand still after it
    short = fast.positions[1]
    assert torch.equal(short[:, 5:], short[:, 5:6].expand_as(short[:, 5:]))
    assert not torch.equal(reference.positions[1, :, 5:], reference.positions[1, :, 5:6].expand(-1, 6, -1, -1))


def test_num_threads_applies_to_the_loop_only():
    episodes = _episodes([[[-1.5, -1.0], [1.5, 1.0]]], [[[1.5, -1.0], [-1.5, 1.0]]], [[3, 3]])
    seen = []

    class ThreadSpy(ConstantVelocity):
        def forward(self, tensordict):
            seen.append(torch.get_num_threads())
            return super().forward(tensordict)

    before = torch.get_num_threads()
    replay_episodes(episodes, ThreadSpy(), samples=1, num_threads=1)
    assert set(seen) == {1} and torch.get_num_threads() == before
