"""``serve --record FILE`` and ``highway-loop replay FILE``: a drive of the simulator kept, and judged again offline.

A record is JSON lines: first a header ``{"record": "highway-loop serve", "version": 1, "map":
..., "agent": ...}``, then one line per full telemetry answered with a control,
``{"telemetry": {...as received...}, "next_x": [...], "next_y": [...]}``. :func:`replay` feeds
them, in order, to the same :class:`~training.bridges.udacity_judge.DriveJudge` that ``serve``
runs live, so the verdict offline is the verdict the server logged.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, TextIO

from envs.config import ConfigError, env_config
from envs.sim.road import load_road
from training.bridges.udacity import TelemetryError, parse_telemetry, sensed_car_size
from training.bridges.udacity_judge import DriveJudge, Judged

RECORD_VERSION = 1
"""The record format's version (its header says which)."""


def open_record(path: str | None, flag: str = "--record") -> TextIO | None:
    """The file to record into, opened for writing (line-buffered); ConfigError naming ``flag``
    and the path when it is a folder or cannot be written (checked before the server starts)."""
    if path is None:
        return None
    target = Path(path)
    if target.is_dir():
        raise ConfigError(f"{flag}: {path!r} is a folder; name a file")
    try:
        return target.open("w", encoding="utf-8", buffering=1)
    except OSError as err:
        raise ConfigError(f"{flag}: cannot write {path!r} ({err.strerror or err})") from None


def write_header(file: TextIO, map_file: str, agent: str) -> None:
    file.write(json.dumps({"record": "highway-loop serve", "version": RECORD_VERSION, "map": str(map_file),
                           "agent": agent}) + "\n")


def write_exchange(file: TextIO, telemetry: dict, next_x: list[float], next_y: list[float]) -> None:
    """One full telemetry as received and the control answered to it."""
    file.write(json.dumps({"telemetry": telemetry, "next_x": next_x, "next_y": next_y}, allow_nan=False,
                          separators=(",", ":")) + "\n")


def drive_judge(road, config: dict) -> DriveJudge:
    """The judge of a drive on ``road`` with the ego of ``config`` (what ``serve`` runs)."""
    ego = config["ego"]
    return DriveJudge(road.sim_frame, road, (float(ego["length"]), float(ego["width"])), sensed_car_size())


def _lines(path: str) -> list[tuple[int, Any]]:
    """The record's lines as (line number, JSON value); ConfigError naming the file and line."""
    file = Path(path)
    if not file.is_file():
        raise ConfigError(f"replay: the record {path!r} does not exist" if not file.exists() else
                          f"replay: {path!r} is not a file")
    out = []
    with file.open(encoding="utf-8", errors="replace") as handle:
        for number, text in enumerate(handle, start=1):
            if not text.strip():
                continue
            try:
                out.append((number, json.loads(text)))
            except ValueError:
                raise ConfigError(f"{path}:{number}: not a JSON line of a serve --record file") from None
    if not out or not isinstance(out[0][1], dict) or out[0][1].get("record") != "highway-loop serve":
        raise ConfigError(f"{path}:1: not a record of highway-loop serve --record (no header line)")
    if out[0][1].get("version") != RECORD_VERSION:
        raise ConfigError(f"{path}:1: record version {out[0][1].get('version')!r}; this replay reads {RECORD_VERSION}")
    return out


def replay(path: str, map_file: str | None = None) -> Judged:
    """Judge a recorded drive again, as :class:`DriveJudge` judged it live; ``map_file`` instead of
    the map the header names. ConfigError naming the file and line of a bad record."""
    lines = _lines(path)
    header = lines[0][1]
    map_file = map_file or header.get("map")
    if not isinstance(map_file, str):
        raise ConfigError(f"{path}:1: the header names no map; give --map")
    config = env_config({"map": map_file})
    road_cfg = config["road"]
    road = load_road(config["map"], road_cfg["lanes"], float(road_cfg["lane_width"]), float(road_cfg["reference_step"]))
    judge = drive_judge(road, config)
    for number, row in lines[1:]:
        if not (isinstance(row, dict) and isinstance(row.get("telemetry"), dict)
                and isinstance(row.get("next_x"), list) and isinstance(row.get("next_y"), list)):
            raise ConfigError(f"{path}:{number}: a line must hold 'telemetry' (an object), 'next_x' and 'next_y' (lists)")
        try:
            tel = parse_telemetry(row["telemetry"])
        except TelemetryError as err:
            raise ConfigError(f"{path}:{number}: {err}") from None
        judge.feed(tel.x, tel.y, tel.previous_x, tel.previous_y, tel.sensor_fusion, row["next_x"], row["next_y"])
    return judge.verdict()


__all__ = ["RECORD_VERSION", "drive_judge", "open_record", "replay", "write_exchange", "write_header"]
