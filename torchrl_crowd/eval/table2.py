"""Table II: robot navigation success among unseen crowds (``torchrl-crowd eval recipes/eval/table2.yaml``).

Every robot (a robot-zoo name, a run directory or a checkpoint; or a list of them, one per training
seed) is run by :func:`~torchrl_crowd.eval.runner.evaluate_robot` in every test scenario (a room, a
crowd model, a crowd size). Every (robot, scenario) uses the same env seed, so all robots start from
the same episodes. The table holds, per robot:

* **SR**: success rate pooled over the scenarios (± std across training seeds when there are several);
* **SR STD**: the std of the per-scenario success rates (:func:`~torchrl_crowd.eval.robot.success_rate_std`,
  ``ddof = 0``; with several seeds, its mean over the seeds);
* **NT**: navigation time, mean ± std over every successful episode (CrowdNav's convention);
* the collision and timeout rates, the per-scenario SR, and the pooled two-proportion z-test
  (:func:`~torchrl_crowd.eval.robot.proportion_ztest`, ``alternative="larger"``) of each reference
  robot against every other one.

A crowd or robot that does not exist yet (say ``p_rl/square_cross`` before it is trained) is, with
``missing="skip"``, left out with a one-line reason that the log and the tables carry; with
``missing="error"`` it raises :class:`~torchrl_crowd.recipes.RecipeError`.

>>> result = evaluate_robots({"mine": "runs/robot/dmca_sfm_c-s0"},                          # doctest: +SKIP
...                          [{"name": "sc_sfm_a", "scenario": "square_cross", "crowd": "sfm_a", "n_humans": 4}],
...                          episodes=100)
>>> result.write("runs/eval/mine")                                                          # doctest: +SKIP
"""
from __future__ import annotations

import copy
import csv
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import torch
import yaml

from torchrl_crowd.eval.robot import NavigationSummary, proportion_ztest, success_rate_std
from torchrl_crowd.eval.runner import evaluate_robot
from torchrl_crowd.recipes import RecipeError

__all__ = ["RobotResult", "Table2Result", "evaluate_robots", "pool_summaries", "crowd_availability",
           "DEFAULT_TABLE2_RECIPE", "SCENARIO_KEYS", "validate_table2_recipe", "load_table2_recipe", "run_table2",
           "cli"]

#: Every key of a Table II recipe with its default (``robots`` and ``scenarios`` must be given).
DEFAULT_TABLE2_RECIPE: dict[str, Any] = {
    "table": "table2",           # selects this runner in `torchrl-crowd eval`
    "out": "runs/eval/table2",   # relative to the project root
    "episodes": 500,             # per (robot, training seed, scenario)
    "num_envs": 50,              # batched envs of each evaluation
    "seed": 0,                   # env seed (and torch seed) of every evaluation
    "device": "cpu",
    "threads": 1,                # torch intra-op threads (0: torch's default)
    "workers": 1,                # processes the (robot, seed, scenario) evaluations are split over
    "sample": False,             # robots act with their Gaussian's mean (False) or sample it
    "missing": "error",          # a robot or crowd that does not exist: "error" or "skip"
    "reference": None,           # label(s) of the robot(s) tested against every other one
    "robots": {},                # label -> zoo name / run dir / checkpoint, or a list of them (seeds)
    "scenarios": [],             # Table II scenarios
    "robustness": [],            # second table: crowds no robot was trained with
}

#: the keys of one scenario entry (all required)
SCENARIO_KEYS = ("name", "scenario", "crowd", "n_humans")
#: optional keys of a scenario entry: ``scenario_options`` go to the scenario's constructor
#: (e.g. ``{robot_start: south}`` for :class:`~torchrl_crowd.scenarios.CircleCross`)
SCENARIO_OPTIONAL_KEYS = ("scenario_options",)

_MISSING = ("error", "skip")


# ------------------------------------------------------------------------------- numbers

def pool_summaries(summaries: Sequence[NavigationSummary]) -> NavigationSummary:
    """One summary of the union of the episodes of ``summaries`` (exact: counts and NT moments are pooled).

    Args:
        summaries: at least one :class:`~torchrl_crowd.eval.robot.NavigationSummary`.

    Returns:
        The pooled :class:`~torchrl_crowd.eval.robot.NavigationSummary` (NT over every success).
    """
    if not summaries:
        raise ValueError("pool_summaries: no summaries")
    episodes = sum(s.episodes for s in summaries)
    successes = sum(s.successes for s in summaries)
    collisions = sum(s.collision_rate * s.episodes for s in summaries)
    timeouts = sum(s.timeout_rate * s.episodes for s in summaries)
    with_success = [s for s in summaries if s.successes > 0]
    if with_success:
        mean = sum(s.successes * s.navigation_time_mean for s in with_success) / successes
        second = sum(s.successes * (s.navigation_time_std ** 2 + s.navigation_time_mean ** 2) for s in with_success)
        std = math.sqrt(max(second / successes - mean ** 2, 0.0))
    else:
        mean = std = math.nan
    return NavigationSummary(episodes=episodes, success_rate=successes / episodes, collision_rate=collisions / episodes,
                             timeout_rate=timeouts / episodes, navigation_time_mean=mean, navigation_time_std=std,
                             successes=successes)


def _seed_std(values: Sequence[float]) -> float:
    """Population std across training seeds; NaN for a single seed (nothing to spread)."""
    return float(torch.tensor(values, dtype=torch.float64).std(correction=0)) if len(values) > 1 else math.nan


@dataclass
class RobotResult:
    """Every evaluation of one robot.

    Attributes:
        label: its name in the tables.
        sources: what was loaded, one entry per training seed.
        summaries: scenario name -> one :class:`NavigationSummary` per training seed (in ``sources`` order).
        seconds: wall time of its evaluations.
    """

    label: str
    sources: list[str]
    summaries: dict[str, list[NavigationSummary]] = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def n_seeds(self) -> int:
        return len(self.sources)

    def pooled(self) -> NavigationSummary:
        """All scenarios and seeds pooled (the z-test's counts, NT over every success)."""
        return pool_summaries([s for per_seed in self.summaries.values() for s in per_seed])

    def seed_success_rates(self) -> list[float]:
        """Per training seed, its SR pooled over the scenarios."""
        return [pool_summaries([per_seed[k] for per_seed in self.summaries.values()]).success_rate
                for k in range(self.n_seeds)]

    def seed_sr_stds(self) -> list[float]:
        """Per training seed, the SR STD across the scenarios."""
        return [success_rate_std([per_seed[k].success_rate for per_seed in self.summaries.values()])
                for k in range(self.n_seeds)]

    def scenario_success_rate(self, scenario: str) -> tuple[float, float]:
        """``(mean, std)`` across training seeds of the SR in one scenario (std NaN for one seed)."""
        rates = [s.success_rate for s in self.summaries[scenario]]
        return sum(rates) / len(rates), _seed_std(rates)

    def to_dict(self) -> dict[str, Any]:
        pooled = self.pooled()
        seed_sr, seed_sr_std = self.seed_success_rates(), self.seed_sr_stds()
        return {
            "label": self.label, "sources": list(self.sources), "seeds": self.n_seeds,
            "pooled": pooled.as_dict(),
            "success_rate_per_seed": seed_sr, "sr_std_per_seed": seed_sr_std,
            "scenarios": {name: {"per_seed": [s.as_dict() for s in per_seed],
                                 "success_rate_mean": self.scenario_success_rate(name)[0],
                                 "success_rate_seed_std": self.scenario_success_rate(name)[1],
                                 "pooled": pool_summaries(per_seed).as_dict()}
                          for name, per_seed in self.summaries.items()},
            "seconds": self.seconds,
        }


def _json_number(value: Any) -> Any:
    """NaN -> None so the JSON file is strict JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_number(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_number(v) for v in value]
    return value


@dataclass
class Table2Result:
    """What :func:`evaluate_robots` measured.

    Attributes:
        scenarios: the evaluated scenario entries (``name``, ``scenario``, ``crowd``, ``n_humans``), in order.
        robots: label -> :class:`RobotResult` of every evaluated robot, in order.
        skipped: ``{"kind": "robot" | "scenario", "name": ..., "reason": ...}`` of what was left out.
        episodes: episodes per (robot, seed, scenario).
        num_envs: batched envs of each evaluation.
        seed: the env seed shared by every evaluation.
        references: labels tested against every other robot (absent ones are listed in ``skipped``).
        seconds: wall time.
    """

    scenarios: list[dict[str, Any]]
    robots: dict[str, RobotResult]
    skipped: list[dict[str, str]]
    episodes: int
    num_envs: int
    seed: int
    references: list[str] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def scenario_names(self) -> list[str]:
        return [entry["name"] for entry in self.scenarios]

    @property
    def several_seeds(self) -> bool:
        return any(robot.n_seeds > 1 for robot in self.robots.values())

    def ztest(self, reference: str, other: str) -> tuple[float, float]:
        """``(z, p)`` of :func:`proportion_ztest` (``"larger"``: reference SR > other SR) on the counts pooled
        over scenarios and seeds."""
        a, b = self.robots[reference].pooled(), self.robots[other].pooled()
        return proportion_ztest(a.successes, a.episodes, b.successes, b.episodes, alternative="larger")

    def _tested_references(self) -> list[str]:
        return [ref for ref in self.references if ref in self.robots]

    def columns(self) -> list[str]:
        """Column names of :meth:`rows` (and the CSV)."""
        columns = ["robot", "seeds", "episodes", "successes", "SR", "SR_seed_std", "SR_STD", "SR_STD_seed_std",
                   "NT_mean", "NT_std", "collision_rate", "timeout_rate"]
        for name in self.scenario_names:
            columns.append(f"SR_{name}")
            if self.several_seeds:
                columns.append(f"SR_{name}_seed_std")
        for ref in self._tested_references():
            columns += [f"z_vs_{ref}", f"p_vs_{ref}"]
        return columns

    def rows(self) -> list[dict[str, Any]]:
        """One dict per robot (NaN where a value does not apply: a seed std of one seed, a robot vs itself)."""
        rows = []
        for label, robot in self.robots.items():
            pooled = robot.pooled()
            seed_sr, seed_sr_std = robot.seed_success_rates(), robot.seed_sr_stds()
            row: dict[str, Any] = {
                "robot": label, "seeds": robot.n_seeds, "episodes": pooled.episodes, "successes": pooled.successes,
                "SR": pooled.success_rate, "SR_seed_std": _seed_std(seed_sr),
                "SR_STD": sum(seed_sr_std) / len(seed_sr_std), "SR_STD_seed_std": _seed_std(seed_sr_std),
                "NT_mean": pooled.navigation_time_mean, "NT_std": pooled.navigation_time_std,
                "collision_rate": pooled.collision_rate, "timeout_rate": pooled.timeout_rate,
            }
            for name in self.scenario_names:
                mean, std = robot.scenario_success_rate(name)
                row[f"SR_{name}"] = mean
                if self.several_seeds:
                    row[f"SR_{name}_seed_std"] = std
            for ref in self._tested_references():
                z, p = (math.nan, math.nan) if ref == label else self.ztest(ref, label)
                row[f"z_vs_{ref}"], row[f"p_vs_{ref}"] = z, p
            rows.append(row)
        return rows

    def to_dict(self) -> dict[str, Any]:
        """Every number (strict JSON once NaN -> null)."""
        ztests = {ref: {other: dict(zip(("z", "p_value"), self.ztest(ref, other)), successes=(
                      self.robots[ref].pooled().successes, self.robots[other].pooled().successes),
                      trials=(self.robots[ref].pooled().episodes, self.robots[other].pooled().episodes))
                        for other in self.robots if other != ref}
                  for ref in self._tested_references()}
        return _json_number({
            "episodes": self.episodes, "num_envs": self.num_envs, "seed": self.seed,
            "scenarios": copy.deepcopy(self.scenarios), "references": list(self.references),
            "rows": self.rows(), "robots": {label: robot.to_dict() for label, robot in self.robots.items()},
            "ztest": ztests, "skipped": list(self.skipped), "seconds": self.seconds,
        })

    # --------------------------------------------------------------------------- files

    def write(self, out: str | os.PathLike, stem: str = "table2", title: str | None = None) -> list[Path]:
        """Write ``STEM.csv``, ``STEM.md`` and ``STEM_scenarios.png`` (``STEM.png`` for any other stem
        than ``table2``) into ``out``; returns their paths."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        title = title or ("Table II: robot navigation in unseen test scenarios" if stem == "table2"
                          else f"{stem}: robot navigation")
        csv_path = out / f"{stem}.csv"
        columns = self.columns()
        with csv_path.open("w", newline="", encoding="utf-8") as handle:
            writer = csv.DictWriter(handle, fieldnames=columns)
            writer.writeheader()
            for row in self.rows():
                writer.writerow({key: ("" if isinstance(row[key], float) and math.isnan(row[key]) else row[key])
                                 for key in columns})
        md_path = out / f"{stem}.md"
        md_path.write_text(self.markdown(title), encoding="utf-8")
        png_path = out / (f"{stem}_scenarios.png" if stem == "table2" else f"{stem}.png")
        self.plot(png_path, title=f"{title}: success rate per scenario")
        return [csv_path, md_path, png_path]

    def markdown(self, title: str) -> str:
        """The table as Markdown with its protocol (seeds, episode counts) and the skipped entries."""
        refs = self._tested_references()
        several = self.several_seeds
        names = self.scenario_names
        header = ["robot", "SR", "SR STD", "NT [s]", "collision", "timeout", *names,
                  *[f"z vs {ref} (p)" for ref in refs]]
        lines = [f"**{title}.**", ""]
        multi = [f"{label} ({robot.n_seeds})" for label, robot in self.robots.items() if robot.n_seeds > 1]
        lines.append(
            f"{len(names)} scenario{'s' if len(names) != 1 else ''} × {self.episodes} episodes per robot"
            + (" and training seed" if several else "")
            + f"; env seed {self.seed} for every robot (all robots start from the same episodes), "
            f"{self.num_envs} batched envs."
            + (f" Robots with several training seeds: {', '.join(multi)}; ± is the std across the seeds."
               if several else "")
        )
        lines += ["", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]

        def rate(mean: float, std: float) -> str:
            return f"{mean:.3f}" if math.isnan(std) else f"{mean:.3f} ± {std:.3f}"

        for row in self.rows():
            label = row["robot"] + (f" ({row['seeds']} seeds)" if row["seeds"] > 1 else "")
            nt = "—" if math.isnan(row["NT_mean"]) else f"{row['NT_mean']:.2f} ± {row['NT_std']:.2f}"
            cells = [label, rate(row["SR"], row["SR_seed_std"]), rate(row["SR_STD"], row["SR_STD_seed_std"]), nt,
                     f"{row['collision_rate']:.3f}", f"{row['timeout_rate']:.3f}"]
            cells += [rate(row[f"SR_{n}"], row.get(f"SR_{n}_seed_std", math.nan)) for n in names]
            for ref in refs:
                z, p = row[f"z_vs_{ref}"], row[f"p_vs_{ref}"]
                cells.append("—" if math.isnan(z) else f"{z:.2f} ({p:.3g})")
            lines.append("| " + " | ".join(cells) + " |")
        def scenario_text(entry):
            options = entry.get("scenario_options")
            return entry["scenario"] + (" (" + ", ".join(f"{k}={v}" for k, v in options.items()) + ")" if options else "")

        described = [f"`{e['name']}` = {scenario_text(e)}, crowd `{e['crowd']}`, {e['n_humans']} humans"
                     for e in self.scenarios]
        lines += ["", "Scenarios: " + "; ".join(described) + "."]
        lines += ["", "SR: success rate pooled over the scenarios; SR STD: std (ddof 0) of the per-scenario SR; "
                  "NT: navigation time, mean ± std over the successful episodes; collision / timeout: pooled rates."]
        if refs:
            lines.append("z (p): pooled two-proportion z-test, H1: the reference's SR is larger, on the successes "
                         "pooled over scenarios and seeds.")
        if self.skipped:
            lines += ["", "Skipped:"]
            lines += [f"- {s['kind']} `{s['name']}`: {s['reason']}" for s in self.skipped]
        return "\n".join(lines) + "\n"

    def plot(self, path: str | os.PathLike, title: str | None = None) -> Path:
        """Grouped bars: per scenario (and ``all``, pooled) the SR of each robot; error bars across seeds."""
        import numpy as np

        from torchrl_crowd.eval.figures import _save_figure, plt

        groups = [*self.scenario_names, "all"]
        labels = list(self.robots)
        width = 0.8 / max(len(labels), 1)
        x = np.arange(len(groups))
        fig, ax = plt.subplots(figsize=(min(14.0, max(6.0, len(groups) * (0.22 * len(labels) + 0.5) + 1.0)), 4.2))
        for index, label in enumerate(labels):
            robot = self.robots[label]
            means, stds = [], []
            for name in self.scenario_names:
                mean, std = robot.scenario_success_rate(name)
                means.append(mean)
                stds.append(std)
            seed_sr = robot.seed_success_rates()
            means.append(sum(seed_sr) / len(seed_sr))
            stds.append(_seed_std(seed_sr))
            # a rate's spread is drawn inside [0, 1]
            spread, rates = np.array(stds), np.array(means)
            errors = (None if robot.n_seeds < 2
                      else np.stack([np.minimum(spread, rates), np.minimum(spread, 1.0 - rates)]))
            ax.bar(x + (index - (len(labels) - 1) / 2) * width, means, width, yerr=errors, capsize=2,
                   label=label + (f" ({robot.n_seeds} seeds)" if robot.n_seeds > 1 else ""))
        ax.set_xticks(x)
        ax.set_xticklabels(groups, rotation=20, ha="right", fontsize=8)
        ax.set_ylim(0.0, 1.0 + 0.07 * (1 + (len(labels) - 1) // 4))  # headroom for the legend
        ax.set_yticks(np.linspace(0.0, 1.0, 6))
        ax.set_ylabel(f"success rate ({self.episodes} episodes)")
        ax.grid(axis="y", alpha=0.3)
        if labels:
            ax.legend(fontsize=7, ncol=min(len(labels), 4), loc="upper center", frameon=False)
        return _save_figure(fig, path, title)


# ------------------------------------------------------------------------------- evaluation

def crowd_availability(crowd: str, root: str | os.PathLike | None = None) -> str | None:
    """Whether a crowd name can be built: ``None`` if it can, else the reason it is missing.

    A rule-based name and a shipped zoo name are available; so is an existing checkpoint or run
    directory (relative paths from ``root``, default the working directory). A zoo-style name
    (``model/variant``) or a path that is not there is *missing*.

    Raises:
        RecipeError: a bare name that is neither rule-based nor a path (a typo such as ``orcaa``).
    """
    from torchrl_crowd import crowds
    from torchrl_crowd.crowds.zoo import list_zoo

    if crowd in crowds.RULE_BASED:
        return None
    zoo = list_zoo()
    if crowd in zoo:
        return None
    path = Path(crowd).expanduser()
    if root is not None and not path.is_absolute():
        path = Path(root) / path
    if path.exists():
        return None
    if "/" in crowd or crowd.endswith(".pt"):
        return f"crowd {crowd!r} is neither in the crowd zoo (see `torchrl-crowd zoo list`) nor a checkpoint path"
    raise RecipeError(f"crowd {crowd!r}: unknown; choose a rule-based model {sorted(crowds.RULE_BASED)}, "
                      f"a zoo model {zoo} or a checkpoint path.")


def _crowd_target(crowd: str, root: str | os.PathLike | None) -> str:
    """What the env builder gets: a crowd path relative to ``root`` made absolute, any other name as is."""
    from torchrl_crowd import crowds

    if root is None or crowd in crowds.RULE_BASED or Path(crowd).expanduser().is_absolute():
        return crowd
    candidate = Path(root) / crowd
    return str(candidate) if candidate.exists() else crowd


def _missing(message: str, key: str, missing: str, skipped: list[dict[str, str]], kind: str, name: str,
             progress: Callable[[str], None] | None) -> None:
    if missing == "error":
        raise RecipeError(f"{key}: {message}. Fix: train / export it, or set missing: skip to leave it out.")
    skipped.append({"kind": kind, "name": name, "reason": message})
    if progress is not None:
        progress(f"table2: skip {kind} {name}: {message}")


def _load_policy(label: str, source: Any, load_policy: Callable, device: Any, sample: bool):
    """One policy of ``robots[label]``: loaded from a name / path, or given as an object (anything with
    ``make_env`` and ``__call__``)."""
    if not isinstance(source, (str, os.PathLike)):
        return source
    try:
        return load_policy(source, device=device, sample=sample)
    except FileNotFoundError:
        raise
    except ValueError as err:  # e.g. a crowd checkpoint given as a robot
        raise RecipeError(f"robots.{label}: {err}") from None


def _source_name(source: Any) -> str:
    return os.fspath(source) if isinstance(source, (str, os.PathLike)) else type(source).__name__


def evaluate_robots(
    robots: Mapping[str, Any],
    scenarios: Sequence[Mapping[str, Any]],
    episodes: int = 500,
    num_envs: int = 50,
    seed: int = 0,
    device: Any = "cpu",
    progress: Callable[[str], None] | None = print,
    *,
    reference: str | Sequence[str] | None = None,
    missing: str = "error",
    sample: bool = False,
    root: str | os.PathLike | None = None,
    load_policy: Callable | None = None,
    workers: int = 1,
) -> Table2Result:
    """Evaluate every robot in every scenario with fixed seeds (Table II).

    Args:
        robots: label -> a robot-zoo name (``"dmca/sfm_c"``), a run directory or a checkpoint, a list of
            them (training seeds: evaluated one by one, reported as mean ± std across them), or an already
            built policy (a :class:`~torchrl_crowd.robots.RobotPolicy`).
        scenarios: ``{"name", "scenario", "crowd", "n_humans"}`` each (see :data:`SCENARIO_KEYS`).
        episodes: episodes per (robot, seed, scenario).
        num_envs: batched envs of each evaluation.
        seed: env seed and torch seed of every evaluation (the same for every robot, so every robot starts
            from the same episodes).
        device: torch device.
        progress: called with one line per (robot, seed, scenario) and per skip; ``None`` for silence.
        reference: label(s) of the robot(s) z-tested against every other one.
        missing: ``"error"`` or ``"skip"`` for a robot checkpoint or a crowd that does not exist.
        sample: robots sample their Gaussian instead of acting with its mean.
        root: folder of relative crowd paths (default: the working directory).
        load_policy: ``(source, device=, sample=) -> policy`` (default
            :meth:`~torchrl_crowd.robots.RobotPolicy.load`); raises ``FileNotFoundError`` for a missing robot.
        workers: processes the (robot, seed, scenario) evaluations are split over (spawned, each with this
            process's torch thread count). Every evaluation seeds its env and torch with ``seed``, so the
            summaries equal those of ``workers=1``; the lines reach ``progress`` in the same order.

    Returns:
        :class:`Table2Result`.

    Raises:
        RecipeError: a missing robot or crowd with ``missing="error"``, a bad argument, nothing left to evaluate.
    """
    started = time.perf_counter()
    if missing not in _MISSING:
        raise RecipeError(f"missing: expected one of {list(_MISSING)}, got {missing!r}.")
    for key, value in (("episodes", episodes), ("num_envs", num_envs)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise RecipeError(f"{key}: expected a positive int, got {value!r}.")
    references = [] if reference is None else ([reference] if isinstance(reference, str) else list(reference))
    for ref in references:
        if ref not in robots:
            raise RecipeError(f"reference: {ref!r} is not a robot label; labels are {sorted(robots)}.")
    if load_policy is None:
        from torchrl_crowd.robots import RobotPolicy

        load_policy = RobotPolicy.load
    say = progress or (lambda *_: None)
    skipped: list[dict[str, str]] = []

    checked = [_check_scenario(entry, f"scenarios[{index}]") for index, entry in enumerate(scenarios)]
    names = [entry["name"] for entry in checked]
    if len(set(names)) != len(names):
        raise RecipeError(f"scenarios: names must be unique, got {names}.")
    available = []
    for index, entry in enumerate(checked):
        try:
            reason = crowd_availability(entry["crowd"], root)
        except RecipeError as err:
            raise RecipeError(f"scenarios[{index}].crowd ({entry['name']}): {err}") from None
        if reason is None:
            available.append(entry)
        else:
            _missing(reason, f"scenarios[{index}].crowd ({entry['name']})", missing, skipped, "scenario",
                     entry["name"], progress)

    # every robot is loaded before anything runs, so a missing one fails (or is skipped) at once
    loaded: dict[str, tuple[list[str], list]] = {}
    for label, value in robots.items():
        sources = list(value) if isinstance(value, (list, tuple)) else [value]
        if not sources:
            raise RecipeError(f"robots.{label}: an empty list; give a checkpoint or a list of them.")
        policies = []
        for source in sources:
            try:
                policies.append(_load_policy(label, source, load_policy, device, sample))
            except FileNotFoundError as err:
                detail = str(err) if missing == "error" else "not a file, a run directory nor in the robot zoo"
                _missing(f"no robot checkpoint {_source_name(source)!r} ({detail})", f"robots.{label}", missing,
                         skipped, "robot", label, progress)
                break
        else:
            loaded[label] = ([_source_name(s) for s in sources], policies)
    if not loaded or not available:
        what = "robot" if not loaded else "scenario"
        raise RecipeError(f"{what}s: nothing left to evaluate, every {what} is missing ("
                          + ", ".join(s["name"] for s in skipped if s["kind"] == what)
                          + "). Fix: train / export them, or list existing ones.")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise RecipeError(f"workers: expected an int >= 1, got {workers!r}.")
    # every (robot, seed, scenario) is an independent evaluation seeded with `seed`: any process gives the same summary
    jobs = [(policy, entry, _crowd_target(entry["crowd"], root), num_envs, seed, device, episodes,
             f"scenarios[{names.index(entry['name'])}] ({entry['name']}) with robot {label!r}")
            for label, (_, policies) in loaded.items() for entry in available for policy in policies]
    pool = None
    if workers > 1 and len(jobs) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(min(workers, len(jobs)), mp_context=multiprocessing.get_context("spawn"),
                                   initializer=torch.set_num_threads, initargs=(torch.get_num_threads(),))
        pending = iter([pool.submit(_evaluate_cell, *job) for job in jobs])
        outcomes = (future.result() for future in pending)
    else:
        outcomes = (_evaluate_cell(*job) for job in jobs)
    results: dict[str, RobotResult] = {}
    try:
        for label, (sources, policies) in loaded.items():
            robot_started = time.perf_counter()
            result = RobotResult(label=label, sources=sources)
            for entry in available:
                result.summaries[entry["name"]] = []
                for seed_index in range(len(policies)):
                    summary, cell_seconds = next(outcomes)  # in the order of `jobs`
                    _report_cell(say, result, label, entry, seed_index, len(policies), summary, cell_seconds)
            result.seconds = time.perf_counter() - robot_started
            results[label] = result
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return Table2Result(scenarios=available, robots=results, skipped=skipped, episodes=episodes, num_envs=num_envs,
                        seed=seed, references=references, seconds=time.perf_counter() - started)


def cell_scenario(entry: Mapping[str, Any]):
    """The scenario of a Table II entry: its ``scenario`` (a name, or a Scenario object) built with its
    ``scenario_options``."""
    from torchrl_crowd.scenarios import get as get_scenario

    return get_scenario(entry["scenario"], **entry.get("scenario_options", {}))


def _evaluate_cell(policy, entry: Mapping[str, Any], crowd, num_envs: int, seed: int, device, episodes: int,
                   where: str) -> tuple[NavigationSummary, float]:
    """One (robot, seed, scenario) of Table II: ``(summary, seconds)``; runs in this or a worker process."""
    tic = time.perf_counter()
    scenario = cell_scenario(entry)
    try:
        env = policy.make_env(scenario=scenario, crowd=crowd, n_humans=entry["n_humans"], num_envs=num_envs,
                              seed=seed, device=device)
    except RecipeError as err:  # e.g. a learned crowd trained with other scan settings than the robot
        raise RecipeError(f"{where}: {err}") from None
    torch.manual_seed(seed)  # a sampling crowd (or robot) draws from the global RNG
    summary = evaluate_robot(env, policy, episodes)
    env.close()
    return summary, time.perf_counter() - tic


def _report_cell(say, result: RobotResult, label: str, entry: Mapping[str, Any], seed_index: int, n_seeds: int,
                 summary: NavigationSummary, seconds: float) -> None:
    """Record one evaluation in ``result`` and print its line."""
    result.summaries[entry["name"]].append(summary)
    tag = f" seed {seed_index + 1}/{n_seeds}" if n_seeds > 1 else ""
    say(f"table2: {label:<20} {entry['name']:<18}{tag} SR {summary.success_rate:.3f} "
        f"({summary.successes}/{summary.episodes}), collision {summary.collision_rate:.3f}, "
        f"NT {summary.navigation_time_mean:.2f} s  [{seconds:.1f} s]")


# ------------------------------------------------------------------------------- recipe

def _check_scenario(entry: Any, key: str) -> dict[str, Any]:
    from torchrl_crowd.scenarios import REGISTRY

    if not isinstance(entry, Mapping):
        raise RecipeError(f"{key}: expected a mapping with keys {list(SCENARIO_KEYS)}, got {entry!r}.")
    for name in entry:
        if name not in SCENARIO_KEYS + SCENARIO_OPTIONAL_KEYS:
            raise RecipeError(f"{key}.{name}: unknown key; a scenario has the keys {list(SCENARIO_KEYS)} "
                              f"(and optionally {list(SCENARIO_OPTIONAL_KEYS)}).")
    for name in SCENARIO_KEYS:
        if name not in entry:
            raise RecipeError(f"{key}.{name}: missing; a scenario needs {list(SCENARIO_KEYS)}.")
    for name in ("name", "scenario", "crowd"):
        if not isinstance(entry[name], str) or not entry[name]:
            raise RecipeError(f"{key}.{name}: expected a non-empty string, got {entry[name]!r}.")
    if entry["scenario"] not in REGISTRY:
        raise RecipeError(f"{key}.scenario: unknown scenario {entry['scenario']!r}; choose one of {sorted(REGISTRY)}.")
    n_humans = entry["n_humans"]
    if isinstance(n_humans, bool) or not isinstance(n_humans, int) or n_humans < 1:
        raise RecipeError(f"{key}.n_humans: expected a positive int, got {n_humans!r}.")
    from torchrl_crowd.scenarios import get as get_scenario

    options = entry.get("scenario_options", {})
    if not isinstance(options, Mapping):
        raise RecipeError(f"{key}.scenario_options: expected a mapping of {entry['scenario']} options, got {options!r}.")
    try:
        scenario = get_scenario(entry["scenario"], **options)
    except (TypeError, ValueError) as err:
        raise RecipeError(f"{key}.scenario_options: {entry['scenario']} rejected {dict(options)} ({err}).") from None
    try:  # capacity with a robot, before hours of evaluation
        scenario.check_humans(n_humans, True)
    except ValueError as err:
        raise RecipeError(f"{key}.n_humans: {err}") from None
    checked = {name: entry[name] for name in SCENARIO_KEYS}
    if options:
        checked["scenario_options"] = dict(options)
    return checked


def _check_int(recipe: Mapping, key: str, minimum: int) -> None:
    value = recipe[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise RecipeError(f"{key}: expected an int >= {minimum}, got {value!r} ({type(value).__name__}).")


def validate_table2_recipe(user: Mapping[str, Any], root: str | os.PathLike | None = None) -> dict[str, Any]:
    """Fill in :data:`DEFAULT_TABLE2_RECIPE` and check every key, type and crowd name.

    Args:
        user: the recipe (``table: table2`` plus any keys of :data:`DEFAULT_TABLE2_RECIPE`).
        root: folder of relative crowd paths.

    Returns:
        The complete recipe.

    Raises:
        RecipeError: naming the first bad key.
    """
    if not isinstance(user, Mapping):
        raise RecipeError(f"table2 recipe: expected a mapping, got {type(user).__name__}.")
    for key in user:
        if key not in DEFAULT_TABLE2_RECIPE:
            import difflib

            close = difflib.get_close_matches(str(key), list(DEFAULT_TABLE2_RECIPE), n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise RecipeError(f"{key}: unknown key; {hint}valid keys are {sorted(DEFAULT_TABLE2_RECIPE)}.")
    recipe = copy.deepcopy(DEFAULT_TABLE2_RECIPE)
    recipe.update(copy.deepcopy(dict(user)))
    if recipe["table"] != "table2":
        raise RecipeError(f"table: expected 'table2', got {recipe['table']!r}.")
    _check_int(recipe, "episodes", 1)
    _check_int(recipe, "num_envs", 1)
    _check_int(recipe, "seed", 0)
    _check_int(recipe, "threads", 0)
    _check_int(recipe, "workers", 1)
    for key in ("out", "device"):
        if not isinstance(recipe[key], str) or not recipe[key]:
            raise RecipeError(f"{key}: expected a non-empty string, got {recipe[key]!r}.")
    if not isinstance(recipe["sample"], bool):
        raise RecipeError(f"sample: expected true or false, got {recipe['sample']!r}.")
    if recipe["missing"] not in _MISSING:
        raise RecipeError(f"missing: expected one of {list(_MISSING)}, got {recipe['missing']!r}.")
    robots = recipe["robots"]
    if not isinstance(robots, Mapping) or not robots:
        raise RecipeError(f"robots: expected a non-empty mapping label -> checkpoint (or a list of them), "
                          f"got {robots!r}.")
    for label, value in robots.items():
        values = value if isinstance(value, list) else [value]
        if not isinstance(label, str) or not values or not all(isinstance(v, str) and v for v in values):
            raise RecipeError(f"robots.{label}: expected a robot-zoo name, run directory or checkpoint path, or a "
                              f"non-empty list of them (one per training seed), got {value!r}.")
    reference = recipe["reference"]
    references = [] if reference is None else ([reference] if isinstance(reference, str) else reference)
    if not isinstance(references, list) or not all(isinstance(r, str) for r in references):
        raise RecipeError(f"reference: expected a robot label or a list of them, got {reference!r}.")
    for ref in references:
        if ref not in robots:
            raise RecipeError(f"reference: {ref!r} is not a robot label; labels are {sorted(robots)}.")
    for section in ("scenarios", "robustness"):
        entries = recipe[section]
        if not isinstance(entries, list) or (section == "scenarios" and not entries):
            raise RecipeError(f"{section}: expected a {'non-empty ' if section == 'scenarios' else ''}list of "
                              f"scenarios {{{', '.join(SCENARIO_KEYS)}}}, got {entries!r}.")
        checked = [_check_scenario(entry, f"{section}[{i}]") for i, entry in enumerate(entries)]
        names = [entry["name"] for entry in checked]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise RecipeError(f"{section}: scenario names must be unique; repeated: {duplicates}.")
        for i, entry in enumerate(checked):
            try:
                crowd_availability(entry["crowd"], root)
            except RecipeError as err:
                raise RecipeError(f"{section}[{i}].crowd: {err}") from None
        recipe[section] = checked
    return recipe


def _set_override(tree: dict[str, Any], path: str, value: Any, override: str) -> None:
    parts = path.split(".")
    node: Any = tree
    for depth, part in enumerate(parts[:-1]):
        where = ".".join(parts[:depth + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise RecipeError(f"{where}: no entry {part!r} in a list of {len(node)} (override {override!r}).")
            node = node[int(part)]
        elif isinstance(node, dict) and part in node:
            node = node[part]
        else:
            raise RecipeError(f"{where}: unknown key (override {override!r}); valid keys are "
                              f"{sorted(DEFAULT_TABLE2_RECIPE)}.")
    leaf = parts[-1]
    if isinstance(node, list):
        if not leaf.isdigit() or int(leaf) >= len(node):
            raise RecipeError(f"{path}: no entry {leaf!r} in a list of {len(node)} (override {override!r}).")
        node[int(leaf)] = value
    elif isinstance(node, dict):
        node[leaf] = value  # a new key is reported by the validation, with its name
    else:
        raise RecipeError(f"{path}: {'.'.join(parts[:-1])} is a value, not a section (override {override!r}).")


def load_table2_recipe(path: str | os.PathLike, overrides: Sequence[str] = ()) -> tuple[dict[str, Any], Path]:
    """Read a Table II recipe, apply ``key.path=value`` overrides (``episodes=20``, ``scenarios.0.n_humans=8``,
    ``robots.mine=runs/robot/x``), validate it.

    Returns:
        ``(recipe, project root)``; relative paths are relative to the project root (the first folder above
        the recipe holding ``pyproject.toml``).

    Raises:
        RecipeError: no such file, not YAML, or a bad key (named).
    """
    from torchrl_crowd.eval.runner import _project_root
    from torchrl_crowd.recipes import parse_overrides

    path = Path(path)
    if not path.is_file():
        raise RecipeError(f"eval: no recipe file {str(path)!r}.")
    try:
        user = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as err:
        raise RecipeError(f"{path}: not valid YAML ({err}).") from None
    if not isinstance(user, dict):
        raise RecipeError(f"{path}: expected a YAML mapping.")
    for key, value in parse_overrides(overrides):
        _set_override(user, key, value, f"{key}={value}")
    root = _project_root(path)
    return validate_table2_recipe(user, root), root


def _resolve_source(root: Path, source: str) -> str:
    from torchrl_crowd.robots.policy import UNTRAINED

    if source.startswith(UNTRAINED):  # a robot recipe's networks before training: the recipe path is resolved
        return UNTRAINED + _resolve_source(root, source[len(UNTRAINED):])
    candidate = Path(source).expanduser()
    candidate = candidate if candidate.is_absolute() else root / candidate
    return str(candidate) if candidate.exists() else source


def run_table2(recipe: Mapping[str, Any], root: str | os.PathLike, out: str | os.PathLike | None = None,
               progress: Callable[[str], None] | None = print) -> dict[str, Table2Result]:
    """Run a validated Table II recipe; write ``table2.{csv,md,json}``, ``table2_scenarios.png`` and,
    with a ``robustness`` list, ``robustness.{csv,md,png}`` into ``out`` (default: the recipe's ``out``).

    Returns:
        ``{"table2": Table2Result, "robustness": Table2Result}`` (the second only with a robustness list).
    """
    root = Path(root)
    out = Path(out) if out is not None else (Path(recipe["out"]) if Path(recipe["out"]).is_absolute()
                                            else root / recipe["out"])
    if recipe["threads"]:
        torch.set_num_threads(int(recipe["threads"]))
    started = time.perf_counter()
    robots = {label: ([_resolve_source(root, s) for s in value] if isinstance(value, list)
                      else _resolve_source(root, value)) for label, value in recipe["robots"].items()}
    common = dict(episodes=recipe["episodes"], num_envs=recipe["num_envs"], seed=recipe["seed"],
                  device=recipe["device"], progress=progress, reference=recipe["reference"],
                  missing=recipe["missing"], sample=recipe["sample"], root=root, workers=recipe["workers"])
    results = {"table2": evaluate_robots(robots, recipe["scenarios"], **common)}
    files = results["table2"].write(out, "table2")
    if recipe["robustness"]:
        results["robustness"] = evaluate_robots(robots, recipe["robustness"], **common)
        title = "Robustness: robot navigation among crowds no robot was trained with"
        files += results["robustness"].write(out, "robustness", title=title)
    summary = {"table": "table2", "seconds": time.perf_counter() - started, "recipe": dict(recipe),
               **{name: result.to_dict() for name, result in results.items()}}
    (out / "table2.json").write_text(json.dumps(summary, indent=2, default=str, allow_nan=False), encoding="utf-8")
    files.append(out / "table2.json")
    if progress is not None:
        progress(f"table2: wrote {', '.join(f.name for f in files)} to {out} in {summary['seconds']:.1f} s")
    return results


def cli(recipe_path: str, overrides: Sequence[str] = (), out: str | None = None) -> int:
    """``torchrl-crowd eval TABLE2_RECIPE [--out DIR] [key=value ...]``: 0, or 2 (one line on stderr) for bad input."""
    import sys

    try:
        recipe, root = load_table2_recipe(recipe_path, overrides)
        run_table2(recipe, root, out)
    except RecipeError as err:
        print(f"torchrl-crowd eval: {err}", file=sys.stderr)
        return 2
    return 0
