"""Load real pedestrian trajectories (metres, seconds) from common text formats.

Three formats are read into one dense container, :class:`Trajectories`:

* ``"sgan"`` — the Social-GAN / Trajectron++ pre-processed ETH/UCY files: one observation per
  line, ``frame_id ped_id x y`` (TAB or spaces), metres. A step of 10 frame ids is 0.4 s
  (25 frame ids per second) except for ``biwi_eth*`` files, which were re-sampled onto ids 10
  apart although the original annotation has 15 ids per second: their rows are 0.667 s apart
  (with 0.4 s the ETH walkers would move at 2.3 m/s instead of the real 1.4 m/s).
* ``"eth_obsmat"`` — the original ETH ``obsmat.txt``: ``frame pid pos_x pos_z pos_y v_x v_z v_y``
  (``pos_z``, ``v_z`` unused). The annotation is at 2.5 Hz, so the frame-id step between two
  annotated rows (6 for seq_eth, 10 for seq_hotel) is 0.4 s unless ``frame_rate`` says otherwise.
* ``"csv"`` — any delimited file with a numeric person id, a frame id *or* a time stamp, and
  x / y; the column mapping, the frame rate and the length unit are arguments.

The output is a dense ``[T, P, 2]`` tensor over a uniform time grid with a presence mask, the
layout the interaction extractor and the metrics work on.

The grid step is found from the data, at any frame rate (29.97, 59.94, 24, 15 fps ...): the most
common step between two rows of one person, in frame ids when the file has them (exact), in
seconds otherwise, refined by a least-squares fit over the whole file when time stamps were
printed with few decimals. A time stamp may lie up to :data:`GRID_TOLERANCE` of a step off the
grid; farther off, the file is refused with its line, the value and the grid.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np
import torch

__all__ = ["Trajectories", "load_trajectories", "validate_loader_options", "SGAN_FRAME_RATE", "BIWI_ETH_FRAME_RATE",
           "OBSMAT_ANNOTATION_DT", "GRID_TOLERANCE", "MAX_GRID_ROWS_PER_STAMP", "FORMATS"]

#: Frame ids per second in the Social-GAN pre-processed files (10 ids = 0.4 s).
SGAN_FRAME_RATE = 25.0
#: Frame ids per second of ``biwi_eth*`` in the Social-GAN files (10 ids = 0.667 s; the known defect).
BIWI_ETH_FRAME_RATE = 15.0
#: Seconds between two annotated rows of an ETH ``obsmat.txt`` (annotation at 2.5 Hz).
OBSMAT_ANNOTATION_DT = 0.4

#: Largest distance of a time stamp from the file's time grid, in steps (printed time stamps are rounded).
GRID_TOLERANCE = 0.05
#: A grid may hold at most this many rows per distinct time stamp (plus 1000): more means a stray time.
MAX_GRID_ROWS_PER_STAMP = 10
#: The formats :func:`load_trajectories` reads.
FORMATS = ("sgan", "eth_obsmat", "csv")
_CSV_ROLES = ("id", "frame", "time", "x", "y")


@dataclass
class Trajectories:
    """Pedestrian tracks of one recording on a uniform time grid.

    Attributes:
        positions: ``[T, P, 2]`` float, metres, world frame of the recording; ``NaN`` where a person
            is not present.
        present: ``[T, P]`` bool, the person was observed at that grid time.
        times: ``[T]`` float, seconds (``frame_id / frame_rate`` of each grid row).
        person_ids: ``[P]`` int64, the ids used in the file.
        dt: seconds between two grid rows.
        source: the file the tracks were read from.
    """

    positions: torch.Tensor
    present: torch.Tensor
    times: torch.Tensor
    person_ids: torch.Tensor
    dt: float
    source: str

    @property
    def num_frames(self) -> int:
        return int(self.positions.shape[0])

    @property
    def num_people(self) -> int:
        return int(self.positions.shape[1])

    def velocities(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Finite-difference velocities between consecutive grid rows.

        Returns:
            ``(velocity [T-1, P, 2]`` in m/s, ``valid [T-1, P]`` bool — both rows present).
        """
        valid = self.present[1:] & self.present[:-1]
        velocity = (self.positions[1:] - self.positions[:-1]) / self.dt
        velocity = torch.where(valid.unsqueeze(-1), velocity, torch.zeros_like(velocity))
        return velocity, valid

    def mean_speeds(self) -> torch.Tensor:
        """Per-person mean walking speed (m/s) over consecutive observed rows, ``[P]``.

        ``NaN`` for a person seen in fewer than two consecutive rows.
        """
        velocity, valid = self.velocities()
        speed = velocity.norm(dim=-1)
        count = valid.sum(0)
        total = (speed * valid).sum(0)
        return torch.where(count > 0, total / count.clamp(min=1), torch.full_like(total, math.nan))

    def resample(self, dt: float) -> "Trajectories":
        """Linearly interpolate every track onto a grid of step ``dt`` seconds.

        A grid time gets a position only when the two original rows around it are both present,
        so gaps in a track stay gaps.

        Args:
            dt: the new step in seconds (> 0).

        Returns:
            A new :class:`Trajectories` with ``dt`` as its step.
        """
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"resample: dt must be a positive finite number of seconds, got {dt}")
        if abs(dt - self.dt) < 1e-9:
            return self
        t0, t1 = float(self.times[0]), float(self.times[-1])
        n_new = int(math.floor((t1 - t0) / dt + 1e-6)) + 1
        new_times = t0 + dt * torch.arange(n_new, dtype=torch.float64)
        # fractional index into the old grid
        frac_index = (new_times - t0) / self.dt
        lower = frac_index.floor().long().clamp(max=self.num_frames - 1)
        upper = (lower + 1).clamp(max=self.num_frames - 1)
        weight = (frac_index - lower.double()).to(self.positions.dtype).view(-1, 1, 1)
        pos_lo, pos_hi = self.positions[lower], self.positions[upper]
        on_row = (frac_index - lower.double()).abs() < 1e-6
        present = self.present[lower] & (self.present[upper] | on_row.view(-1, 1))
        pos_hi = torch.where(on_row.view(-1, 1, 1), pos_lo, pos_hi)
        positions = pos_lo + weight * (pos_hi - pos_lo)
        positions = torch.where(present.unsqueeze(-1), positions, torch.full_like(positions, math.nan))
        return Trajectories(positions, present, new_times.to(self.times.dtype), self.person_ids, float(dt), self.source)


def load_trajectories(
    path: str | Path,
    format: str = "sgan",
    *,
    frame_rate: float | None = None,
    columns: Mapping[str, str | int] | None = None,
    delimiter: str | None = None,
    length_unit: float = 1.0,
    dtype: torch.dtype = torch.float32,
) -> Trajectories:
    """Read one recording of pedestrian trajectories.

    Tracks of any length at any constant frame rate load: the grid step is found from the data
    (see the module docstring), never rounded.

    Args:
        path: the text file.
        format: ``"sgan"`` (``frame ped x y``), ``"eth_obsmat"`` (ETH ``obsmat.txt``) or ``"csv"``.
        frame_rate: frame ids per second. ``None`` picks the format's default: 25 for ``"sgan"``
            (15 for a file named ``biwi_eth*``, the 0.667 s fix), for ``"eth_obsmat"`` the most
            common frame-id step per 0.4 s (the 2.5 Hz annotation). Required for ``"csv"`` with a
            ``frame`` column; refused with a ``time`` column (its values are seconds already).
        columns: ``"csv"`` only — maps ``"id"``, ``"x"``, ``"y"`` and one of ``"frame"`` / ``"time"``
            to a header name or a 0-based column index (indices mean the file has no header).
            Default ``{"id": "id", "frame": "frame", "x": "x", "y": "y"}``.
        delimiter: ``"csv"`` only, one character; ``None`` sniffs it (comma, semicolon, TAB or space).
        length_unit: metres per file unit (e.g. 0.01 for centimetres); applied to x and y.
        dtype: float dtype of the positions.

    Returns:
        The tracks on a uniform grid (:class:`Trajectories`).

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: a bad option (see :func:`validate_loader_options`), a malformed row (the
            message names file and line), duplicated (frame, person) rows, a time stamp off the
            grid (file, line, value and grid), or a grid far longer than the file's distinct time
            stamps (a stray frame id; file and lines of the gap).
    """
    validate_loader_options(format, frame_rate=frame_rate, columns=columns, delimiter=delimiter,
                            length_unit=length_unit)
    path = Path(path)
    if path.is_dir():
        raise FileNotFoundError(f"load_trajectories: {str(path)!r} is a folder; give one trajectory file")
    if not path.is_file():
        raise FileNotFoundError(f"load_trajectories: no such file {str(path)!r}")

    if format == "sgan":
        rows, lines = _read_numeric_rows(path, n_columns=4)
        stamps, ids, xy = rows[:, 0], rows[:, 1], rows[:, 2:4]
        if frame_rate is None:
            frame_rate = BIWI_ETH_FRAME_RATE if path.name.startswith("biwi_eth") else SGAN_FRAME_RATE
        kind = "frame"
    elif format == "eth_obsmat":
        rows, lines = _read_numeric_rows(path, n_columns=8)
        stamps, ids, xy = rows[:, 0], rows[:, 1], rows[:, [2, 4]]
        if frame_rate is None:
            frame_rate = _step_estimates(stamps, ids, str(path))[0] / OBSMAT_ANNOTATION_DT
        kind = "frame"
    else:
        ids, stamps, xy, lines, kind = _read_csv(path, columns, delimiter)
        if kind == "time":
            frame_rate = 1.0  # the stamps are seconds
    return _to_dense(ids, stamps, float(frame_rate), kind, xy * length_unit, lines, str(path), dtype)


def validate_loader_options(
    format: str = "sgan",
    *,
    frame_rate: float | None = None,
    columns: Mapping[str, str | int] | None = None,
    delimiter: str | None = None,
    length_unit: float = 1.0,
    key_prefix: str = "",
    error: type[Exception] = ValueError,
) -> None:
    """Check the options of :func:`load_trajectories` before any file is read.

    Args:
        format, frame_rate, columns, delimiter, length_unit: as in :func:`load_trajectories`.
        key_prefix: put before each option's name in the messages (an eval recipe passes ``"data."``,
            so that the message names the recipe key to set).
        error: the exception type to raise (an eval recipe passes its ``RecipeError``).

    Raises:
        error: the given exception type, naming the option, the value and the fix: an unknown format,
            a non-positive or non-numeric ``frame_rate`` / ``length_unit``, ``columns`` / ``delimiter``
            with a format other than ``"csv"``, a ``columns`` mapping that does not map ``id``, ``x``,
            ``y`` and exactly one of ``frame`` / ``time``, a ``frame`` column without ``frame_rate`` or
            a ``time`` column with one.
    """
    def name(option: str) -> str:
        return f"{key_prefix}{option}" if key_prefix else f"load_trajectories: {option}"

    if not isinstance(format, str) or format not in FORMATS:
        raise error(f"{name('format')}: unknown format {format!r}; choose one of {FORMATS}")
    if not _is_positive_number(length_unit):
        raise error(f"{name('length_unit')} must be a positive number of metres per file unit "
                    f"(1 for metres, 0.01 for centimetres), got {length_unit!r}")
    if frame_rate is not None and not _is_positive_number(frame_rate):
        raise error(f"{name('frame_rate')} must be a positive number of frame ids per second (e.g. 25, 29.97), "
                    f"or null for the format's default; got {frame_rate!r}")
    if format != "csv":
        for option, value in (("columns", columns), ("delimiter", delimiter)):
            if value is not None:
                raise error(f"{name(option)} applies to format 'csv' only, and the format is {format!r}; "
                            f"set {key_prefix}format=csv or drop {option}")
        return
    if delimiter is not None and not (isinstance(delimiter, str) and len(delimiter) == 1):
        raise error(f"{name('delimiter')} must be one character (',', ';', TAB, ' '), or null to detect it; "
                    f"got {delimiter!r}")
    if columns is not None:
        if not isinstance(columns, Mapping):
            raise error(f"{name('columns')} must map roles to header names or 0-based indices, e.g. "
                        f"{{id: ped, time: t, x: px, y: py}}; got {columns!r}")
        unknown = sorted(str(role) for role in columns if role not in _CSV_ROLES)
        if unknown:
            raise error(f"{name('columns')}: unknown role(s) {unknown}; the roles are id, x, y and frame or time")
        for role, value in columns.items():
            by_name = isinstance(value, str) and value.strip() != ""
            by_index = isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= 0
            if not (by_name or by_index):
                raise error(f"{name('columns')}.{role} must be a header name or a 0-based column index, got {value!r}")
        kinds = {isinstance(value, str) for value in columns.values()}
        if len(kinds) > 1:
            raise error(f"{name('columns')}: map every role by header name or every role by index, not a mix; "
                        f"got {dict(columns)}")
        missing = [role for role in ("id", "x", "y") if role not in columns]
        if missing:
            raise error(f"{name('columns')} must map {missing} too; got {dict(columns)}")
        if ("frame" in columns) == ("time" in columns):
            raise error(f"{name('columns')} must map exactly one of 'frame' (frame ids, with frame_rate) or 'time' "
                        f"(seconds); got {dict(columns)}")
    has_frames = "frame" in (columns if columns is not None else _DEFAULT_CSV_COLUMNS)
    if has_frames and frame_rate is None:
        raise error(f"{name('frame_rate')}: a csv 'frame' column needs the frame ids per second (e.g. "
                    f"{key_prefix}frame_rate=30), or map a 'time' column in seconds with {key_prefix}columns")
    if not has_frames and frame_rate is not None:
        raise error(f"{name('frame_rate')}={frame_rate!r} converts frame ids, but {key_prefix}columns maps a 'time' "
                    "column (seconds); drop frame_rate")


# ---------------------------------------------------------------------------------------------
# parsing

_DEFAULT_CSV_COLUMNS = {"id": "id", "frame": "frame", "x": "x", "y": "y"}


def _is_positive_number(value) -> bool:
    return (isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
            and math.isfinite(value) and value > 0)


def _hint(option: str) -> str:
    """How a user sets a loader option, as a keyword and as an eval-recipe key."""
    return f"{option}= (eval recipe: data.{option})"


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        line = path.read_bytes()[:error.start].count(b"\n") + 1
        raise ValueError(f"{path}:{line}: not UTF-8 text (byte {error.object[error.start]:#04x}); "
                         "is this a trajectory text file?") from None


def _read_numeric_rows(path: Path, n_columns: int) -> tuple[np.ndarray, np.ndarray]:
    """Whitespace-separated numeric rows and their 1-based line numbers; blank lines skipped.

    Returns:
        ``(values [N, n_columns]`` float64, ``lines [N]`` int64).
    """
    values: list[list[float]] = []
    line_numbers: list[int] = []
    for line_number, line in enumerate(_read_text(path).splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != n_columns:
            raise ValueError(
                f"{path}:{line_number}: expected {n_columns} whitespace-separated numbers, found "
                f"{len(fields)} fields ({line.strip()[:80]!r}); is this the right format?"
            )
        try:
            numbers = [float(field) for field in fields]
        except ValueError:
            raise ValueError(f"{path}:{line_number}: non-numeric field in {line.strip()[:80]!r}") from None
        if not all(math.isfinite(number) for number in numbers):
            raise ValueError(f"{path}:{line_number}: NaN or infinite value in {line.strip()[:80]!r}")
        values.append(numbers)
        line_numbers.append(line_number)
    if not values:
        raise ValueError(f"{path}: no observations in the file")
    return np.asarray(values, dtype=np.float64), np.asarray(line_numbers, dtype=np.int64)


def _read_csv(path: Path, columns, delimiter):
    """``(ids [N], stamps [N], xy [N, 2], lines [N], "frame" | "time")`` of a delimited file."""
    columns = dict(columns if columns is not None else _DEFAULT_CSV_COLUMNS)
    by_index = all(not isinstance(value, str) for value in columns.values())
    lines = _read_text(path).splitlines()
    if not any(line.strip() for line in lines):
        raise ValueError(f"{path}: no observations in the file")
    if delimiter is None:
        sample = "\n".join(line for line in lines[:20] if line.strip())
        try:
            delimiter = csv.Sniffer().sniff(sample, delimiters=",;\t ").delimiter
        except csv.Error:
            raise ValueError(f"{path}: cannot detect the delimiter; set {_hint('delimiter')}") from None
    reader = csv.reader(lines, delimiter=delimiter, skipinitialspace=True)
    first_line = 1
    if by_index:
        index = {role: int(value) for role, value in columns.items()}
    else:
        header = [name.strip() for name in next(reader)]
        first_line = 2
        missing = [name for name in columns.values() if name not in header]
        if missing:
            read_as = (f" (read with delimiter {delimiter!r}: is that the file's? set {_hint('delimiter')})"
                       if len(header) == 1 else "")
            raise ValueError(f"{path}:1: the header {header} lacks column(s) {missing}{read_as}; map the roles id, x, y "
                             f"and frame or time to its names with {_hint('columns')}, now {columns}")
        index = {role: header.index(name) for role, name in columns.items()}
    kind = "frame" if "frame" in index else "time"
    order = ("id", kind, "x", "y")
    values, line_numbers = [], []
    for line_number, fields in enumerate(reader, start=first_line):
        if not fields or all(not field.strip() for field in fields):
            continue
        try:
            numbers = [float(fields[index[role]]) for role in order]
        except IndexError:
            raise ValueError(f"{path}:{line_number}: {len(fields)} field(s) split by {delimiter!r}, too few for "
                             f"columns {columns}; check {_hint('columns')} and {_hint('delimiter')}") from None
        except ValueError:
            header_hint = (f"; columns mapped by index mean the file has no header: map them by header name with "
                           f"{_hint('columns')}" if by_index and line_number == 1 else "")
            raise ValueError(f"{path}:{line_number}: non-numeric field in "
                             f"{delimiter.join(fields)[:80]!r}{header_hint}") from None
        if not all(math.isfinite(number) for number in numbers):
            raise ValueError(f"{path}:{line_number}: NaN or infinite value in {delimiter.join(fields)[:80]!r}")
        values.append(numbers)
        line_numbers.append(line_number)
    if not values:
        raise ValueError(f"{path}: no observations in the file")
    rows = np.asarray(values, dtype=np.float64)
    return rows[:, 0], rows[:, 1], rows[:, 2:4], np.asarray(line_numbers, dtype=np.int64), kind


# ---------------------------------------------------------------------------------------------
# the time grid

def _step_estimates(stamps: np.ndarray, ids: np.ndarray, source: str) -> tuple[float, float]:
    """The most common step between consecutive rows of one person, in the stamps' unit.

    Steps within ``2 * GRID_TOLERANCE`` (relative) of each other count as one, so steps of
    time stamps printed with few decimals (0.033, 0.034 for 29.97 fps) are found together.

    Returns:
        ``(mode, mean)``: the most common exact step of that cluster, and the cluster's mean
        (accurate to the print precision over the number of steps: a person's steps add up to
        its last minus its first time stamp).
    """
    order = np.lexsort((stamps, ids))
    same_person = ids[order][1:] == ids[order][:-1]
    steps = np.diff(stamps[order])[same_person]
    steps = np.sort(steps[steps > 0])
    if steps.size == 0:
        raise ValueError(f"{source}: no person is seen at two different times, so the time step cannot be found")
    spread = 2 * GRID_TOLERANCE
    low = np.searchsorted(steps, steps * (1 - spread), side="left")
    high = np.searchsorted(steps, steps * (1 + spread), side="right")
    best = int(np.argmax(high - low))
    cluster = steps[low[best]:high[best]]
    values, counts = np.unique(cluster, return_counts=True)
    return float(values[np.argmax(counts)]), float(cluster.mean())


def _segments(unique_stamps: np.ndarray, stamps: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Split the time line at gaps longer than 1.5 steps: ``(segment_starts [S], segment_of_row [N])``."""
    breaks = np.flatnonzero(np.diff(unique_stamps) > 1.5 * step) + 1
    starts = unique_stamps[np.concatenate([[0], breaks])]
    return starts, np.searchsorted(starts, stamps, side="right") - 1


def _refine_step(offsets: np.ndarray, step: float) -> float:
    """Least-squares grid step of ``offsets`` (distances from their segment's start), grown in horizon.

    Fitting the nearby offsets first keeps the step accurate enough to count the steps of the far
    ones, however long the track.
    """
    horizon = 64.0
    for _ in range(64):
        near = offsets <= horizon * step
        in_steps = offsets[near] / step
        counts = np.rint(in_steps)
        fit = (counts > 0) & (np.abs(in_steps - counts) <= GRID_TOLERANCE)  # a stray row does not bend the grid
        if fit.any():
            step = float((counts[fit] * offsets[near][fit]).sum() / np.square(counts[fit]).sum())
        if near.all():
            break
        horizon *= 4.0
    return step


def _to_dense(ids: np.ndarray, stamps: np.ndarray, rate: float, kind: str, xy: np.ndarray, lines: np.ndarray,
              source: str, dtype: torch.dtype) -> Trajectories:
    """Scatter (id, stamp, xy) rows onto a uniform grid; ``stamps / rate`` are seconds.

    ``kind`` is ``"frame"`` (stamps are frame ids, ``rate`` ids per second) or ``"time"`` (seconds,
    ``rate`` 1).
    """
    def describe(stamp: float) -> str:
        return f"frame id {stamp:.10g} ({stamp / rate:.4f} s)" if kind == "frame" else f"time {stamp:.10g} s"

    unique_stamps = np.unique(stamps)
    if unique_stamps.size < 2:
        raise ValueError(f"{source}: all observations share one time stamp; nothing to walk")
    mode, mean = _step_estimates(stamps, ids, source)
    # After a stretch with nobody in view an annotation may restart with another phase (ETH seq_eth
    # does, by 3 or 5 frame ids): each such segment keeps its own grid and is shifted onto the
    # global one by less than a step, so speeds and relative timing inside a segment are exact.
    starts, segment = _segments(unique_stamps, stamps, mode)
    offsets = stamps - starts[segment]
    exact = np.abs(offsets / mode - np.rint(offsets / mode)) <= 1e-6
    if exact.mean() >= 0.9:
        step = mode  # frame ids (or times) exactly on a grid, but for a few strays: keep its step exactly
    else:
        step = _refine_step(offsets, mean)
        starts, segment = _segments(unique_stamps, stamps, step)
        offsets = stamps - starts[segment]
        step = _refine_step(offsets, step)
    step_text = f"{step:.10g} frame ids = {step / rate:.6g} s" if kind == "frame" else f"{step:.6g} s"

    in_steps = offsets / step
    counts = np.rint(in_steps)
    deviation = np.abs(in_steps - counts)
    off_grid = deviation > GRID_TOLERANCE
    if off_grid.any():
        bad = np.flatnonzero(off_grid)
        row = int(bad[np.argmin(lines[bad])])
        if bad.size <= max(1, stamps.size // 100):
            advice = "a mistyped time stamp? Fix that row"
        else:
            advice = "the file is not sampled at one rate: resample it onto a uniform step"
            if kind == "time":
                advice += (", or, if its times were printed with too few decimals, give frame ids with "
                           f"{_hint('frame_rate')} and a 'frame' entry in {_hint('columns')}")
        raise ValueError(
            f"{source}:{int(lines[row])}: {describe(stamps[row])} lies {deviation[row]:.2f} steps off this file's time "
            f"grid (step {step_text}, the most common step between two rows of one person; grid from "
            f"{describe(starts[segment[row]])}; tolerance {GRID_TOLERANCE} steps). {bad.size} of {stamps.size} rows "
            f"are off the grid: {advice}."
        )

    # a segment start within tolerance of the global grid sits on it; otherwise it moves to the next row
    first = (starts - unique_stamps[0]) / step
    first_index = np.where(np.abs(first - np.rint(first)) <= GRID_TOLERANCE, np.rint(first), np.ceil(first))
    grid_index = (first_index[segment] + counts).astype(np.int64)
    n_frames = int(grid_index.max()) + 1
    if n_frames > MAX_GRID_ROWS_PER_STAMP * unique_stamps.size + 1000:
        gaps = np.diff(unique_stamps)
        widest = int(np.argmax(gaps))
        before, after = unique_stamps[widest], unique_stamps[widest + 1]
        line_before, line_after = int(lines[stamps == before].min()), int(lines[stamps == after].min())
        raise ValueError(
            f"{source}: refusing a time grid of {n_frames:,} rows (step {step_text}) for {unique_stamps.size:,} "
            f"distinct time stamps. The widest gap, {gaps[widest] / step:,.0f} steps, lies between line {line_before} "
            f"({describe(before)}) and line {line_after} ({describe(after)}): a stray or mistyped time stamp? Fix or "
            "remove that row, or split the file at the gap."
        )
    person_ids, person_index = np.unique(ids, return_inverse=True)
    flat = grid_index * len(person_ids) + person_index
    cells, first_row, cell_count = np.unique(flat, return_index=True, return_counts=True)
    if cells.size != flat.size:
        duplicate = int(np.argmax(cell_count))
        rows = np.flatnonzero(flat == cells[duplicate])
        raise ValueError(
            f"{source}:{int(lines[rows].min())}: person {person_ids[person_index[first_row[duplicate]]]:g} has "
            f"{'two' if rows.size == 2 else rows.size} rows at {describe(stamps[rows[0]])} (lines {sorted(int(line) for line in lines[rows])}); "
            "remove the duplicate"
        )
    positions = np.full((n_frames, len(person_ids), 2), np.nan)
    positions[grid_index, person_index] = xy
    present = np.zeros((n_frames, len(person_ids)), dtype=bool)
    present[grid_index, person_index] = True
    grid_times = (unique_stamps[0] + step * np.arange(n_frames)) / rate
    return Trajectories(
        positions=torch.as_tensor(positions, dtype=dtype),
        present=torch.as_tensor(present),
        times=torch.as_tensor(grid_times, dtype=torch.float64),
        person_ids=torch.as_tensor(np.rint(person_ids).astype(np.int64)),
        dt=float(step / rate),
        source=source,
    )
