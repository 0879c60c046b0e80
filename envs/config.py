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


class ConfigError(ValueError):
    """A configuration value, file or argument that the project refuses; the message names it.

    A subclass of ``ValueError`` (the public contract: bad config raises ``ValueError``); the CLI
    prints these as one line and lets every other exception show its traceback.
    """


def load_yaml(name: str) -> dict[str, Any]:
    """Read ``configs/<name>`` (shipped as package data) into a dict."""
    text = resources.files("configs").joinpath(name).read_text(encoding="utf-8")
    data = yaml.safe_load(text)
    if not isinstance(data, dict):
        raise ConfigError(f"configs/{name} must hold a mapping at the top level")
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
        # a list of numbers may change length (a grid of times); pairs are checked by their users
        return len(value) > 0 and all(_same_kind(default[0], b) for b in value) if default else True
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
        raise ConfigError(f"{where} must be a dict, got {type(overrides).__name__}")
    for key, value in overrides.items():
        dotted = f"{where}.{key}" if where != "config" else str(key)
        if key not in out:
            known = ", ".join(sorted(map(str, out)))
            raise ConfigError(f"unknown key {dotted!r}; known keys here: {known}")
        if key in free_keys:
            out[key] = copy.deepcopy(value)
        elif isinstance(out[key], dict):
            out[key] = merge(out[key], value, where=dotted)
        elif not _same_kind(out[key], value):
            raise ConfigError(f"{dotted} must be {type(out[key]).__name__}, got {value!r}")
        else:
            out[key] = copy.deepcopy(value)
    return out


def require(condition: bool, key: str, message: str) -> None:
    """Raise ``ValueError`` naming ``key`` unless ``condition`` holds."""
    if not condition:
        raise ConfigError(f"{key}: {message}")


def check_range(cfg: Mapping[str, Any], key: str, where: str = "config") -> None:
    """Check a ``[low, high]`` pair: two finite numbers with low <= high."""
    pair = cfg[key]
    dotted = f"{where}.{key}"
    require(isinstance(pair, (list, tuple)) and len(pair) == 2, dotted, f"must be [low, high], got {pair!r}")
    low, high = pair
    require(isinstance(low, Real) and isinstance(high, Real) and low <= high, dotted,
            f"must be [low, high] with low <= high, got {pair!r}")


def env_config(overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The resolved config of one environment: ``configs/env.yaml`` with ``overrides`` merged.

    Checks values as well as keys; the traffic entry is checked by the traffic layer when the
    world is built (it needs the road's length).
    """
    cfg = merge(load_yaml("env.yaml"), overrides, free_keys=frozenset({"traffic", "vehicles_count", "map"}))
    road = cfg["road"]
    require(isinstance(cfg["map"], str) and cfg["map"] != "", "map",
            f"must be 'default' or the path of a Udacity-format waypoint file, got {cfg['map']!r}")
    require(isinstance(road["lanes"], int) and road["lanes"] >= 2, "road.lanes", "must be an integer >= 2")
    for key in ("lane_width", "speed_limit_mph", "reference_step"):
        require(road[key] > 0, f"road.{key}", f"must be > 0, got {road[key]!r}")
    require(cfg["dt"] > 0, "dt", f"must be > 0, got {cfg['dt']!r}")
    require(isinstance(cfg["laps"], int) and cfg["laps"] >= 1, "laps", f"must be an integer >= 1, got {cfg['laps']!r}")
    require(cfg["time_limit"] > 0, "time_limit", f"must be > 0, got {cfg['time_limit']!r}")
    ticks = cfg["decision_period"] / cfg["dt"]
    require(cfg["decision_period"] > 0 and abs(ticks - round(ticks)) < 1e-9, "decision_period",
            f"must be a positive multiple of dt={cfg['dt']}, got {cfg['decision_period']!r}")
    require(isinstance(cfg["latency_ticks"], int) and 0 <= cfg["latency_ticks"] < round(ticks), "latency_ticks",
            f"must be an integer in [0, {round(ticks)}) (ticks of one decision period), got {cfg['latency_ticks']!r}")
    vc = cfg["vehicles_count"]
    require(vc is None or (isinstance(vc, int) and not isinstance(vc, bool) and vc >= 0), "vehicles_count",
            f"must be null or an integer >= 0, got {vc!r}")
    ego = cfg["ego"]
    require(isinstance(ego["initial_lane"], int) and 0 <= ego["initial_lane"] < road["lanes"], "ego.initial_lane",
            f"must be a lane index in [0, {road['lanes'] - 1}], got {ego['initial_lane']!r}")
    for key in ("length", "width"):
        require(ego[key] > 0, f"ego.{key}", f"must be > 0, got {ego[key]!r}")
    require(0 <= ego["initial_speed"], "ego.initial_speed", "must be >= 0")
    limits = cfg["limits"]
    require(0 <= limits["road_d_min"] < limits["road_d_max"] <= road["lanes"] * road["lane_width"],
            "limits.road_d_min", "must satisfy 0 <= road_d_min < road_d_max <= road width")
    for key in ("straddle_time", "max_accel", "max_jerk", "smoothed_accel", "smoothed_jerk", "follower_hard_brake"):
        require(limits[key] > 0, f"limits.{key}", f"must be > 0, got {limits[key]!r}")
    obs = cfg["observation"]
    require(obs["type"] in ("scene", "kinematics"), "observation.type",
            f"must be 'scene' or 'kinematics', got {obs['type']!r}")
    for key in ("sensor_range", "max_ttc", "max_tiv"):
        require(obs[key] > 0, f"observation.{key}", f"must be > 0, got {obs[key]!r}")
    for key in ("flow_cars", "kinematics_vehicles"):
        require(isinstance(obs[key], int) and obs[key] >= 1, f"observation.{key}", f"must be an integer >= 1, got {obs[key]!r}")
    ex = cfg["executor"]
    for key in ("keep_times", "change_times", "longitudinal_times", "emergency_times"):
        require(all(t > 0 for t in ex[key]), f"executor.{key}", f"manoeuvre times must be > 0, got {ex[key]!r}")
    require(ex["replan_period"] > 0 and ex["horizon"] >= max(ex["change_times"]) and ex["horizon"] >= cfg["decision_period"],
            "executor.horizon", "must cover the longest lane change and a decision period")
    for key in ("brake_trigger", "conflict_range", "lane_done_rate", "speed_cap_min_speed"):
        require(ex[key] > 0, f"executor.{key}", f"must be > 0, got {ex[key]!r}")
    for key in ("speed_cap_extra", "accel_leader_gap", "accel_leader_headway"):
        require(ex[key] >= 0, f"executor.{key}", f"must be >= 0, got {ex[key]!r}")
    require(isinstance(ex["vet_batch"], int) and ex["vet_batch"] >= 1, "executor.vet_batch",
            f"must be an integer >= 1, got {ex['vet_batch']!r}")
    require(isinstance(ex["speed_cap_samples"], int) and ex["speed_cap_samples"] >= 2, "executor.speed_cap_samples",
            f"must be an integer >= 2, got {ex['speed_cap_samples']!r}")
    require(cfg["safety"]["own_lane_margin"] >= 0, "safety.own_lane_margin",
            f"must be >= 0, got {cfg['safety']['own_lane_margin']!r}")
    require(obs["max_lateral_speed"] > 0, "observation.max_lateral_speed",
            f"must be > 0, got {obs['max_lateral_speed']!r}")
    return cfg
