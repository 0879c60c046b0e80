"""The user's config input: a YAML file named on the command line, and ``--set KEY=VALUE`` /
``--env-config KEY=VALUE`` items (dotted keys for nested entries), read into ``(path, value)``
pairs and written into a config tree.

Shared by ``highway-loop train`` and ``highway-loop evaluate``; the keys and values are checked
by whoever owns the config they land in (``envs.config.resolve`` against its schema).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable, Sequence

import yaml

from envs.config import ConfigError


def read_yaml_file(path: str, option: str) -> dict:
    """The mapping a YAML file holds (``{}`` for an empty file); ConfigError naming ``option``
    (``--config``) when the file cannot be read, naming the file when it is not YAML or not a mapping."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{option}: cannot read {path!r} ({err.strerror or err})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML ({err})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: must hold a mapping of config keys, got {type(data).__name__}")
    return data


def parse_value(text: str) -> Any:
    """A command-line value: an int, a float (``1e-4`` too), else YAML (``true``, ``[64, 64]``,
    ``null``, a word)."""
    text = text.strip()
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    if text in ("None", "none"):
        return None
    try:
        return yaml.safe_load(text) if text else ""
    except yaml.YAMLError as err:
        raise ConfigError(f"cannot read the value {text!r} ({err})") from None


def parse_assignments(items: Iterable[str], option: str) -> list[tuple[list[str], Any]]:
    """``KEY=VALUE`` strings (dotted keys for nested entries) as ``(path, value)`` pairs."""
    out = []
    for item in items or ():
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key or any(not part for part in key.split(".")):
            raise ConfigError(f"{option} {item!r}: expected KEY=VALUE (e.g. {option} "
                              f"{'learning_rate=1e-4' if option == '--set' else 'traffic=heavy'})")
        out.append((key.split("."), parse_value(value)))
    return out


def assign(tree: dict, path: Sequence[str], value: Any) -> None:
    """Set ``tree[path[0]][path[1]]... = value``, making the missing levels (a non-mapping level
    is replaced by one)."""
    node = tree
    for part in path[:-1]:
        if not isinstance(node.get(part), dict):
            node[part] = {}
        node = node[part]
    node[path[-1]] = value
