"""Plain nested-dict recipes (the eval and SPDiff recipes): defaults filled in, ``key.path=value`` overrides.

The training recipes have a typed schema (:mod:`torchrl_crowd.recipes`); these two kinds are dicts of
defaults whose keys are checked, so a typo is an error naming the key, not a silently unused value.
"""

from __future__ import annotations

import copy
from typing import Mapping, Sequence

import yaml

__all__ = ["merge_defaults", "apply_override"]


def merge_defaults(defaults: dict, user: Mapping, *, what: str, error: type[Exception] = ValueError,
                   free_form: Sequence[str] = (), kwarg_maps: Sequence[str] = (), prefix: str = "") -> dict:
    """``defaults`` with ``user``'s values in, key by key; an unknown key raises ``error`` naming it.

    Args:
        defaults: the recipe's defaults (nested dicts).
        user: what the YAML file holds.
        what: how messages name the recipe (``"eval recipe"``).
        error: the exception type raised.
        free_form: dotted paths of mappings whose keys are not checked (taken as given).
        kwarg_maps: dotted paths of keyword-argument mappings the user's entries add to (or override).
        prefix: dotted path of ``defaults`` inside the whole recipe.
    """
    merged = copy.deepcopy(defaults)
    for key, value in user.items():
        path = f"{prefix}{key}"
        if key not in defaults:
            raise error(f"{what}: unknown key {path!r}; valid keys here: {sorted(defaults)}")
        default = defaults[key]
        if path in kwarg_maps:
            if not isinstance(value, Mapping):
                raise error(f"{what}: {path!r} must be a mapping of keyword arguments, got {value!r}")
            merged[key] = {**copy.deepcopy(default), **copy.deepcopy(dict(value))}
        elif isinstance(default, dict) and path not in free_form:
            if not isinstance(value, Mapping):
                raise error(f"{what}: {path!r} must be a mapping, got {value!r}")
            merged[key] = merge_defaults(default, value, what=what, error=error, free_form=free_form,
                                         kwarg_maps=kwarg_maps, prefix=path + ".")
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def apply_override(recipe: dict, override: str, *, what: str, example: str, error: type[Exception] = ValueError,
                   free_form: Sequence[str] = ()) -> None:
    """Sets ``recipe[key][path] = yaml(value)`` from ``"key.path=value"`` (``value`` empty: ``None``).

    Raises:
        error: no ``=``, or a key that is not in the recipe (keys under a ``free_form`` mapping may be new).
    """
    if "=" not in override:
        raise error(f"{what}: override {override!r} must look like key.path=value (e.g. {example})")
    path, raw = override.split("=", 1)
    value = yaml.safe_load(raw) if raw != "" else None
    keys = path.split(".")
    node = recipe
    for depth, key in enumerate(keys[:-1]):
        if not isinstance(node, dict) or key not in node:
            raise error(f"{what}: unknown recipe key {'.'.join(keys[:depth + 1])!r} in override {override!r}")
        node = node[key]
    if not isinstance(node, dict) or (keys[-1] not in node and ".".join(keys[:-1]) not in free_form):
        valid = f"; valid keys here: {sorted(node)}" if isinstance(node, dict) else ""
        raise error(f"{what}: unknown recipe key {path!r} in override {override!r}{valid}")
    node[keys[-1]] = value
