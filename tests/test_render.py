"""Renders on hand-made rollouts that follow docs/tensordict.md (plus one CLI run on the real env)."""
from __future__ import annotations

import json
import math

import imageio.v3 as iio
import numpy as np
import pytest
import torch
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon, Rectangle
from tensordict import TensorDict

from torchrl_crowd.render import animate_episode, plot_episode, plot_feature_distributions
from torchrl_crowd.render import animation as animation_module
from torchrl_crowd.render.episode_data import episode_data, scan_rays

N_STEPS = 8
N_RAYS = 12
SCAN_RANGE = 1.5  # every ray of the hand-made scans reads this


def make_rollout(n_envs: int = 2, with_padding: bool = True) -> TensorDict:
    """``[B, T]`` rollout: 2 humans crossing, a robot (index 2) moving up, a padding slot (3)."""
    n_agents = 4
    t = torch.arange(N_STEPS + 1, dtype=torch.float32)[:, None]  # poses 0..T
    position = torch.zeros(N_STEPS + 1, n_agents, 2)
    position[:, 0] = torch.cat((-2 + 0.5 * t, 0 * t), -1)
    position[:, 1] = torch.cat((2 - 0.5 * t, 0.5 + 0 * t), -1)
    position[:, 2] = torch.cat((0 * t, -2 + 0.5 * t), -1)
    position[:, 3] = 0.0
    heading = torch.tensor([0.0, math.pi, math.pi / 2, 0.0]).expand(N_STEPS + 1, n_agents)
    goal = torch.tensor([[2.0, 0.0], [-2.0, 0.5], [0.0, 2.0], [0.0, 0.0]]).expand(N_STEPS + 1, n_agents, 2)
    active = torch.tensor([True, True, True, not with_padding]).expand(N_STEPS + 1, n_agents)
    walls = torch.tensor([[[-3.0, -3.0], [3.0, -3.0]], [[3.0, -3.0], [3.0, 3.0]], [[3.0, 3.0], [-3.0, 3.0]], [[-3.0, 3.0], [-3.0, -3.0]]])

    def world(index):
        return TensorDict(
            {
                "position": position[index], "heading": heading[index], "goal": goal[index],
                "radius": torch.full((len(index), n_agents), 0.3),
                "walls": walls.expand(len(index), 4, 2, 2),
                "active": active[index], "is_robot": torch.tensor([False, False, True, False]).expand(len(index), n_agents),
                "dt": torch.full((len(index), 1), 0.5),
            },
            batch_size=[len(index)],
        )

    now, after = torch.arange(N_STEPS), torch.arange(1, N_STEPS + 1)
    collided = torch.zeros(N_STEPS, 3, 1, dtype=torch.bool)
    collided[4, 0] = True  # human 0 collides during step 4 -> seen at pose 5
    single = TensorDict(
        {
            "world": world(now),
            "humans": {"observation": {"scan": torch.full((N_STEPS, 3, N_RAYS), SCAN_RANGE)}},
            "robot": {"observation": {"scan": torch.full((N_STEPS, 1, N_RAYS), SCAN_RANGE)}},
            "next": {
                "world": world(after),
                "humans": {"info": {"collided": collided[:, :3]}},
                "robot": {"info": {"collided": torch.zeros(N_STEPS, 1, 1, dtype=torch.bool)}},
            },
        },
        batch_size=[N_STEPS],
    )
    return torch.stack([single] * n_envs, dim=0)


def test_episode_data_poses_padding_and_collisions():
    data = episode_data(make_rollout(), env_index=1)
    assert data.position.shape == (N_STEPS + 1, 4, 2)
    np.testing.assert_allclose(data.position[-1, 0], [-2 + 0.5 * N_STEPS, 0.0])  # last pose from "next"
    assert data.present.tolist() == [True, True, True, False]
    assert data.is_robot.tolist() == [False, False, True, False]
    assert data.collided is not None and np.argwhere(data.collided).tolist() == [[5, 0]]
    assert data.dt == 0.5
    # a robot env's rollout (the crowd driven, not learned) holds the robot's flags only: they mark the robot
    robot_only = make_rollout()
    del robot_only["next", "humans"]
    robot_only["next", "robot", "info", "collided"][:, 6] = True
    assert np.argwhere(episode_data(robot_only, env_index=1).collided).tolist() == [[7, 2]]
    single = episode_data(make_rollout()[0])
    np.testing.assert_allclose(single.position, data.position)


def test_episode_data_rejects_bad_rollouts():
    rollout = make_rollout()
    with pytest.raises(IndexError, match="env_index"):
        episode_data(rollout, env_index=5)
    with pytest.raises(KeyError, match="walls"):
        episode_data(rollout.exclude(("world", "walls")))
    broken = rollout.clone()
    broken["world", "position"][0, 3, 1, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        episode_data(broken)
    with pytest.raises(ValueError, match=r"\[B, T\]"):
        episode_data(torch.stack([rollout, rollout], 0))


def test_scan_ray_angles_follow_the_key_contract():
    rollout = make_rollout()
    angles, ranges = scan_rays(rollout, agent=2)  # robot, heading π/2, 360°
    expected = math.pi / 2 - math.pi + 2 * math.pi * np.arange(N_RAYS) / N_RAYS
    np.testing.assert_allclose(angles, expected, atol=1e-6)
    assert angles[N_RAYS // 2] == pytest.approx(math.pi / 2)  # ray n/2 looks straight ahead
    np.testing.assert_allclose(ranges, SCAN_RANGE)
    angles, _ = scan_rays(rollout, agent=1)  # human heading π, 110° FOV, edges included
    assert angles[0] == pytest.approx(math.pi - math.radians(55))
    assert angles[-1] == pytest.approx(math.pi + math.radians(55))
    with pytest.raises(IndexError, match="scan_agent"):
        scan_rays(rollout, agent=9)


def test_plot_episode_draws_every_present_agent_and_saves(tmp_path):
    path = tmp_path / "sub" / "episode.png"
    figure = plot_episode(make_rollout(), path, env_index=0)
    assert isinstance(figure, Figure)
    assert path.is_file() and iio.imread(path).shape[0] > 400
    ax = figure.axes[0]
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    assert len(circles) == 3 * 3  # 3 present agents × (start fill, start outline, end); padding not drawn
    assert all(c.get_radius() == pytest.approx(0.3) for c in circles)
    assert ax.get_aspect() == 1.0
    (x_low, x_high), (y_low, y_high) = ax.get_xlim(), ax.get_ylim()
    assert x_low < -3 and x_high > 3 and y_low < -3 and y_high > 3  # walls in view
    assert any(isinstance(c, LineCollection) for c in ax.collections)  # walls
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert {"human", "robot", "start", "end", "goal", "collision"} <= set(labels)


def test_plot_episode_scan_rays_end_at_the_measured_range():
    rollout = make_rollout()
    figure = plot_episode(rollout, scan_agent=2, scan_step=3)
    ax = figure.axes[0]
    (outline,) = [p for p in ax.patches if isinstance(p, Polygon)]
    origin = rollout[0]["world", "position"][3, 2].numpy()
    distances = np.linalg.norm(outline.get_xy()[:-1] - origin, axis=-1)  # closed polygon repeats the first point
    np.testing.assert_allclose(distances, SCAN_RANGE, atol=1e-6)
    # the agents are redrawn where the scan saw them
    assert sum(isinstance(p, Circle) for p in ax.patches) == 9 + 3


def test_plot_episode_on_a_given_axes_and_errors():
    figure = Figure()
    ax = figure.add_subplot(1, 2, 2)
    assert plot_episode(make_rollout()[1], ax=ax, title="custom") is figure
    assert ax.get_title() == "custom"
    nobody = make_rollout()
    nobody["world", "active"] = torch.zeros_like(nobody["world", "active"])
    nobody["next", "world", "active"] = torch.zeros_like(nobody["next", "world", "active"])
    with pytest.raises(ValueError, match="no active agent"):
        plot_episode(nobody)


def test_animate_episode_gif_frames(tmp_path):
    path = animate_episode(make_rollout(), tmp_path / "episode.gif", env_index=1, fps=5, scan_agent=2, dpi=40)
    frames = iio.imread(path, index=None)
    assert frames.shape[0] == N_STEPS + 1 and frames.shape[-1] == 3
    assert not np.array_equal(frames[0], frames[-1])  # agents moved
    strided = iio.imread(animate_episode(make_rollout(), tmp_path / "s.gif", stride=3, dpi=40), index=None)
    assert strided.shape[0] == math.ceil((N_STEPS + 1) / 3)


def test_animate_episode_rejects_bad_requests(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match=".gif or .mp4"):
        animate_episode(make_rollout(), tmp_path / "episode.avi")
    with pytest.raises(ValueError, match="fps"):
        animate_episode(make_rollout(), tmp_path / "episode.gif", fps=0)
    monkeypatch.setattr(animation_module, "ffmpeg_executable", lambda: None)
    with pytest.raises(RuntimeError, match="ffmpeg"):
        animate_episode(make_rollout(), tmp_path / "episode.mp4")


def test_plot_feature_distributions(tmp_path):
    generator = torch.Generator().manual_seed(0)
    samples = {"real": torch.rand(400, generator=generator) * 2, "ORCA": np.linspace(0.5, 1.5, 300), "SFM": [0.2, 0.4, 0.4, 1.9]}
    path = tmp_path / "nn.png"
    figure = plot_feature_distributions(samples, path, feature="nn-dist [m]", bins=10)
    assert path.is_file()
    ax = figure.axes[0]
    assert ax.get_xlabel() == "nn-dist [m]"
    # the filled reference histogram is a density: bar areas sum to 1
    bars = [p for p in ax.patches if isinstance(p, Rectangle)]
    assert sum(b.get_width() * b.get_height() for b in bars) == pytest.approx(1.0, rel=1e-6)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[0].startswith("real (n=400") and any(label.startswith("SFM (n=4, mean 0.72") for label in labels)


def test_plot_feature_distributions_rejects_bad_input():
    with pytest.raises(ValueError, match="NaN"):
        plot_feature_distributions({"real": [0.1, float("nan")]})
    with pytest.raises(ValueError, match="reference"):
        plot_feature_distributions({"ORCA": [0.1, 0.2]})
    with pytest.raises(ValueError, match="empty"):
        plot_feature_distributions({})
    with pytest.raises(ValueError, match="value_range"):
        plot_feature_distributions({"real": [0.1]}, value_range=(1.0, 1.0))


def test_render_cli_rule_based_model(tmp_path):
    from torchrl_crowd.render.cli import main

    out = tmp_path / "render"
    assert main(["orca", "--n-humans", "3", "--n-rays", "8", "--max-steps", "6", "--out", str(out), "--no-animation"]) == 0
    assert (out / "episode_0.png").is_file()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["model"] == "orca" and metrics["episodes"][0]["humans"]["agents"] == 3


def test_render_cli_bad_model_specs(tmp_path, capsys, monkeypatch):
    from torchrl_crowd import crowds
    from torchrl_crowd.render.cli import main

    assert main(["no_such_model", "--out", str(tmp_path)]) == 2
    assert "not a rule-based crowd model" in capsys.readouterr().err
    assert main(["orca", "--scenario", "nowhere", "--out", str(tmp_path)]) == 2
    assert "unknown scenario" in capsys.readouterr().err
    checkpoint = tmp_path / "model.pt"
    checkpoint.write_bytes(b"not a checkpoint")
    assert main([str(checkpoint), "--out", str(tmp_path)]) == 2
    assert "cannot load the crowd checkpoint" in capsys.readouterr().err
    monkeypatch.delattr(crowds, "LearnedCrowd", raising=False)
    assert main([str(checkpoint), "--out", str(tmp_path)]) == 2
    assert "no LearnedCrowd" in capsys.readouterr().err
