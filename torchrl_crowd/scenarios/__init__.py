"""Scenarios: rooms and how agents' starts and goals are drawn. Usable by name (:func:`get`) or as objects."""
from __future__ import annotations

from .base import Episodes, Scenario, box_walls, initial_headings, rectangle_walls
from .circle_cross import CircleCross
from .open_room import OpenRoom
from .replay import Replay
from .room import Room
from .randomized import HeadingJitter, Mirror, RoomJitter, ScenarioWrapper
from .square_cross import SquareCross

#: scenario name -> class (built with its defaults by :func:`get`)
REGISTRY = {"circle_cross": CircleCross, "square_cross": SquareCross, "open_room": OpenRoom}


def get(name: str | Scenario, **kwargs) -> Scenario:
    """Returns a scenario object from its name (``"circle_cross"``, ``"square_cross"``,
    ``"open_room"``) with ``kwargs`` passed to its constructor, or the object itself."""
    if isinstance(name, Scenario):
        if kwargs:
            raise ValueError("scenario options can only be given with a scenario name, not with an object")
        return name
    if not isinstance(name, str) or name not in REGISTRY:
        raise ValueError(
            f"unknown scenario {name!r}; choose one of {sorted(REGISTRY)} or pass a Scenario object "
            "(Room for custom walls, Replay for explicit episodes)"
        )
    return REGISTRY[name](**kwargs)


__all__ = ["Episodes", "Scenario", "CircleCross", "SquareCross", "OpenRoom", "Room", "RoomJitter", "HeadingJitter", "Mirror", "ScenarioWrapper", "Replay", "get", "REGISTRY", "rectangle_walls", "box_walls", "initial_headings"]
