"""The model zoo's registry: trained crowds shipped inside the package, their names and model cards.

A zoo model is two files under ``torchrl_crowd/zoo/``:

* ``NAME.pt`` — only what :meth:`LearnedCrowd.load <torchrl_crowd.crowds.LearnedCrowd.load>` needs:
  the resolved recipe and the network weights (floating tensors in fp16 by default, loaded back
  as fp32), plus the iteration count. Optimizer states, the simulator state and the RNG states
  of a training checkpoint — needed only to resume training — are left out, which is most of a
  checkpoint's size.
* ``NAME.json`` — the model card: recipe name, scenario, crowd size, number of codes, seed,
  training frames, iterations and wall-clock, the training-time success window, the measured
  evaluation figures, the source checkpoint.

Names may be nested: ``"proposed_3c/circle_cross"`` is ``zoo/proposed_3c/circle_cross.pt``.

This module reads the zoo (names, cards, the docs tables) and depends only on the crowd layer.
Writing a model into it from a training run, and measuring its card's figures, needs the
checkpoints, recipes and evaluation: :func:`torchrl_crowd.zoo_export.export_to_zoo` and
:func:`torchrl_crowd.zoo_export.evaluate_for_card` (both names still import from here). The command
line is :mod:`torchrl_crowd._cli.zoo`::

    torchrl-crowd zoo export RUN_DIR NAME [--evaluate] [--episodes 500]
    torchrl-crowd zoo list
    torchrl-crowd zoo table [--write docs/zoo.md]

Example:
    >>> from torchrl_crowd.crowds import LearnedCrowd, list_zoo
    >>> names = list_zoo()                                    # e.g. ["proposed_3c/circle_cross", ...]
    >>> crowd = LearnedCrowd.load("proposed_3c/circle_cross")  # doctest: +SKIP
"""
from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import Any

import torch

from torchrl_crowd.crowds import learned

__all__ = ["list_zoo", "read_card", "update_card", "cards_table", "head_on_table", "write_table", "zoo_dir",
           "ZooError", "FORMAT"]

#: names that moved out of the registry, still importable from here: name -> module holding it
_MOVED = {"export_to_zoo": "torchrl_crowd.zoo_export", "evaluate_for_card": "torchrl_crowd.zoo_export",
          "main": "torchrl_crowd._cli.zoo"}

#: Format tag written into every zoo file.
FORMAT = "torchrl_crowd.zoo/1"
_NAME_PART = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")
_TABLE_START = "<!-- zoo-cards:start -->"
_TABLE_END = "<!-- zoo-cards:end -->"


class ZooError(ValueError):
    """A bad zoo name, source checkpoint, card or export target; the message names the fix."""


def zoo_dir() -> Path:
    """The package zoo directory, ``torchrl_crowd/zoo`` (the one ``LearnedCrowd.load`` searches)."""
    return learned.ZOO


def _check_name(name: str) -> str:
    if not isinstance(name, str) or not name:
        raise ZooError(f"zoo name must be a non-empty string like 'proposed_3c/circle_cross', got {name!r}.")
    if name.endswith(".pt") or name.endswith(".json"):
        raise ZooError(f"zoo name {name!r}: give it without the extension (e.g. {name.rsplit('.', 1)[0]!r}).")
    parts = name.split("/")
    bad = [p for p in parts if not _NAME_PART.match(p) or p in (".", "..")]
    if bad:
        raise ZooError(
            f"zoo name {name!r}: parts {bad} are not allowed. Fix: use '/'-separated parts of letters, digits, "
            f"'_', '-' and '.', not starting with '.' (e.g. 'proposed_3c/circle_cross')."
        )
    return name


def _json_value(key: str, value: Any) -> Any:
    """``value`` as plain JSON (numbers, strings, bools, None, lists, dicts); non-finite floats become None."""
    if isinstance(value, torch.Tensor):
        value = value.tolist()
    if isinstance(value, bool) or value is None or isinstance(value, (int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _json_value(f"{key}.{k}", v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_value(f"{key}[{i}]", v) for i, v in enumerate(value)]
    if hasattr(value, "item") and callable(value.item):  # numpy scalars
        return _json_value(key, value.item())
    raise ZooError(f"card_extra[{key!r}]: {type(value).__name__} is not JSON data. Fix: pass numbers, strings, "
                   f"lists or dicts.")


def update_card(name: str, evaluation: dict[str, Any], directory: str | os.PathLike | None = None) -> Path:
    """Replace the ``"evaluation"`` figures of a zoo model's card; returns the card's path.

    Raises:
        ZooError: no such card, or figures that are not JSON data.
    """
    card = read_card(name, directory)
    card["evaluation"] = _json_value("evaluation", dict(evaluation))
    path = (Path(directory) if directory is not None else zoo_dir()) / f"{name}.json"
    path.write_text(json.dumps(card, indent=2) + "\n")
    return path


def list_zoo(directory: str | os.PathLike | None = None) -> list[str]:
    """Names of the zoo's models (every ``*.pt`` under the zoo, without the suffix), sorted.

    Args:
        directory: zoo root (default :func:`zoo_dir`).
    """
    root = Path(directory) if directory is not None else zoo_dir()
    if not root.is_dir():
        return []
    return sorted(p.relative_to(root).with_suffix("").as_posix() for p in root.rglob("*.pt")
                  if not p.name.startswith("."))


def read_card(name: str, directory: str | os.PathLike | None = None) -> dict[str, Any]:
    """The model card ``NAME.json`` of a zoo model.

    Raises:
        ZooError: no such model, or its card is missing or not valid JSON.
    """
    _check_name(name)
    root = Path(directory) if directory is not None else zoo_dir()
    path = root / f"{name}.json"
    if not path.is_file():
        raise ZooError(f"zoo model {name!r}: no card at {path}. Known models: {list_zoo(root)}. Fix: export it with "
                       f"`torchrl-crowd zoo export RUN_DIR {name}`.")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ZooError(f"zoo card {path}: not valid JSON ({err}). Fix: re-export the model.") from None


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        text = f"{value:.{digits}f}"
        return text[1:] if text.startswith("-") and float(text) == 0 else text  # no "-0.00"
    return str(value)


def _cards(directory: str | os.PathLike | None):
    """``(name, card)`` for every zoo model, ``card = None`` where it has no readable card."""
    for name in list_zoo(directory):
        try:
            yield name, read_card(name, directory)
        except ZooError:
            yield name, None


def cards_table(directory: str | os.PathLike | None = None) -> str:
    """A Markdown table of every zoo model's card (one row per model)."""
    header = ("| name | recipe | scenario | humans | codes | seed | frames | iterations | wall-clock (min) "
              "| success | collision | identifiability | code accuracy (positions) | source |\n"
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    for name, card in _cards(directory):
        if card is None:
            rows.append(f"| `{name}` | (no card) |  |  |  |  |  |  |  |  |  |  |  |  |")
            continue
        evaluation = card.get("evaluation") or {}
        success = evaluation.get("success") or {}
        ident = evaluation.get("identifiability") or {}
        wall = card.get("wall_clock_s")
        rows.append("| " + " | ".join([
            f"`{name}`", _fmt(card.get("recipe")), _fmt(card.get("scenario")), _fmt(card.get("n_humans")),
            _fmt(card.get("n_codes")), _fmt(card.get("seed")), _fmt(card.get("frames")), _fmt(card.get("iterations")),
            _fmt(wall / 60 if isinstance(wall, (int, float)) else None, 1),
            _fmt(success.get("success")) + (f" ({success.get('episodes')} ep.)" if success else ""),
            _fmt(success.get("collision")),
            _fmt(ident.get("episode_accuracy")),
            _fmt(ident.get("motion_accuracy")),
            f"`{Path(card.get('source_checkpoint', '')).parent.parent.name}`",
        ]) + " |")
    if not rows:
        return header + "\n| (the zoo is empty) |  |  |  |  |  |  |  |  |  |  |  |  |  |"
    return header + "\n" + "\n".join(rows)


_NOT_MEASURED = "not measured"


def _card_kind(card: dict[str, Any]) -> str:
    """The condition kind of a card's model (``code`` / ``ccp`` / ``p_rl`` / ``none``), for cards without one."""
    head_on = (card.get("evaluation") or {}).get("head_on") or {}
    if head_on.get("kind"):
        return head_on["kind"]
    if card.get("recipe") in ("ccp", "p_rl"):
        return card["recipe"]
    return "code" if card.get("n_codes") else "none"


def _head_on_rows(card: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    """``[(condition label, head-on figures)]`` of a card; cards written before conditions list theirs per code."""
    head_on = (card.get("evaluation") or {}).get("head_on") or {}
    rows = head_on.get("per_condition")
    if rows is None:
        rows = {(key if key == "none" else f"z={key}"): row for key, row in (head_on.get("per_z") or {}).items()}
    return list(rows.items())


def head_on_table(directory: str | os.PathLike | None = None) -> str:
    """A Markdown table of the cards' behaviour per condition: one row per model and head-on condition.

    Model columns (first row of a model): its condition kind, success (P4) and held-out
    positions-only code accuracy (``latent_identifiability``'s ``motion_accuracy``; codes only).
    Condition columns (:func:`~torchrl_crowd.eval.head_on_diversity`): passing-side shares
    right / left / none, clearance mean / min (m), median walking speed / v_pref and the share of
    crossings both humans finished. A figure missing from a card reads ``not measured``.
    """
    header = ("| name | kind | success | code accuracy (positions) | head-on condition | passing right / left / none "
              "| clearance mean / min (m) | speed / v_pref | both reached |\n"
              "|---|---|---|---|---|---|---|---|---|")

    def share(row, key, count):
        value = row.get(key)
        if value is None and row.get(count) is not None and row.get("right") is not None:
            value = row[count] / max(row["right"] + row["left"] + row["none"], 1)
        return _fmt(value, 2) if value is not None else "–"

    lines = []
    for name, card in _cards(directory):
        if card is None:
            lines.append(f"| `{name}` | (no card) |  |  |  |  |  |  |  |")
            continue
        evaluation = card.get("evaluation") or {}
        success = (evaluation.get("success") or {}).get("success")
        ident = evaluation.get("identifiability") or {}
        kind = _card_kind(card)
        model = [f"`{name}`", kind, _fmt(success) if success is not None else _NOT_MEASURED,
                 _fmt(ident.get("motion_accuracy")) if ident else ("–" if kind != "code" else _NOT_MEASURED)]
        rows = _head_on_rows(card)
        if not rows:
            lines.append("| " + " | ".join(model + [_NOT_MEASURED] * 5) + " |")
            continue
        for index, (label, row) in enumerate(rows):
            ratio = row.get("speed_ratio_median")
            cells = [
                label,
                " / ".join(share(row, f"{side}_fraction", side) for side in ("right", "left", "none")),
                f"{_fmt(row.get('min_separation_mean'), 2)} / {_fmt(row.get('min_separation_min'), 2)}",
                _fmt(ratio, 2) if ratio is not None else _NOT_MEASURED,
                _fmt(row.get("success"), 2),
            ]
            lines.append("| " + " | ".join((model if index == 0 else [""] * 4) + cells) + " |")
    if not lines:
        return header + "\n| (the zoo is empty) |  |  |  |  |  |  |  |  |"
    return header + "\n" + "\n".join(lines)


def _figures(markdown_file: Path, directory: str | os.PathLike | None) -> str:
    """Markdown images of the cards' head-on figures that exist, linked relative to ``markdown_file``."""
    lines = []
    for name in list_zoo(directory):
        try:
            figure = ((read_card(name, directory).get("evaluation") or {}).get("head_on") or {}).get("figure")
        except ZooError:
            continue
        if figure and Path(figure).is_file():
            link = Path(os.path.relpath(Path(figure).resolve(), markdown_file.resolve().parent)).as_posix()
            lines.append(f"**`{name}`** — head-on crossings per condition\n\n![{name} head-on crossings]({link})\n")
    return "\n".join(lines)


def write_table(markdown_file: str | os.PathLike, directory: str | os.PathLike | None = None) -> None:
    """Replace the block between ``<!-- zoo-cards:start -->`` and ``<!-- zoo-cards:end -->`` of a
    Markdown file with :func:`cards_table`, :func:`head_on_table` and the cards' head-on figures.

    Raises:
        ZooError: the file lacks the two markers.
    """
    path = Path(markdown_file)
    text = path.read_text()
    if _TABLE_START not in text or _TABLE_END not in text:
        raise ZooError(f"{path}: no '{_TABLE_START}' … '{_TABLE_END}' block to fill. Fix: add the two markers.")
    head, rest = text.split(_TABLE_START, 1)
    _, tail = rest.split(_TABLE_END, 1)
    figures = _figures(path, directory)
    block = cards_table(directory) + "\n\n" + head_on_table(directory) + (f"\n\n{figures}" if figures else "")
    path.write_text(f"{head}{_TABLE_START}\n{block}\n{_TABLE_END}{tail}")


def __getattr__(name: str):
    # imported on first use only, so the registry imports nothing above the crowd layer
    if name in _MOVED:
        import importlib

        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
