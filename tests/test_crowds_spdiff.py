"""SPDiff: the denoiser's SE(2) equivariance, its samplers, a training step, the crowd in CrowdEnv and
through CrowdDriver, the shipped zoo model."""
from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torchrl.envs import TransformedEnv

from torchrl_crowd.crowds import SPDiff
from torchrl_crowd.crowds.spdiff import (
    COMMAND_KEY,
    HISTORY_KEY,
    NoiseSchedule,
    SPDiffConfig,
    SPDiffDenoiser,
    neighbour_context,
)
from torchrl_crowd.crowds.spdiff_train import SpdiffRecipeError, build_samples, diffusion_loss, load_spdiff_recipe
from torchrl_crowd.data.trajectories import Trajectories
from torchrl_crowd.envs import CrowdEnv
from torchrl_crowd.transforms import CrowdDriver

pytestmark = pytest.mark.usefixtures("one_thread")


def _denoiser(seed: int = 0) -> SPDiffDenoiser:
    torch.manual_seed(seed)
    denoiser = SPDiffDenoiser(SPDiffConfig(hidden=16, acceleration_scale=0.3))
    # the force weights start at zero; random ones make the interaction term count in the property
    torch.nn.init.normal_(denoiser.force_weights.weight, std=0.5)
    return denoiser.eval()


def _scene(generator: torch.Generator, n: int = 5, m: int = 6):
    rand = lambda *shape: torch.randn(*shape, generator=generator)  # noqa: E731
    mask = torch.rand(n, m, generator=generator) < 0.7
    return {
        "noisy_acceleration": rand(n, 2), "step": torch.randint(1, 51, (n,), generator=generator),
        "position": rand(n, 2) * 3, "goal": rand(n, 2) * 3, "v_pref": torch.rand(n, generator=generator) + 0.5,
        "history": rand(n, 4, 2), "neighbour_position": rand(n, m, 2) * 3, "neighbour_velocity": rand(n, m, 2),
        "neighbour_mask": mask,
    }


def _moved(scene: dict, angle: float, shift: torch.Tensor) -> dict:
    rotation = torch.tensor([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    rotate = lambda v: v @ rotation.T  # noqa: E731
    out = dict(scene)
    for key in ("noisy_acceleration", "history", "neighbour_velocity"):
        out[key] = rotate(scene[key])
    for key in ("position", "goal", "neighbour_position"):
        out[key] = rotate(scene[key]) + shift
    return out, rotate


@settings(max_examples=25, deadline=None)
@given(angle=st.floats(-math.pi, math.pi), dx=st.floats(-50, 50), dy=st.floats(-50, 50), seed=st.integers(0, 10_000))
def test_denoiser_is_equivariant_to_rotations_and_translations(angle, dx, dy, seed):
    denoiser = _denoiser()
    scene = _scene(torch.Generator().manual_seed(seed))
    moved, rotate = _moved(scene, angle, torch.tensor([dx, dy]))
    with torch.no_grad():
        out = denoiser(**scene)
        out_moved = denoiser(**moved)
    assert out.abs().max() > 1e-3  # not a trivially zero output
    torch.testing.assert_close(out_moved, rotate(out), atol=2e-4, rtol=1e-4)


def test_denoiser_reads_neighbours_and_ignores_masked_ones():
    denoiser = _denoiser()
    scene = _scene(torch.Generator().manual_seed(1))
    with torch.no_grad():
        base = denoiser(**scene)
        masked_moved = dict(scene, neighbour_position=torch.where(scene["neighbour_mask"].unsqueeze(-1),
                                                                  scene["neighbour_position"], scene["neighbour_position"] + 7.0))
        assert torch.allclose(denoiser(**masked_moved), base, atol=1e-6)
        real_moved = dict(scene, neighbour_position=scene["neighbour_position"] + 0.5)
        assert (denoiser(**real_moved) - base).abs().max() > 1e-3


def test_neighbour_context_keeps_the_nearest_visible_agents():
    position = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [0.0, 3.0], [9.0, 0.0], [0.5, 0.0]]])
    velocity = torch.arange(10.0).view(1, 5, 2)
    available = torch.tensor([[True, True, True, True, False]])  # agent 4 is gone
    radii = torch.tensor([[0.3, 0.2, 0.25, 0.3, 0.3]])
    pos, vel, mask, neighbour_radii = neighbour_context(position, velocity, available, n_query=2, k=3, radius=4.0,
                                                        body_radius=radii)
    assert pos.shape == (1, 2, 3, 2) and mask.shape == (1, 2, 3)
    # agent 0: agent 1 (1 m), agent 2 (3 m); agent 3 is beyond 4 m, agent 4 not available
    assert mask[0, 0].tolist() == [True, True, False]
    torch.testing.assert_close(pos[0, 0, :2], position[0, [1, 2]])
    torch.testing.assert_close(vel[0, 0, :2], velocity[0, [1, 2]])
    assert (pos[0, 0, 2] == 0).all()
    torch.testing.assert_close(neighbour_radii[0, 0], torch.tensor([0.2, 0.25, 0.0]))


class _Oracle(torch.nn.Module):
    """A denoiser that always predicts the true clean value (diffusion units)."""

    def __init__(self, config, target):
        super().__init__()
        self.config, self.target, self.calls = config, target, 0

    def forward(self, noisy, step, *context):
        self.calls += 1
        return self.target.expand_as(noisy)


@pytest.mark.parametrize("sampler, steps, eta", [("ddpm", 50, 0.0), ("ddim", 5, 0.0), ("ddim", 5, 1.0), ("ddim", 1, 0.0)])
def test_samplers_return_the_clean_value_of_an_exact_denoiser(sampler, steps, eta):
    """With a denoiser that always predicts the true x0, every sampler must end on x0, in ``steps`` calls."""
    target = torch.tensor([[0.3, -1.2], [2.0, 0.5]])
    model = SPDiff(_denoiser(), sampler=sampler, sample_steps=steps, eta=eta, seed=0)
    model.denoiser = _Oracle(model.config, target)
    sequence = model.step_sequence()
    assert sequence[0] == 50 and len(sequence) == steps and sequence == sorted(sequence, reverse=True)
    context = (torch.zeros(2, 2), torch.ones(2, 2), torch.ones(2), torch.zeros(2, 4, 2), torch.zeros(2, 6, 2),
               torch.zeros(2, 6, 2), torch.zeros(2, 6, dtype=torch.bool))
    sampled = model.sample_acceleration(*context)
    assert model.denoiser.calls == steps
    # float32 schedule: 1 − ᾱ₁ = β₁ rounds to ~2e-4 relative
    torch.testing.assert_close(sampled, target * model.config.acceleration_scale, atol=1e-5, rtol=1e-3)


def _walkers(n_frames: int = 30) -> Trajectories:
    """Four people crossing on straight lines with a little curvature (0.4 s rows)."""
    t = torch.arange(n_frames, dtype=torch.float32).unsqueeze(-1) * 0.4
    tracks = [torch.cat([-4 + 1.2 * t, 0.1 * torch.sin(t)], -1), torch.cat([4 - 1.0 * t, 0.5 + 0.2 * torch.cos(t)], -1),
              torch.cat([0.3 * torch.sin(t), -4 + 1.1 * t], -1), torch.cat([2 - 0.8 * t, 3 - 0.6 * t], -1)]
    positions = torch.stack(tracks, dim=1)
    present = torch.ones(n_frames, 4, dtype=torch.bool)
    present[:3, 3] = False
    positions[:3, 3] = math.nan
    return Trajectories(positions, present, t.squeeze(-1).double(), torch.arange(4), 0.4, "synthetic")


def test_build_samples_targets_are_finite_differences():
    config = SPDiffConfig(hidden=16)
    samples = build_samples([_walkers()], config, goal_horizon=(3, 5), seed=0)
    # person p has a sample at every frame with a step before and after it: 28 + 28 + 28 + 25
    assert len(samples) == 28 * 3 + 25
    assert torch.isfinite(samples["acceleration"]).all() and torch.isfinite(samples["history"]).all()
    # straight constant-speed walker 0 along x: zero x-acceleration, its velocity is 1.2 m/s in x
    first = (samples["position"][:, 1].abs() < 0.15) & (samples["v_pref"] > 1.19) & (samples["v_pref"] < 1.3)
    assert first.any()
    torch.testing.assert_close(samples["history"][first][..., 0], torch.full_like(samples["history"][first][..., 0], 1.2),
                               atol=1e-4, rtol=0)


def test_one_training_step_lowers_the_loss():
    torch.manual_seed(0)
    samples = build_samples([_walkers()], SPDiffConfig(hidden=16), seed=0)
    config = SPDiffConfig(hidden=16, acceleration_scale=float(samples["acceleration"].std()))
    denoiser = SPDiffDenoiser(config)
    schedule = NoiseSchedule(config.diffusion_steps, config.beta_start, config.beta_end)
    batch = samples.take(torch.arange(32))
    step = torch.randint(1, 51, (32,))
    noise = torch.randn(32, 2)
    optimizer = torch.optim.Adam(denoiser.parameters(), lr=1e-3)
    before = diffusion_loss(denoiser, schedule, batch, step, noise)
    optimizer.zero_grad()
    before.backward()
    optimizer.step()
    after = diffusion_loss(denoiser, schedule, batch, step, noise)
    assert after.item() < before.item()


def test_recipe_refuses_unknown_keys(tmp_path):
    recipe = tmp_path / "spdiff.yaml"
    recipe.write_text("run: {learner: spdiff}\noptim: {batchsize: 3}\n")
    with pytest.raises(SpdiffRecipeError, match="optim.batchsize"):
        load_spdiff_recipe(recipe)
    recipe.write_text("run: {learner: spdiff}\n")
    with pytest.raises(SpdiffRecipeError, match="optim.iterations"):
        load_spdiff_recipe(recipe, ["optim.iterations=0"])


def test_bad_options_are_refused():
    with pytest.raises(ValueError, match="sampler"):
        SPDiff(_denoiser(), sampler="euler")
    with pytest.raises(ValueError, match="sample_steps"):
        SPDiff(_denoiser(), sample_steps=51)
    crowd = SPDiff(_denoiser())
    env = CrowdEnv("square_cross", num_envs=1, n_humans=2, robot=False, scans=False, dt=0.15)
    with pytest.raises(ValueError, match="model_dt"):
        env.rollout(2, policy=crowd)


@pytest.fixture(scope="module")
def shipped():
    return SPDiff.load("spdiff/ucy", seed=0)


def test_shipped_checkpoint_loads_by_name(shipped):
    assert shipped.config.model_dt == pytest.approx(0.4)
    assert all(p.dtype == torch.float32 for p in shipped.denoiser.parameters())
    assert shipped.card["name"] == "spdiff/ucy" and shipped.card["iterations"] > 0
    assert shipped.card["evaluation"]["table1"]["FDE_mean"] > 0
    with pytest.raises(FileNotFoundError, match="spdiff"):
        SPDiff.load("spdiff/nowhere")


def test_runs_in_crowd_env_and_holds_its_command(shipped):
    env = CrowdEnv("square_cross", num_envs=3, n_humans=4, robot=False, scans=False, seed=0)
    rollout = env.rollout(24, policy=shipped, break_when_any_done=False)
    action = rollout["humans", "action"]
    assert action.shape == (3, 24, 4, 2) and torch.isfinite(action).all()
    moved = rollout["next", "world", "position"][:, -1] - rollout["world", "position"][:, 0]
    assert moved.norm(dim=-1).median() > 1.0  # the humans walk (2.4 s at ~1 m/s)
    command = rollout[COMMAND_KEY]
    # a new draw every 0.4 s = 4 env steps; the command is held in between
    assert torch.equal(command[:, 1:4], command[:, :1].expand(-1, 3, -1, -1))
    assert not torch.equal(command[:, 4], command[:, 3])
    assert rollout[HISTORY_KEY].shape == (3, 24, 4, shipped.config.history, 2)


def test_drives_humans_around_a_robot(shipped):
    env = TransformedEnv(CrowdEnv("square_cross", num_envs=2, n_humans=3, robot=True, seed=0), CrowdDriver(shipped))
    rollout = env.rollout(20, break_when_any_done=False)
    assert "humans" not in rollout.keys()
    n_humans = env.base_env.n_humans
    moved = rollout["next", "world", "position"][:, -1, :n_humans] - rollout["world", "position"][:, 0, :n_humans]
    assert moved.norm(dim=-1).max() > 0.5


def test_sampling_is_reproducible_with_a_seed():
    def actions(seed):
        env = CrowdEnv("square_cross", num_envs=2, n_humans=3, robot=False, scans=False, seed=0)
        return env.rollout(9, policy=SPDiff(_denoiser(), seed=seed))["humans", "action"]

    torch.testing.assert_close(actions(3), actions(3))
    assert not torch.allclose(actions(3), actions(4))


def test_table1_recipe_lists_the_shipped_model():
    from pathlib import Path

    from torchrl_crowd.eval.runner import _load_models, load_eval_recipe

    recipe, root = load_eval_recipe(Path(__file__).resolve().parent.parent / "recipes" / "eval" / "table1.yaml",
                                    ["models.rule_based=[]", "models.learned_glob=null"])
    [(name, model)] = _load_models(recipe, root, "cpu")
    assert name == "spdiff/ucy" and isinstance(model, SPDiff)
    assert model.sampler == "ddim" and model.sample_steps == 5 and model.contact_guidance > 0


def _write_sgan(path, trajectories: Trajectories) -> None:
    lines = []
    for t in range(trajectories.num_frames):
        for p in range(trajectories.num_people):
            if trajectories.present[t, p]:
                x, y = trajectories.positions[t, p].tolist()
                lines.append(f"{t * 10}\t{p}\t{x:.4f}\t{y:.4f}")
    path.write_text("\n".join(lines) + "\n")


def test_train_resume_and_export(tmp_path, capsys):
    from torchrl_crowd._cli.train import main
    from torchrl_crowd.crowds.spdiff_train import export_to_zoo

    _write_sgan(tmp_path / "walk.txt", _walkers())
    recipe = tmp_path / "spdiff_tiny.yaml"
    recipe.write_text(
        f"run: {{learner: spdiff, max_minutes: 5}}\n"
        f"data: {{root: {tmp_path}, train: [walk.txt], val: [walk.txt]}}\n"
        "model: {hidden: 8}\noptim: {batch_size: 16, steps_per_iteration: 3, iterations: 1, val_samples: 32}\n")
    out = tmp_path / "run"
    assert main([str(recipe), "--out", str(out)]) == 0
    assert main([str(recipe), "--out", str(out)]) == 2  # a run is there: --resume or another --out
    assert main([str(recipe), "optim.iterations=2", "--out", str(out), "--resume"]) == 0
    rows = (out / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("iteration,samples,train_loss,val_loss") and len(rows) == 3
    assert main([str(recipe), "model.hidden=9", "--out", str(out), "--resume"]) == 2  # another recipe
    assert "only optim.iterations" in capsys.readouterr().err
    target = export_to_zoo(out, "spdiff/tiny", zoo=tmp_path / "zoo")
    model = SPDiff.load(target)
    assert model.card["iterations"] >= 1 and model.config.hidden == 8
