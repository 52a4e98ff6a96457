"""Cut real recordings into small interaction episodes that a simulator can replay.

An *interaction episode* is a short piece of a recording in which 2–3 pedestrians, and nobody
else close by, cross a square window (default 3.5 × 3.5 m, the paper's workspace) while coming
close to each other. Each episode gives what a crowd model needs to re-enact it — start, goal,
heading, preferred speed and radius per person — plus the real trajectories and the real
arrival times that the replay is compared against.

How one episode is found (every threshold is a parameter of :func:`extract_interactions`):

1. Each recording is resampled to ``dt`` (so all episodes share one step, whatever the source).
2. A *seed* is a pair of people whose centres come closer than ``interaction_distance``; the
   window is centred on their midpoint at the closest approach.
3. The episode starts at the first frame at which both seeds are inside the window (each inside
   for an unbroken run through the closest approach). Participants are the seeds and everybody
   who, while inside the window, comes closer than ``ignore_distance`` to a participant before
   the last participant leaves; each must be inside from the start (the simulation cannot add
   people later) and there may be at most ``max_agents``. People who stay farther away are left
   out of the episode.
4. A participant's goal is its last point of that unbroken run inside the window and its
   arrival step is the index of that point; it starts at its position at the episode start,
   heading along its first step.
5. Rejected as well: a participant who is static (mean speed below ``static_speed``), who is
   inside for less than ``min_duration`` or travels less than ``min_travel`` from start to goal,
   and any pair walking together (mean distance below ``group_distance`` *and* mean velocity
   difference below ``group_velocity_difference`` while both are inside). ``0`` or ``None``
   switches each of these rules off; ``ignore_distance=0`` (or ``None``) makes the seed pair the
   only participants, ``interaction_distance=None`` makes every pair seen together a seed.
6. Episodes with the same participants are kept once (the one found first, i.e. from the pair
   with the closest approach).

Every seed counts once in an :class:`ExtractionReport`, under the first rule of
:data:`REJECTION_RULES` that rejects it (``verbose=True`` prints it per recording;
``return_report=True`` returns it); :meth:`ExtractionReport.explain` says which rule rejected most
and how to relax it.

``v_pref`` is the ``v_pref_quantile`` quantile of the person's step speeds inside the episode:
crowd models treat ``v_pref`` as the speed they walk at when unobstructed, which is above a
person's average speed through an interaction.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import torch

from torchrl_crowd.data.trajectories import Trajectories

__all__ = ["InteractionEpisodes", "ExtractionReport", "extract_interactions", "validate_interaction_options",
           "REJECTION_RULES"]


@dataclass
class InteractionEpisodes:
    """Padded batch of real interaction episodes, all with the same time step.

    ``E`` episodes, ``A`` agent slots (the largest episode; smaller ones are padded with inactive
    slots), ``T`` real time steps (the longest episode + 1). Positions are in metres relative to
    each episode's window centre, so every episode lies in ``[-W/2, W/2]²``.

    Attributes:
        starts: ``[E, A, 2]`` start positions (m).
        goals: ``[E, A, 2]`` goals: the last real point inside the window (m).
        headings: ``[E, A]`` initial headings (rad), along the first real step.
        v_pref: ``[E, A]`` preferred speeds from the real speeds (m/s).
        radii: ``[E, A]`` disc radii (m).
        active: ``[E, A]`` bool, a real person (``False`` for padding).
        positions: ``[E, T, A, 2]`` real trajectories (m); after its arrival a person is held at
            its goal, padding slots are 0.
        valid: ``[E, T, A]`` bool, ``active`` and ``t <= arrival_steps``.
        arrival_steps: ``[E, A]`` int64 step at which the real person reached its goal (0 for padding).
        dt: seconds per step of ``positions``.
        window_size: side of the square window (m).
        window_centers: ``[E, 2]`` window centre in the recording's frame (m).
        start_times: ``[E]`` episode start in the recording (s).
        person_ids: ``[E, A]`` int64 ids in the recording (-1 for padding).
        scenes: the recording each episode comes from (``E`` strings).
    """

    starts: torch.Tensor
    goals: torch.Tensor
    headings: torch.Tensor
    v_pref: torch.Tensor
    radii: torch.Tensor
    active: torch.Tensor
    positions: torch.Tensor
    valid: torch.Tensor
    arrival_steps: torch.Tensor
    dt: float
    window_size: float
    window_centers: torch.Tensor
    start_times: torch.Tensor
    person_ids: torch.Tensor
    scenes: list[str] = field(default_factory=list)

    _TENSORS = ("starts", "goals", "headings", "v_pref", "radii", "active", "positions", "valid",
                "arrival_steps", "window_centers", "start_times", "person_ids")

    def __len__(self) -> int:
        return int(self.starts.shape[0])

    @property
    def num_agents(self) -> int:
        """Agent slots ``A``."""
        return int(self.starts.shape[1])

    @property
    def num_steps(self) -> int:
        """Real time steps ``T`` (including the start)."""
        return int(self.positions.shape[1])

    def summary(self) -> str:
        """One line counting the episodes by their number of people, e.g. ``"35 episodes (30 with 2
        people, 5 with 3)"``."""
        sizes = self.active.sum(-1).cpu()
        counts = torch.bincount(sizes, minlength=1) if len(self) else torch.zeros(1, dtype=torch.long)
        parts = [f"{int(count)} with {size}" for size, count in enumerate(counts.tolist()) if count]
        if not parts:
            return "0 episodes"
        parts[0] += " people"
        return f"{len(self)} episode{'' if len(self) == 1 else 's'} ({', '.join(parts)})"

    @property
    def episode_steps(self) -> torch.Tensor:
        """``[E]`` int64 step at which the last real person of each episode arrived."""
        return torch.where(self.active, self.arrival_steps, torch.zeros_like(self.arrival_steps)).amax(-1)

    def to(self, device: torch.device | str) -> "InteractionEpisodes":
        """The same episodes with every tensor on ``device``."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        for name in self._TENSORS:
            values[name] = values[name].to(device)
        return InteractionEpisodes(**values)

    def select(self, index: torch.Tensor | Sequence[int] | slice) -> "InteractionEpisodes":
        """A subset of the episodes (``index`` into the episode dimension)."""
        if isinstance(index, slice):
            index = torch.arange(len(self))[index]
        index = torch.as_tensor(index, dtype=torch.long)
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        for name in self._TENSORS:
            values[name] = values[name][index.to(values[name].device)]
        values["scenes"] = [self.scenes[i] for i in index.tolist()]
        return InteractionEpisodes(**values)

    @staticmethod
    def concatenate(parts: Sequence["InteractionEpisodes"]) -> "InteractionEpisodes":
        """Stack episode batches (same ``dt`` and window), re-padding agents and time."""
        parts = [part for part in parts if len(part) > 0]
        if not parts:
            raise ValueError("InteractionEpisodes.concatenate: no episodes to concatenate")
        for part in parts[1:]:
            if abs(part.dt - parts[0].dt) > 1e-9 or abs(part.window_size - parts[0].window_size) > 1e-9:
                raise ValueError("InteractionEpisodes.concatenate: parts differ in dt or window_size; extract them with the same parameters")
        n_agents = max(part.num_agents for part in parts)
        n_steps = max(part.num_steps for part in parts)
        padded = [_pad(part, n_agents, n_steps) for part in parts]
        values = {}
        for name in InteractionEpisodes._TENSORS:
            values[name] = torch.cat([getattr(part, name) for part in padded])
        return InteractionEpisodes(dt=parts[0].dt, window_size=parts[0].window_size,
                                   scenes=[scene for part in parts for scene in part.scenes], **values)


def _pad(episodes: InteractionEpisodes, n_agents: int, n_steps: int) -> InteractionEpisodes:
    """Pad agent slots (inactive) and time (hold the last position, invalid)."""
    extra_agents = n_agents - episodes.num_agents
    extra_steps = n_steps - episodes.num_steps
    if extra_agents == 0 and extra_steps == 0:
        return episodes

    def pad_agents(tensor: torch.Tensor, agent_dim: int, value) -> torch.Tensor:
        if extra_agents == 0:
            return tensor
        shape = list(tensor.shape)
        shape[agent_dim] = extra_agents
        return torch.cat([tensor, torch.full(shape, value, dtype=tensor.dtype, device=tensor.device)], dim=agent_dim)

    positions = pad_agents(episodes.positions, 2, 0)
    valid = pad_agents(episodes.valid, 2, False)
    if extra_steps:
        positions = torch.cat([positions, positions[:, -1:].expand(-1, extra_steps, -1, -1)], dim=1)
        valid = torch.cat([valid, torch.zeros_like(valid[:, :1]).expand(-1, extra_steps, -1)], dim=1)
    return InteractionEpisodes(
        starts=pad_agents(episodes.starts, 1, 0), goals=pad_agents(episodes.goals, 1, 0),
        headings=pad_agents(episodes.headings, 1, 0), v_pref=pad_agents(episodes.v_pref, 1, 0),
        radii=pad_agents(episodes.radii, 1, 0), active=pad_agents(episodes.active, 1, False),
        positions=positions, valid=valid, arrival_steps=pad_agents(episodes.arrival_steps, 1, 0),
        dt=episodes.dt, window_size=episodes.window_size, window_centers=episodes.window_centers,
        start_times=episodes.start_times, person_ids=pad_agents(episodes.person_ids, 1, -1),
        scenes=list(episodes.scenes),
    )


#: Why a seed pair yields no episode, in the order the rules are checked: rule -> (what it says,
#: the options that set it). Every seed counts once, under the first rule that rejects it.
REJECTION_RULES: dict[str, tuple[str, tuple[str, ...]]] = {
    "interaction_distance": ("the pair never comes closer than interaction_distance", ("interaction_distance",)),
    "crowded": ("more than max_agents people come closer than ignore_distance", ("max_agents", "ignore_distance")),
    "outside_window": ("the pair is not inside the window at its closest approach", ("window_size",)),
    "late_entry": ("someone comes closer than ignore_distance to a participant but was not inside from the start",
                   ("ignore_distance",)),
    "too_few": ("fewer than min_agents participants", ("min_agents",)),
    "outlasts_span": ("a participant stays inside more than 30 s after the pair's tracks end", ()),
    "reentry": ("a participant leaves the window and comes back before the episode ends", ()),
    "duplicate": ("the same participants as an episode kept before", ()),
    "min_duration": ("a participant is inside for less than min_duration (or a single frame)", ("min_duration",)),
    "min_travel": ("a participant travels less than min_travel from start to goal", ("min_travel",)),
    "static": ("a participant's mean speed is below static_speed", ("static_speed",)),
    "walking_together": ("a pair walks together (closer than group_distance and more alike in velocity than "
                         "group_velocity_difference)", ("group_distance", "group_velocity_difference")),
    "max_episodes": ("beyond max_episodes", ("max_episodes",)),
}

#: The options of :func:`extract_interactions` that :func:`validate_interaction_options` checks, with defaults.
_DEFAULTS: dict[str, Any] = dict(
    window_size=3.5, dt=0.4, min_agents=2, max_agents=3, interaction_distance=2.0, ignore_distance=2.0,
    static_speed=0.3, group_distance=1.5, group_velocity_difference=0.4, min_duration=2.0, min_travel=1.5,
    v_pref_quantile=0.9, radius=0.3, max_episodes=None, verbose=False,
)
_POSITIVE = ("window_size", "dt", "radius")
_OFF_WHEN_ZERO = ("ignore_distance", "static_speed", "group_distance", "group_velocity_difference", "min_duration",
                  "min_travel")
_UNITS = dict(window_size="m", dt="s", interaction_distance="m", ignore_distance="m", static_speed="m/s",
              group_distance="m", group_velocity_difference="m/s", min_duration="s", min_travel="m", radius="m")


def validate_interaction_options(options: Mapping[str, Any], *, key_prefix: str = "",
                                 error: type[Exception] = ValueError) -> dict[str, Any]:
    """Check options of :func:`extract_interactions` and fill in the defaults of the others.

    Args:
        options: any of the keywords of :func:`extract_interactions` but ``recordings``,
            ``scene_names``, ``dtype`` and ``return_report``.
        key_prefix: put before each option's name in the messages (an eval recipe passes
            ``"interactions."``, so that the message names the recipe key to set).
        error: the exception type to raise (an eval recipe passes its ``RecipeError``).

    Returns:
        Every option, ``None`` kept where it means *off* (or *no limit*).

    Raises:
        error: the given exception type, naming the option and the fix: an unknown option, a wrong
            type (a bool where a number belongs, a float where an int belongs), a value out of range.
    """
    def name(option: str) -> str:
        return f"{key_prefix}{option}" if key_prefix else f"extract_interactions: {option}"

    unknown = sorted(set(options) - set(_DEFAULTS))
    if unknown:
        raise error(f"{name(unknown[0])}: unknown option; the options are {sorted(_DEFAULTS)}")
    values = {**_DEFAULTS, **options}
    for option in ("min_agents", "max_agents", "max_episodes"):
        value = values[option]
        if option == "max_episodes" and value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise error(f"{name(option)} must be an int, got {value!r}")
    for option in (*_POSITIVE, *_OFF_WHEN_ZERO, "interaction_distance", "v_pref_quantile"):
        value = values[option]
        if value is None and option in (*_OFF_WHEN_ZERO, "interaction_distance"):
            continue
        numeric = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
        if not (numeric and math.isfinite(value)):
            raise error(f"{name(option)} must be a finite number, got {value!r}")
    for option in _POSITIVE:
        if not values[option] > 0:
            raise error(f"{name(option)} must be > 0 {_UNITS[option]}, got {values[option]!r}")
    for option in _OFF_WHEN_ZERO:
        if values[option] is not None and values[option] < 0:
            raise error(f"{name(option)} must be >= 0 {_UNITS[option]} (0 or null: the rule is off), "
                        f"got {values[option]!r}")
    if values["interaction_distance"] is not None and not values["interaction_distance"] > 0:
        raise error(f"{name('interaction_distance')} must be > 0 m (null: every pair seen together is a seed), "
                    f"got {values['interaction_distance']!r}")
    if not 2 <= values["min_agents"] <= values["max_agents"]:
        raise error(f"{name('min_agents')} and {key_prefix}max_agents: need 2 <= min_agents <= max_agents, got "
                    f"{values['min_agents']} and {values['max_agents']}")
    if not 0.0 < values["v_pref_quantile"] <= 1.0:
        raise error(f"{name('v_pref_quantile')} must be in (0, 1], got {values['v_pref_quantile']!r}")
    if values["max_episodes"] is not None and values["max_episodes"] < 0:
        raise error(f"{name('max_episodes')} must be >= 0 or null (all), got {values['max_episodes']!r}")
    if not isinstance(values["verbose"], (bool, np.bool_)):
        raise error(f"{name('verbose')} must be true or false, got {values['verbose']!r}")
    return values


@dataclass
class ExtractionReport:
    """How the rules of :func:`extract_interactions` fared, one entry per recording searched.

    Attributes:
        scenes: the scene name of each recording.
        sources: the file of each recording.
        pairs: pairs of people seen at the same time (each a potential seed).
        seeds: pairs closer than ``interaction_distance`` at some time: the candidates.
        rejected: per recording, rule of :data:`REJECTION_RULES` -> how many pairs it rejected
            (``"interaction_distance"``: pairs seen together that are no seed).
        episodes: episodes kept per recording.
        options: the options of the extraction (``None``: that rule is off).
    """

    scenes: list[str]
    sources: list[str]
    pairs: list[int]
    seeds: list[int]
    rejected: list[dict[str, int]]
    episodes: list[int]
    options: dict[str, Any]

    def totals(self) -> dict[str, int]:
        """Rule -> pairs it rejected over all recordings, in :data:`REJECTION_RULES` order (zeros left out)."""
        totals = {rule: sum(counts.get(rule, 0) for counts in self.rejected) for rule in REJECTION_RULES}
        return {rule: count for rule, count in totals.items() if count}

    def line(self, index: int) -> str:
        """One recording's counts, e.g. ``zara1 (crowds_zara01.txt): 5 episodes from 250 seeds ...``."""
        counts = {rule: n for rule, n in self.rejected[index].items() if n and rule != "interaction_distance"}
        rejected = ", ".join(f"{rule} {n}" for rule, n in sorted(counts.items(), key=lambda item: -item[1]))
        n_episodes = self.episodes[index]
        return (f"{self.scenes[index]} ({Path(self.sources[index]).name}): {n_episodes} "
                f"episode{'' if n_episodes == 1 else 's'} from "
                f"{self.seeds[index]} seed pairs (of {self.pairs[index]} pairs seen together); rejected: "
                f"{rejected or 'none'}")

    def explain(self, key_prefix: str = "") -> str:
        """Which rule rejected most and how to relax it (the message of an extraction that found nothing).

        Args:
            key_prefix: put before the options' names (``"interactions."`` in an eval recipe).
        """
        totals = self.totals()
        n_pairs, n_seeds = sum(self.pairs), sum(self.seeds)
        if n_seeds == 0:
            return (f"no pair of the {n_pairs} seen together comes closer than {key_prefix}interaction_distance="
                    f"{self.options['interaction_distance']} m; {self._relax('interaction_distance', key_prefix)}")
        seed_rules = {rule: count for rule, count in totals.items() if rule != "interaction_distance"}
        ranked = sorted(seed_rules.items(), key=lambda item: -item[1])
        rule, count = ranked[0]
        text = (f"of {n_seeds} seed pairs (closer than {self.options['interaction_distance']} m), {count} "
                f"{'was' if count == 1 else 'were'} rejected "
                f"by '{rule}' ({REJECTION_RULES[rule][0]}): {self._relax(rule, key_prefix)}")
        if not REJECTION_RULES[rule][1]:
            relaxable = [(other, n) for other, n in ranked if REJECTION_RULES[other][1]]
            if relaxable:
                other, n = relaxable[0]
                text += f"; next, {n} by '{other}' ({REJECTION_RULES[other][0]}): {self._relax(other, key_prefix)}"
        # the candidates that got furthest were stopped by the last rule checked that rejected any
        last = [other for other in REJECTION_RULES
                if seed_rules.get(other) and other not in ("duplicate", "max_episodes")]
        if last and last[-1] != rule:
            other = last[-1]
            text += (f"; the last rule to reject any, after they passed the others, is '{other}' "
                     f"({seed_rules[other]}, {REJECTION_RULES[other][0]}): {self._relax(other, key_prefix)}")
        counts = ", ".join(f"{rule} {count}" for rule, count in ranked)
        return f"{text}. All rejections: {counts}. Set {key_prefix}verbose=true for the counts of each recording."

    def _relax(self, rule: str, key_prefix: str) -> str:
        def now(option: str) -> str:
            value = self.options[option]
            unit = _UNITS.get(option, "")
            return f"{key_prefix}{option} (now {value}{' ' + unit if unit and value is not None else ''})"

        hints = {
            "interaction_distance": f"raise {now('interaction_distance')}; null makes every pair seen together a seed",
            "crowded": f"raise {now('max_agents')} or lower {now('ignore_distance')}; ignore_distance 0 or null "
                       "leaves only the seed pair",
            "outside_window": f"raise {now('window_size')} to at least interaction_distance",
            "late_entry": f"lower {now('ignore_distance')}; 0 or null leaves only the seed pair",
            "too_few": f"lower {now('min_agents')}; 2 is the least",
            "min_duration": f"lower {now('min_duration')}; 0 or null switches the rule off",
            "min_travel": f"lower {now('min_travel')}; 0 or null switches the rule off",
            "static": f"lower {now('static_speed')}; 0 or null switches the rule off",
            "walking_together": f"lower {now('group_distance')} or {now('group_velocity_difference')}; 0 or null "
                                "switches the rule off",
            "max_episodes": f"raise {now('max_episodes')}; null keeps all",
        }
        return hints.get(rule, "a replay needs this condition, no option relaxes it")


def extract_interactions(
    recordings: Trajectories | Sequence[Trajectories],
    *,
    window_size: float = 3.5,
    dt: float = 0.4,
    min_agents: int = 2,
    max_agents: int = 3,
    interaction_distance: float | None = 2.0,
    ignore_distance: float | None = 2.0,
    static_speed: float | None = 0.3,
    group_distance: float | None = 1.5,
    group_velocity_difference: float | None = 0.4,
    min_duration: float | None = 2.0,
    min_travel: float | None = 1.5,
    v_pref_quantile: float = 0.9,
    radius: float = 0.3,
    max_episodes: int | None = None,
    scene_names: Sequence[str] | None = None,
    dtype: torch.dtype = torch.float32,
    verbose: bool = False,
    return_report: bool = False,
) -> InteractionEpisodes | tuple[InteractionEpisodes, ExtractionReport]:
    """Find 2–3-person interaction episodes inside a square window (see the module docstring).

    ``0`` or ``None`` switches a rule off where the argument says so.

    Args:
        recordings: one or more recordings from :func:`~torchrl_crowd.data.load_trajectories`.
        window_size: side ``W`` of the square window (m).
        dt: step of the output (s); every recording is linearly resampled to it.
        min_agents: fewest participants of an episode (>= 2).
        max_agents: most participants of an episode (also the number of agent slots ``A``).
        interaction_distance: a seed pair's closest centre-to-centre approach must be below (m);
            ``None``: every pair seen at the same time is a seed.
        ignore_distance: people inside the window who come closer than this (m) to a participant
            become participants (and must be inside from the start); people who stay farther
            are left out of the episode. ``0`` / ``None``: the seed pair are the only participants.
        static_speed: participants whose mean speed in the episode is below are static (m/s);
            ``0`` / ``None``: off.
        group_distance: a pair whose mean distance is below this (m) and whose mean velocity
            difference is below ``group_velocity_difference`` walks together; such episodes are
            excluded. ``0`` / ``None`` (here or in ``group_velocity_difference``): off.
        group_velocity_difference: see ``group_distance`` (m/s).
        min_duration: each participant must be inside the window at least this long (s), and at
            least one step; ``0`` / ``None``: one step suffices.
        min_travel: each participant's start-to-goal distance must be at least this (m); ``0`` /
            ``None``: off.
        v_pref_quantile: quantile of a person's step speeds used as its ``v_pref`` (in ``(0, 1]``).
        radius: disc radius given to every person (m).
        max_episodes: keep at most this many episodes (in the order found), ``None`` for all.
        scene_names: a name per recording (default: the file stem of ``Trajectories.source``).
        dtype: float dtype of the outputs.
        verbose: print, per recording, how many seed pairs each rule rejected.
        return_report: also return the :class:`ExtractionReport`.

    Returns:
        :class:`InteractionEpisodes` with ``E >= 0`` episodes, ``A = max_agents`` slots; with
        ``return_report``, ``(episodes, report)``.

    Raises:
        ValueError: an option of the wrong type or out of range (see
            :func:`validate_interaction_options`), or ``scene_names`` of the wrong length.
    """
    if isinstance(recordings, Trajectories):
        recordings = [recordings]
    recordings = list(recordings)
    if not recordings:
        raise ValueError("extract_interactions: no recordings given")
    options = validate_interaction_options(dict(
        window_size=window_size, dt=dt, min_agents=min_agents, max_agents=max_agents,
        interaction_distance=interaction_distance, ignore_distance=ignore_distance, static_speed=static_speed,
        group_distance=group_distance, group_velocity_difference=group_velocity_difference,
        min_duration=min_duration, min_travel=min_travel, v_pref_quantile=v_pref_quantile, radius=radius,
        max_episodes=max_episodes, verbose=verbose))
    if scene_names is None:
        scene_names = [_stem(recording.source) for recording in recordings]
    if len(scene_names) != len(recordings):
        raise ValueError(f"extract_interactions: {len(scene_names)} scene_names for {len(recordings)} recordings")

    def off_as_zero(option: str) -> float:
        return float(options[option] or 0.0)

    together = off_as_zero("group_distance") > 0 and off_as_zero("group_velocity_difference") > 0
    params = dict(window_size=float(window_size), min_agents=int(min_agents), max_agents=int(max_agents),
                  interaction_distance=math.inf if interaction_distance is None else float(interaction_distance),
                  ignore_distance=off_as_zero("ignore_distance"), static_speed=off_as_zero("static_speed"),
                  group_distance=off_as_zero("group_distance") if together else 0.0,
                  group_velocity_difference=off_as_zero("group_velocity_difference") if together else 0.0,
                  min_steps=int(math.ceil(off_as_zero("min_duration") / dt - 1e-9)),
                  min_travel=off_as_zero("min_travel"),
                  v_pref_quantile=float(v_pref_quantile), span_margin=int(math.ceil(30.0 / dt)))
    found: list[dict] = []
    report = ExtractionReport([], [], [], [], [], [], {key: options[key] for key in _DEFAULTS if key != "verbose"})
    for recording, scene in zip(recordings, scene_names):
        if max_episodes is not None and len(found) >= max_episodes:
            break
        episodes, rejected, n_pairs, n_seeds = _episodes_of_recording(recording.resample(dt), scene, params)
        if max_episodes is not None and len(found) + len(episodes) > max_episodes:
            rejected["max_episodes"] = len(found) + len(episodes) - max_episodes
            episodes = episodes[:max_episodes - len(found)]
        found.extend(episodes)
        for field_name, value in (("scenes", scene), ("sources", recording.source), ("pairs", n_pairs),
                                  ("seeds", n_seeds), ("rejected", rejected), ("episodes", len(episodes))):
            getattr(report, field_name).append(value)
        if verbose:
            print(f"extract_interactions: {report.line(len(report.scenes) - 1)}", flush=True)
    result = _assemble(found, max_agents, dt, window_size, radius, dtype)
    if verbose:
        print(f"extract_interactions: {result.summary()}", flush=True)
    return (result, report) if return_report else result


# ---------------------------------------------------------------------------------------------

def _stem(source: str) -> str:
    name = source.replace("\\", "/").rsplit("/", 1)[-1]
    return name.rsplit(".", 1)[0] if "." in name else name


def _closest_pairs(positions: np.ndarray, present: np.ndarray, max_distance: float):
    """Pairs (i < j) whose centres come closer than ``max_distance``, sorted by that distance.

    Returns ``(i, j, frame_of_closest_approach, distance, pairs seen together)``.
    """
    co_present = present.T.astype(np.float32) @ present.astype(np.float32)
    i_index, j_index = np.nonzero(np.triu(co_present > 0, k=1))
    if i_index.size == 0:
        return (np.zeros(0, np.int64),) * 3 + (np.zeros(0), 0)
    best_distance = np.full(i_index.size, np.inf)
    best_frame = np.zeros(i_index.size, dtype=np.int64)
    chunk = max(1, 4_000_000 // max(1, positions.shape[0]))
    for start in range(0, i_index.size, chunk):  # bounded memory, not a per-pair loop
        ii, jj = i_index[start:start + chunk], j_index[start:start + chunk]
        distance = np.linalg.norm(positions[:, ii] - positions[:, jj], axis=-1)
        distance = np.where(present[:, ii] & present[:, jj], distance, np.inf)
        best_frame[start:start + chunk] = distance.argmin(0)
        best_distance[start:start + chunk] = distance.min(0)
    keep = best_distance < max_distance
    order = np.argsort(best_distance[keep], kind="stable")
    return (i_index[keep][order], j_index[keep][order], best_frame[keep][order], best_distance[keep][order],
            int(i_index.size))


def _run_around(inside: np.ndarray, frame: int) -> tuple[int, int]:
    """First and last frame of the unbroken ``True`` run of a 1-D mask that contains ``frame``."""
    outside_before = np.flatnonzero(~inside[:frame])
    outside_after = np.flatnonzero(~inside[frame:])
    first = int(outside_before[-1]) + 1 if outside_before.size else 0
    last = frame + int(outside_after[0]) - 1 if outside_after.size else inside.size - 1
    return first, last


def _episodes_of_recording(recording: Trajectories, scene: str,
                           params: dict) -> tuple[list[dict], dict[str, int], int, int]:
    """``(episodes, rule -> rejected seeds, pairs seen together, seeds)`` of one recording."""
    positions = recording.positions.double().numpy()
    present = recording.present.numpy()
    half = params["window_size"] / 2
    seeds_i, seeds_j, seed_frames, _, n_pairs = _closest_pairs(positions, present, params["interaction_distance"])
    seen_participants: set[frozenset] = set()
    episodes = []
    rejected = {rule: 0 for rule in REJECTION_RULES}
    rejected["interaction_distance"] = n_pairs - len(seeds_i)
    for i, j, frame in zip(seeds_i.tolist(), seeds_j.tolist(), seed_frames.tolist()):
        # Cheap necessary test first (dense scenes reject most seeds here): people inside the
        # window and close to a seed at the closest approach would all have to be participants.
        center = 0.5 * (positions[frame, i] + positions[frame, j])
        now = np.nan_to_num(positions[frame], nan=np.inf)
        close_now = present[frame] & (np.abs(now - center).max(-1) <= half) & (
            np.minimum(np.linalg.norm(now - positions[frame, i], axis=-1),
                       np.linalg.norm(now - positions[frame, j], axis=-1)) < params["ignore_distance"])
        close_now[[i, j]] = True
        if close_now.sum() > params["max_agents"]:
            rejected["crowded"] += 1
            continue
        # Work on a span of frames around the seeds only: no episode outlasts the seeds' tracks
        # by more than ``span_margin`` steps (30 s), and this keeps the search linear in the recording.
        seed_frames_present = np.flatnonzero(present[:, i] | present[:, j])
        span_first = int(seed_frames_present[0])  # the episode cannot start before both seeds are in
        span_last = min(present.shape[0] - 1, int(seed_frames_present[-1]) + params["span_margin"])
        people = np.flatnonzero(present[span_first:span_last + 1].any(0))
        local_positions = positions[span_first:span_last + 1][:, people]
        inside = present[span_first:span_last + 1][:, people] & (
            np.abs(np.nan_to_num(local_positions, nan=np.inf) - center).max(-1) <= half)
        local_frame = frame - span_first
        local_i, local_j = np.searchsorted(people, i), np.searchsorted(people, j)
        if not (inside[local_frame, local_i] and inside[local_frame, local_j]):
            rejected["outside_window"] += 1
            continue
        first_i, _ = _run_around(inside[:, local_i], local_frame)
        first_j, _ = _run_around(inside[:, local_j], local_frame)
        start = max(first_i, first_j)
        # Grow the participant set: everybody who, while inside the window, comes within
        # ``ignore_distance`` of a participant during the episode. People farther away are too
        # far to matter and are left out of the replay.
        local_participants = np.array([local_i, local_j])
        verdict = None
        for _ in range(params["max_agents"]):
            lasts = np.array([_run_around(inside[:, p], start)[1] for p in local_participants])
            end = int(lasts.max())
            window_positions = np.nan_to_num(local_positions[start:end + 1], nan=1e9)
            to_participants = np.linalg.norm(
                window_positions[:, :, None] - window_positions[:, None, local_participants], axis=-1).min(-1)
            near = (inside[start:end + 1] & (to_participants < params["ignore_distance"])).any(0)
            near[local_participants] = False
            newcomers = np.flatnonzero(near)
            if newcomers.size == 0:
                break
            local_participants = np.concatenate([local_participants, newcomers])
            if local_participants.size > params["max_agents"]:
                verdict = "crowded"
                break
            if not inside[start, newcomers].all():
                verdict = "late_entry"
                break
        else:
            verdict = "crowded"
        if verdict is None and local_participants.size < params["min_agents"]:
            verdict = "too_few"
        if verdict is None and end == inside.shape[0] - 1 and span_last < present.shape[0] - 1:
            verdict = "outlasts_span"
        # a participant who leaves and comes back would be missing from the replay meanwhile
        if verdict is None and any(inside[last + 1:end + 1, p].any() for p, last in zip(local_participants, lasts)):
            verdict = "reentry"
        if verdict is not None:
            rejected[verdict] += 1
            continue
        order = np.argsort(local_participants)
        local_participants, lasts = local_participants[order], lasts[order]
        participants = people[local_participants]
        start, lasts = start + span_first, lasts + span_first
        key = frozenset(participants.tolist())
        if key in seen_participants:
            rejected["duplicate"] += 1
            continue
        episode = _describe(positions, participants, start, lasts, center, recording, scene, params)
        if isinstance(episode, str):
            rejected[episode] += 1
        else:
            seen_participants.add(key)
            episodes.append(episode)
    return episodes, rejected, n_pairs, len(seeds_i)


def _describe(positions, participants, start, lasts, center, recording, scene, params) -> dict | str:
    """Per-participant quantities of one candidate, or the rule (a key of REJECTION_RULES) that rejects it."""
    dt = recording.dt
    tracks, speeds, velocities = [], [], []
    for person, last in zip(participants, lasts):
        track = positions[start:last + 1, person] - center
        if track.shape[0] - 1 < max(1, params["min_steps"]):
            return "min_duration"
        if np.linalg.norm(track[-1] - track[0]) < params["min_travel"]:
            return "min_travel"
        step_velocity = np.diff(track, axis=0) / dt
        step_speed = np.linalg.norm(step_velocity, axis=-1)
        if step_speed.mean() < params["static_speed"]:
            return "static"
        tracks.append(track)
        speeds.append(step_speed)
        velocities.append(step_velocity)
    # pairs walking together, judged while both are inside
    for a in range(len(tracks)):
        for b in range(a + 1, len(tracks)):
            overlap = min(len(velocities[a]), len(velocities[b]))
            distance = np.linalg.norm(tracks[a][:overlap] - tracks[b][:overlap], axis=-1).mean()
            velocity_gap = np.linalg.norm(velocities[a][:overlap] - velocities[b][:overlap], axis=-1).mean()
            if distance < params["group_distance"] and velocity_gap < params["group_velocity_difference"]:
                return "walking_together"
    headings = []
    for track, velocity in zip(tracks, velocities):
        first_move = velocity[np.linalg.norm(velocity, axis=-1) > 1e-6]
        direction = first_move[0] if len(first_move) else track[-1] - track[0]
        headings.append(math.atan2(direction[1], direction[0]))
    return dict(
        tracks=tracks,
        headings=headings,
        v_pref=[float(np.quantile(speed, params["v_pref_quantile"])) for speed in speeds],
        person_ids=[int(recording.person_ids[p]) for p in participants],
        center=center,
        start_time=float(recording.times[start]),
        scene=scene,
    )


def _assemble(found: list[dict], n_agents: int, dt: float, window_size: float, radius: float,
              dtype: torch.dtype) -> InteractionEpisodes:
    n_episodes = len(found)
    n_steps = max((len(track) for episode in found for track in episode["tracks"]), default=1)
    positions = np.zeros((n_episodes, n_steps, n_agents, 2))
    valid = np.zeros((n_episodes, n_steps, n_agents), dtype=bool)
    active = np.zeros((n_episodes, n_agents), dtype=bool)
    arrival = np.zeros((n_episodes, n_agents), dtype=np.int64)
    headings = np.zeros((n_episodes, n_agents))
    v_pref = np.zeros((n_episodes, n_agents))
    person_ids = np.full((n_episodes, n_agents), -1, dtype=np.int64)
    centers = np.zeros((n_episodes, 2))
    start_times = np.zeros(n_episodes)
    for e, episode in enumerate(found):
        for a, track in enumerate(episode["tracks"]):
            length = len(track)
            positions[e, :length, a] = track
            positions[e, length:, a] = track[-1]  # held at the goal after arrival
            valid[e, :length, a] = True
            active[e, a] = True
            arrival[e, a] = length - 1
            headings[e, a] = episode["headings"][a]
            v_pref[e, a] = episode["v_pref"][a]
            person_ids[e, a] = episode["person_ids"][a]
        centers[e] = episode["center"]
        start_times[e] = episode["start_time"]
    positions_t = torch.as_tensor(positions, dtype=dtype)
    active_t = torch.as_tensor(active)
    arrival_t = torch.as_tensor(arrival)
    goals = positions_t.gather(1, arrival_t.view(n_episodes, 1, n_agents, 1).expand(-1, 1, -1, 2)).squeeze(1)
    return InteractionEpisodes(
        starts=positions_t[:, 0].clone(),
        goals=goals,
        headings=torch.as_tensor(headings, dtype=dtype),
        v_pref=torch.as_tensor(v_pref, dtype=dtype),
        radii=torch.full((n_episodes, n_agents), radius, dtype=dtype),  # padding too: the env needs a valid disc
        active=active_t,
        positions=positions_t,
        valid=torch.as_tensor(valid),
        arrival_steps=arrival_t,
        dt=float(dt),
        window_size=float(window_size),
        window_centers=torch.as_tensor(centers, dtype=dtype),
        start_times=torch.as_tensor(start_times, dtype=torch.float64),
        person_ids=torch.as_tensor(person_ids),
        scenes=[episode["scene"] for episode in found],
    )
