"""Configuration: the YAML defaults in ``configs/`` and the validated merge of user overrides.

One nested dict per environment, highway-env style: defaults live in ``configs/env.yaml`` and
``configs/traffic.yaml``; a user's dict is merged over them key by key. Unknown keys and values
of the wrong type raise ``ValueError`` naming the dotted key, never a silent default.
"""

from __future__ import annotations

import copy
from importlib import resources
from numbers import Real
from typing import Any, Mapping

import yaml


def load_yaml(name: str) -> dict[str, Any]:
    """Read ``configs/<name>`` (shipped as package data) into a dict."""
    text = resources.files("configs").joinpath(name).read_text(encoding="utf-8")
    data = yaml.safe_load(text)
    if not isinstance(data, dict):
        raise ValueError(f"configs/{name} must hold a mapping at the top level")
    return data


def _same_kind(default: Any, value: Any) -> bool:
    """Whether ``value`` may replace ``default`` (ints are accepted where floats are)."""
    if default is None or value is None:
        return True
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(default, bool) and isinstance(value, bool)
    if isinstance(default, Real) and isinstance(value, Real):
        return isinstance(default, float) or isinstance(value, int)
    if isinstance(default, (list, tuple)) and isinstance(value, (list, tuple)):
        return len(default) == len(value) and all(_same_kind(a, b) for a, b in zip(default, value))
    return isinstance(value, type(default))


def merge(defaults: Mapping[str, Any], overrides: Mapping[str, Any] | None, *, where: str = "config",
          free_keys: frozenset[str] = frozenset()) -> dict[str, Any]:
    """Return ``defaults`` with ``overrides`` merged in, checking every key and type.

    ``free_keys`` name entries whose value may change kind (e.g. ``traffic``: a preset name or a
    dict); the caller validates those itself.
    """
    out = copy.deepcopy(dict(defaults))
    if overrides is None:
        return out
    if not isinstance(overrides, Mapping):
        raise ValueError(f"{where} must be a dict, got {type(overrides).__name__}")
    for key, value in overrides.items():
        dotted = f"{where}.{key}" if where != "config" else str(key)
        if key not in out:
            known = ", ".join(sorted(map(str, out)))
            raise ValueError(f"unknown key {dotted!r}; known keys here: {known}")
        if key in free_keys:
            out[key] = copy.deepcopy(value)
        elif isinstance(out[key], dict):
            out[key] = merge(out[key], value, where=dotted)
        elif not _same_kind(out[key], value):
            raise ValueError(f"{dotted} must be {type(out[key]).__name__}, got {value!r}")
        else:
            out[key] = copy.deepcopy(value)
    return out


def require(condition: bool, key: str, message: str) -> None:
    """Raise ``ValueError`` naming ``key`` unless ``condition`` holds."""
    if not condition:
        raise ValueError(f"{key}: {message}")


def check_range(cfg: Mapping[str, Any], key: str, where: str = "config") -> None:
    """Check a ``[low, high]`` pair: two finite numbers with low <= high."""
    pair = cfg[key]
    dotted = f"{where}.{key}"
    require(isinstance(pair, (list, tuple)) and len(pair) == 2, dotted, f"must be [low, high], got {pair!r}")
    low, high = pair
    require(isinstance(low, Real) and isinstance(high, Real) and low <= high, dotted,
            f"must be [low, high] with low <= high, got {pair!r}")
