"""The Udacity map format: rows ``x y s dx dy`` of the loop's waypoints, read with every mistake named.

Maps are UTF-8 text (a byte-order mark allowed); a file that is missing, a folder, unreadable,
too large, binary or not UTF-8, or a row that is not five finite numbers, is refused with a
:class:`ConfigError` naming the file and the line.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

import envs.sim.road_checks as checks
from envs.errors import ConfigError

def map_bytes(path: str | os.PathLike) -> tuple[Path, bytes]:
    """The bytes of a map file; ConfigError naming it when it is missing, a folder, unreadable or too large."""
    try:
        path = Path(os.fspath(path))
    except TypeError:
        raise ConfigError(f"map: must be a file path (str or pathlib.Path), got {path!r}") from None
    if not path.exists():
        raise ConfigError(f"map file {str(path)!r} does not exist")
    if not path.is_file():
        raise ConfigError(f"map file {str(path)!r} is not a file (a folder?)")
    try:
        size = path.stat().st_size
        if size > checks.MAX_MAP_BYTES:
            raise ConfigError(f"map file {str(path)!r} is {size / 2**20:.1f} MiB; at most "
                              f"{checks.MAX_MAP_BYTES // 2**20} MiB ({checks.MAX_WAYPOINTS} waypoints) are read")
        return path, path.read_bytes()
    except OSError as err:
        raise ConfigError(f"map file {str(path)!r} cannot be read ({err.strerror or err})") from None


def map_text(path: Path, data: bytes) -> str:
    """The map's text (UTF-8, a byte-order mark allowed); ConfigError naming the file and line otherwise."""
    if b"\0" in data:
        line = data[:data.index(b"\0")].count(b"\n") + 1
        raise ConfigError(f"{path}:{line}: a binary file (a NUL byte), not a text map of rows 'x y s dx dy'")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = data[:err.start].count(b"\n") + 1
        raise ConfigError(f"{path}:{line}: not UTF-8 text (byte 0x{data[err.start]:02x} at offset {err.start}); "
                          "a map is a text file of rows 'x y s dx dy'") from None


def parse_udacity(path: Path, text: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[int]]:
    """The rows of a Udacity-format map: (xy, s, normal, the line of each row); see :func:`read_udacity_map`."""
    rows: list[list[float]] = []
    lines: list[int] = []
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 5:
            raise ConfigError(f"{path}:{number}: expected 5 columns 'x y s dx dy', got {len(fields)}")
        try:
            values = [float(f) for f in fields]
        except ValueError:
            raise ConfigError(f"{path}:{number}: non-numeric field in {line.strip()[:80]!r}") from None
        if not all(math.isfinite(v) for v in values):
            raise ConfigError(f"{path}:{number}: non-finite field in {line.strip()!r}")
        if max(abs(values[0]), abs(values[1])) > checks.MAX_COORDINATE:
            raise ConfigError(f"{path}:{number}: x and y must be within ±{checks.MAX_COORDINATE:.0e} m, got "
                              f"({values[0]!r}, {values[1]!r})")
        if rows and values[2] <= rows[-1][2]:
            raise ConfigError(f"{path}:{number}: s must increase, {values[2]} follows {rows[-1][2]}")
        if abs(math.hypot(values[3], values[4]) - 1.0) > 0.05:
            raise ConfigError(f"{path}:{number}: (dx, dy) must be a unit normal, got length "
                              f"{math.hypot(values[3], values[4]):.3f}")
        if len(rows) == checks.MAX_WAYPOINTS:
            raise ConfigError(f"{path}:{number}: more than {checks.MAX_WAYPOINTS} waypoints")
        rows.append(values)
        lines.append(number)
    if len(rows) < 4:
        raise ConfigError(f"{path}: a map needs at least 4 waypoints, found {len(rows)}")
    data = np.array(rows)
    xy, s, normal = data[:, :2], data[:, 2], data[:, 3:5]
    tangent = np.roll(xy, -1, axis=0) - np.roll(xy, 1, axis=0)
    # right of travel: tangent × normal < 0 (z component)
    cross = tangent[:, 0] * normal[:, 1] - tangent[:, 1] * normal[:, 0]
    if np.mean(cross < 0) < 0.5:
        raise ConfigError(f"{path}: the normals (dx, dy) point to the left of travel; the Udacity "
                          "format wants them to the right (d grows to the right)")
    return xy, s, normal, lines


def read_udacity_map(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a Udacity ``highway_map.csv``-style file: rows ``x y s dx dy``, space separated.

    ``path``: a ``str`` or ``pathlib.Path``; the text is UTF-8 (a byte-order mark is allowed).
    Returns (xy (N, 2), s (N,), normal (N, 2)). Raises ``ConfigError`` naming the file (and the
    line, where there is one) for a file that is missing, a folder, unreadable, larger than
    ``checks.MAX_MAP_BYTES``, binary or not UTF-8; a wrong column count, a non-numeric or non-finite
    field, a coordinate beyond ``MAX_COORDINATE``, fewer than 4 or more than ``MAX_WAYPOINTS``
    points, non-increasing s, a normal that is not a unit vector, or normals that point left of
    travel. The loop's geometry is checked when a :class:`Road` is built from it.
    """
    path, data = map_bytes(path)
    xy, s, normal, _ = parse_udacity(path, map_text(path, data))
    return xy, s, normal


def write_udacity_map(road, path: str | Path, spacing: float = 38.4) -> None:
    """Write the road's reference line as a Udacity-format map (as the simulator ships, ~181 rows)."""
    n = max(int(round(road.length / spacing)), 4)
    s = np.arange(n) * road.length / n
    x, y, heading, _ = road.frame(s, np.zeros(n))
    normal = np.column_stack([np.sin(heading), -np.cos(heading)])
    rows = np.column_stack([x, y, s, normal])
    Path(path).write_text("\n".join(" ".join(f"{v:.6f}" for v in row) for row in rows) + "\n", encoding="utf-8")


__all__ = ["read_udacity_map", "write_udacity_map"]
