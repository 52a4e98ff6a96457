"""Figures of the crowd evaluation: feature histograms (Fig. 5-like), replayed trajectories, head-on crossings per
condition (:func:`fig4`, the paper's Fig. 4).

Each writes a PNG with matplotlib's Agg backend (no display needed) through one helper and returns its path.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

__all__ = ["FEATURE_LABELS", "plot_feature_histograms", "plot_replay_trajectories", "plot_episodes", "plot_head_on",
           "fig4"]

#: axis label (with unit) of each trajectory feature
FEATURE_LABELS = {
    "nn_dist": "nn-dist: min. centre distance to others [m]",
    "winding": "winding angle λ [rad] (> 0: both kept right)",
}

# one colour per human slot of an episode, readable on white and by most colour-blind readers
_HUMAN_COLOURS = ("#1b9e77", "#3b5bdb", "#d95f02", "#7570b3")


def _finite(values) -> np.ndarray:
    array = torch.as_tensor(values).detach().reshape(-1).double().cpu().numpy()
    return array[np.isfinite(array)]


def _save_figure(fig, path: str | Path, title: str | None, title_size: float | None = 10) -> Path:
    """Titles, lays out and writes ``fig`` as a PNG (parents created), closes it, returns the path."""
    if title:
        fig.suptitle(title, **({} if title_size is None else {"fontsize": title_size}))
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_feature_histograms(
    real: Mapping[str, torch.Tensor],
    models: Mapping[str, Mapping[str, torch.Tensor]],
    path: str | Path,
    *,
    bins: int = 20,
    ranges: Mapping[str, tuple[float, float]] | None = None,
    title: str | None = None,
    max_columns: int = 7,
) -> Path:
    """Histograms of each feature, real data first, then one panel per model (like the paper's Fig. 5).

    Every model panel repeats the real distribution as a black outline so the two can be compared
    at a glance; all panels of a feature share the bins and the y axis. With more than
    ``max_columns`` panels a feature's panels wrap onto several rows.

    Args:
        real: feature name (a key of :data:`FEATURE_LABELS` or any name) -> real samples (any shape, NaN dropped).
        models: model name -> feature name -> simulated samples.
        path: output PNG.
        bins: equal-width bins per row.
        ranges: feature -> ``(low, high)``; default the joint range of real and simulated samples.
        title: figure title.
        max_columns: panels per row before a feature's panels wrap.

    Returns:
        The PNG path.
    """
    features = list(real)
    if not features:
        raise ValueError("plot_feature_histograms: no features given")
    if max_columns < 1:
        raise ValueError(f"plot_feature_histograms: max_columns must be >= 1, got {max_columns}")
    columns = ["real"] + list(models)
    n_cols = min(len(columns), max_columns)
    band = math.ceil(len(columns) / n_cols)  # rows of panels per feature
    fig, grid = plt.subplots(len(features) * band, n_cols, figsize=(2.8 * n_cols + 0.6, 2.5 * len(features) * band + 0.6),
                             squeeze=False)
    for unused in range(len(columns), band * n_cols):
        for row in range(len(features)):
            grid[row * band + unused // n_cols, unused % n_cols].set_visible(False)
    for row, feature in enumerate(features):
        panels = [grid[row * band + col // n_cols, col % n_cols] for col in range(len(columns))]
        real_values = _finite(real[feature])
        all_values = [real_values] + [_finite(models[m].get(feature, [])) for m in models]
        if ranges and feature in ranges:
            low, high = ranges[feature]
        else:
            joined = np.concatenate([v for v in all_values if v.size] or [np.zeros(1)])
            low, high = float(joined.min()), float(joined.max())
        if high <= low:
            high = low + 1.0
        edges = np.linspace(low, high, bins + 1)
        for col, (name, values) in enumerate(zip(columns, all_values)):
            ax = panels[col]
            clipped = np.clip(values, low, high)
            if values.size:
                ax.hist(clipped, bins=edges, density=True, color="#9e9e9e" if col == 0 else "#3b5bdb",
                        alpha=0.85, label="real" if col == 0 else "simulated")
            if col > 0 and real_values.size:
                ax.hist(np.clip(real_values, low, high), bins=edges, density=True, histtype="step",
                        color="black", linewidth=1.2, label="real")
            ax.set_title(name, fontsize=9)
            ax.set_xlabel(FEATURE_LABELS.get(feature, feature), fontsize=8)
            if col % n_cols == 0:
                ax.set_ylabel("density")
            ax.text(0.98, 0.95, f"n = {values.size}", transform=ax.transAxes, ha="right", va="top", fontsize=7)
            if row == 0 and col == 1:
                ax.legend(fontsize=7, loc="upper left")
            ax.grid(alpha=0.3)
        top = max(ax.get_ylim()[1] for ax in panels)
        for ax in panels:
            ax.set_ylim(0.0, top)
    return _save_figure(fig, path, title, title_size=None)


def plot_replay_trajectories(
    real_positions: torch.Tensor,
    real_valid: torch.Tensor,
    goals: torch.Tensor,
    radii: torch.Tensor,
    simulated: Mapping[str, torch.Tensor],
    path: str | Path,
    *,
    window_size: float = 3.5,
    max_samples: int = 20,
    title: str | None = None,
) -> Path:
    """One episode: the real walk and, per model, its simulated samples (like the paper's Fig. 4).

    Circles mark the starts (drawn at the humans' radius), stars the goals, one colour per human.
    Model panels draw every sample thin and the real walk dashed in grey.

    Args:
        real_positions: ``[T, A, 2]`` real trajectory (m).
        real_valid: ``[T, A]`` bool (inactive / arrived humans are not drawn).
        goals: ``[A, 2]`` goals (m).
        radii: ``[A]`` radii (m).
        simulated: model name -> ``[K, T, A, 2]`` simulated samples (drawn up to the real arrival).
        path: output PNG.
        window_size: side of the window drawn as the workspace (m), centred at the origin.
        max_samples: samples drawn per model.
        title: figure title.

    Returns:
        The PNG path.
    """
    real_positions = real_positions.detach().cpu().double()
    real_valid = real_valid.detach().cpu()
    active = real_valid.any(0)
    columns = ["real"] + list(simulated)
    n_cols = min(len(columns), 3)
    n_rows = math.ceil(len(columns) / n_cols)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(3.4 * n_cols + 0.4, 3.5 * n_rows + 0.5), squeeze=False)
    for unused in axes.flat[len(columns):]:
        unused.set_visible(False)
    half = window_size / 2
    for col, name in enumerate(columns):
        ax = axes.flat[col]
        ax.add_patch(plt.Rectangle((-half, -half), window_size, window_size, fill=False, color="#bdbdbd", linestyle=":"))
        for agent in torch.nonzero(active).flatten().tolist():
            colour = _HUMAN_COLOURS[agent % len(_HUMAN_COLOURS)]
            steps = real_valid[:, agent]
            real_track = real_positions[steps, agent].numpy()
            if col == 0:
                ax.plot(real_track[:, 0], real_track[:, 1], color=colour, linewidth=2.0, label=f"human {agent + 1}")
            else:
                samples = simulated[name].detach().cpu().double()[:max_samples]
                for sample in samples:
                    track = sample[steps, agent].numpy()
                    ax.plot(track[:, 0], track[:, 1], color=colour, linewidth=0.8, alpha=0.45)
                ax.plot(real_track[:, 0], real_track[:, 1], color="#616161", linewidth=1.2, linestyle="--",
                        label="real" if agent == int(torch.nonzero(active).flatten()[0]) else None)
            start = real_track[0]
            ax.add_patch(plt.Circle((start[0], start[1]), float(radii[agent]), color=colour, alpha=0.35))
            ax.plot(float(goals[agent, 0]), float(goals[agent, 1]), marker="*", markersize=12, color=colour,
                    markeredgecolor="black", markeredgewidth=0.5, linestyle="none")
        ax.set_title(name if col == 0 else f"{name} ({min(max_samples, simulated[name].shape[0])} samples)", fontsize=9)
        ax.set_xlim(-half - 0.4, half + 0.4)
        ax.set_ylim(-half - 0.4, half + 0.4)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.legend(fontsize=7, loc="lower left")
        ax.grid(alpha=0.25)
    return _save_figure(fig, path, title)


def plot_episodes(episodes, path: str | Path, *, max_episodes: int = 12, columns: int = 4,
                  title: str | None = None) -> Path:
    """A grid of real interaction episodes: each person's walk from its start (circle) to its goal (star).

    Args:
        episodes: :class:`~torchrl_crowd.data.InteractionEpisodes`.
        path: output PNG.
        max_episodes: the first this many episodes are drawn.
        columns: panels per row.
        title: figure title.

    Returns:
        The PNG path.
    """
    count = min(len(episodes), max_episodes)
    if count == 0:
        raise ValueError("plot_episodes: no episodes to draw")
    n_rows = math.ceil(count / columns)
    n_cols = min(columns, count)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(2.6 * n_cols + 0.4, 2.7 * n_rows + 0.6), squeeze=False)
    for unused in axes.flat[count:]:
        unused.set_visible(False)
    half = episodes.window_size / 2
    for index in range(count):
        ax = axes.flat[index]
        ax.add_patch(plt.Rectangle((-half, -half), episodes.window_size, episodes.window_size, fill=False,
                                   color="#bdbdbd", linestyle=":"))
        for agent in torch.nonzero(episodes.active[index]).flatten().tolist():
            colour = _HUMAN_COLOURS[agent % len(_HUMAN_COLOURS)]
            track = episodes.positions[index, episodes.valid[index, :, agent], agent].double().numpy()
            ax.plot(track[:, 0], track[:, 1], color=colour, linewidth=1.6)
            ax.add_patch(plt.Circle((track[0, 0], track[0, 1]), float(episodes.radii[index, agent]), color=colour, alpha=0.35))
            ax.plot(track[-1, 0], track[-1, 1], marker="*", markersize=10, color=colour, markeredgecolor="black",
                    markeredgewidth=0.5, linestyle="none")
        duration = float(episodes.episode_steps[index]) * episodes.dt
        ax.set_title(f"{episodes.scenes[index]} #{index}: {int(episodes.active[index].sum())} people, {duration:.1f} s", fontsize=8)
        ax.set_xlim(-half - 0.3, half + 0.3)
        ax.set_ylim(-half - 0.3, half + 0.3)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
        if index % n_cols == 0:
            ax.set_ylabel("y [m]", fontsize=8)
        if index >= count - n_cols:
            ax.set_xlabel("x [m]", fontsize=8)
        ax.grid(alpha=0.25)
    return _save_figure(fig, path, title)


def plot_head_on(results: Mapping[str, Mapping], path: str | Path, *, max_samples: int | None = None,
                 window_size: float = 3.5, title: str | None = None) -> Path:
    """Head-on crossings: one row per model, one panel per condition (the layout of the paper's Fig. 4).

    Each panel draws the crossings of one condition — human 0 (green) from the left, human 1 (blue)
    from the right, circles at the starts (at the humans' radius), stars at the goals — and names
    the condition with its passing sides (right / left / none), mean clearance and median
    speed / v_pref.

    Args:
        results: model label -> a :func:`~torchrl_crowd.eval.head_on_diversity` result made with
            ``trajectories=True`` (label ``""``: no row label).
        path: output PNG.
        max_samples: crossings drawn per panel (``None``: all); the panel's numbers cover all of them.
        window_size: side of the workspace drawn dotted (m), centred at the origin.
        title: figure title.

    Returns:
        The PNG path.
    """
    if not results:
        raise ValueError("plot_head_on: no results given")
    missing = [label for label, result in results.items() if "trajectories" not in result]
    if missing:
        raise ValueError(f"plot_head_on: results {missing} hold no trajectories; run head_on_diversity(..., "
                         f"trajectories=True).")
    n_rows = len(results)
    n_cols = max(len(result["trajectories"]) for result in results.values())
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(2.9 * n_cols + 0.5, 3.1 * n_rows + 0.5), squeeze=False)
    half = window_size / 2
    for row, (model, result) in enumerate(results.items()):
        for unused in axes[row, len(result["trajectories"]):]:
            unused.set_visible(False)
        for col, (label, crossings) in enumerate(result["trajectories"].items()):
            ax = axes[row, col]
            stats = result["per_condition"][label]
            ax.add_patch(plt.Rectangle((-half, -half), window_size, window_size, fill=False, color="#bdbdbd",
                                       linestyle=":"))
            position, walking = crossings["position"].double(), crossings["walking"]
            count = position.shape[0] if max_samples is None else min(max_samples, position.shape[0])
            for sample in range(count):
                for human in range(position.shape[2]):
                    colour = _HUMAN_COLOURS[human % len(_HUMAN_COLOURS)]
                    track = position[sample, walking[sample, :, human], human].numpy()
                    ax.plot(track[:, 0], track[:, 1], color=colour, linewidth=0.9, alpha=0.6)
            for human in range(position.shape[2]):
                colour = _HUMAN_COLOURS[human % len(_HUMAN_COLOURS)]
                start, goal = position[0, 0, human].numpy(), crossings["goal"][0, human].double().numpy()
                ax.add_patch(plt.Circle((start[0], start[1]), float(crossings["radius"][0, human]), color=colour,
                                        alpha=0.35))
                ax.plot(goal[0], goal[1], marker="*", markersize=11, color=colour, markeredgecolor="black",
                        markeredgewidth=0.5, linestyle="none")
            ax.set_title(f"{label}\nright {stats['right']} · left {stats['left']} · none {stats['none']}\n"
                         f"clearance {stats['min_separation_mean']:.2f} m · v/v_pref "
                         f"{stats.get('speed_ratio_median', math.nan):.2f}", fontsize=8)
            ax.set_xlim(-half - 0.4, half + 0.4)
            ax.set_ylim(-half - 0.4, half + 0.4)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.25)
            if col == 0:
                ax.set_ylabel(f"{model}\ny [m]" if model else "y [m]", fontsize=8)
            if row == n_rows - 1:
                ax.set_xlabel("x [m]", fontsize=8)
    return _save_figure(fig, path, title, title_size=9)


def fig4(crowds: Mapping[str, tuple], path: str | Path, *, samples: int = 20, drawn: int = 5, seed: int = 0,
         half_distance: float = 1.5, device="cpu", title: str | None = None) -> Path:
    """The paper's Fig. 4: head-on crossings of two humans in the 3.5 m room, rows = models, columns = conditions.

    Runs :func:`~torchrl_crowd.eval.head_on_diversity` for every model (its conditions × ``samples``
    crossings as one env batch) and draws the first ``drawn`` crossings of each condition with
    :func:`plot_head_on`; the panel titles give the figures of all ``samples``.

    Args:
        crowds: row label -> ``(crowd, conditions)``; ``conditions`` a list of condition dicts
            (``None``: the crowd's :func:`~torchrl_crowd.eval.learned_crowd.default_conditions`).
        path: output PNG.
        samples: crossings measured per condition.
        drawn: crossings drawn per panel.
        seed: seed of every model's crossings.
        half_distance: half the start-to-start distance (m).
        device: env / network device.
        title: figure title (default: what the figure shows).

    Returns:
        The PNG path.

    Example:
        >>> from torchrl_crowd.crowds import LearnedCrowd
        >>> fig4({"Proposed (3C)": (LearnedCrowd.load("proposed_3c/open_room"), None),
        ...       "CCP": (LearnedCrowd.load("ccp/square_cross"), None)}, "fig4.png")  # doctest: +SKIP
    """
    from torchrl_crowd.eval.learned_crowd import head_on_diversity

    if not crowds:
        raise ValueError("fig4: no crowds given")
    results = {}
    for label, entry in crowds.items():
        if not (isinstance(entry, (tuple, list)) and len(entry) == 2):
            raise ValueError(f"fig4: crowds[{label!r}] must be a (crowd, conditions) pair, got {entry!r}")
        crowd, conditions = entry
        results[label] = head_on_diversity(crowd, samples=samples, seed=seed, half_distance=half_distance,
                                           device=device, conditions=conditions, trajectories=True)
    if title is None:
        title = (f"head-on crossings in the 3.5 m workspace, both humans with the same condition "
                 f"({min(drawn, samples)} of {samples} crossings drawn; green starts left, blue right)")
    return plot_head_on(results, path, max_samples=drawn, title=title)
