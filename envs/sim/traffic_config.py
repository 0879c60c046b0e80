"""The traffic's configuration: ``configs/traffic.yaml`` with a preset or overrides merged, checked.

Resolving a config also fixes the number of cars: a density in vehicles per km per lane times the
lanes and the loop length, unless ``vehicles_count`` is given, refused when the cars cannot fit.
"""

from __future__ import annotations

import math
from numbers import Integral, Real
from typing import Any, Mapping

from envs.config import ConfigError, check_range, load_yaml, merge, require



def _number(cfg: Mapping[str, Any], key: str, where: str, *, low: float | None = None,
            high: float | None = None, strict_low: bool = False) -> float:
    """Check that ``cfg[key]`` is a finite number inside the given bounds; return it."""
    value = cfg[key]
    dotted = f"{where}.{key}"
    require(isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value), dotted,
            f"must be a finite number, got {value!r}")
    if low is not None:
        ok = value > low if strict_low else value >= low
        require(ok, dotted, f"must be {'>' if strict_low else '>='} {low}, got {value!r}")
    if high is not None:
        require(value <= high, dotted, f"must be <= {high}, got {value!r}")
    return float(value)


def _pair(cfg: Mapping[str, Any], key: str, where: str, *, low: float, strict_low: bool = True,
          high: float | None = None) -> None:
    """Check a ``[low, high]`` range whose ends lie inside the given bounds."""
    check_range(cfg, key, where)
    lo, hi = cfg[key]
    dotted = f"{where}.{key}"
    require(math.isfinite(lo) and math.isfinite(hi), dotted, f"must be finite, got {cfg[key]!r}")
    require(lo > low if strict_low else lo >= low, dotted,
            f"must lie above {low}{'' if strict_low else ' (inclusive)'}, got {cfg[key]!r}")
    if high is not None:
        require(hi <= high, dotted, f"must lie at or below {high}, got {cfg[key]!r}")


def _validate(cfg: dict[str, Any]) -> None:
    """Raise ``ValueError`` naming the dotted key of the first bad value of a merged config."""
    for name, preset in cfg["presets"].items():
        _number(preset, "density", f"traffic.presets.{name}", low=0.0)
    if cfg["density"] is not None:
        _number(cfg, "density", "traffic", low=0.0)
    elif cfg["preset"] is None:
        raise ConfigError("traffic.density: set a density or name a preset")
    if cfg["preset"] is not None:
        choices = ", ".join(cfg["presets"])
        require(isinstance(cfg["preset"], str) and cfg["preset"] in cfg["presets"], "traffic.preset",
                f"unknown preset {cfg['preset']!r}; choose {choices}")

    drv, where = cfg["drivers"], "traffic.drivers"
    for key in ("desired_speed_mph", "time_headway", "min_gap", "max_accel", "comfort_decel",
                "length", "width"):
        _pair(drv, key, where, low=0.0)
    _pair(drv, "politeness", where, low=0.0, strict_low=False, high=1.0)
    _number(drv, "assertive_share", where, low=0.0, high=1.0)
    _pair(drv["assertive"], "politeness", f"{where}.assertive", low=0.0, strict_low=False, high=1.0)
    _pair(drv["assertive"], "time_headway", f"{where}.assertive", low=0.0)

    idm = cfg["idm"]
    _number(idm, "delta", "traffic.idm", low=0.0, strict_low=True)
    _number(idm, "max_decel", "traffic.idm", low=drv["comfort_decel"][1])

    mob, where = cfg["mobil"], "traffic.mobil"
    _number(mob, "threshold", where)
    for key in ("safe_decel", "ego_safe_decel", "decision_interval", "max_straddle_time"):
        _number(mob, key, where, low=0.0, strict_low=True)
    _number(mob, "cooldown", where, low=0.0)
    _number(mob, "min_speed", where, low=0.0)
    _pair(mob, "duration", where, low=0.0)

    ego = cfg["ego_model"]
    for key in ("desired_speed_mph", "time_headway", "min_gap", "max_accel", "comfort_decel"):
        _number(ego, key, "traffic.ego_model", low=0.0, strict_low=True)

    place = cfg["placement"]
    _number(place, "min_gap", "traffic.placement", low=0.0)
    _number(place, "jitter", "traffic.placement", low=0.0, high=1.0)
    _number(place, "adjacent_clear", "traffic.placement", low=0.0)
    _number(place, "start_decel", "traffic.placement", low=0.0)


def resolve_traffic_config(traffic: str | dict, vehicles_count: int | None, road_length: float,
                           lanes: int) -> dict:
    """The traffic config for one env: ``configs/traffic.yaml`` with a preset or dict merged over it.

    ``traffic`` is a preset name (``light``, ``medium``, ``heavy``) or a dict of overrides of
    ``configs/traffic.yaml`` (it may name a ``preset`` or set ``density`` in vehicles per km per
    lane). The count is ``round(density * lanes * road_length / 1000)`` unless ``vehicles_count``
    is given. Returns the resolved dict with ``density`` and ``vehicles_count`` filled in.
    Raises ``ValueError`` naming the key for an unknown preset or key, a bad value, a negative
    count or more cars than the loop can hold.
    """
    require(isinstance(road_length, Real) and road_length > 0, "road_length",
            f"must be a positive number, got {road_length!r}")
    require(isinstance(lanes, Integral) and lanes >= 1, "lanes", f"must be a positive integer, got {lanes!r}")
    defaults = load_yaml("traffic.yaml")
    presets = defaults["presets"]
    if isinstance(traffic, str):
        require(traffic in presets, "traffic",
                f"unknown preset {traffic!r}; choose {', '.join(presets)}")
        overrides: dict = {"preset": traffic}
    elif isinstance(traffic, Mapping):
        overrides = dict(traffic)
    else:
        raise ConfigError(f"traffic: must be a preset name ({', '.join(presets)}) or a dict, "
                         f"got {traffic!r}")
    cfg = merge(defaults, overrides, where="traffic")
    _validate(cfg)
    if cfg["density"] is None:
        cfg["density"] = float(cfg["presets"][cfg["preset"]]["density"])

    if vehicles_count is None:
        count = int(round(cfg["density"] * lanes * road_length / 1000.0))
    else:
        require(isinstance(vehicles_count, Integral) and not isinstance(vehicles_count, bool)
                and vehicles_count >= 0, "vehicles_count",
                f"must be a non-negative integer or None, got {vehicles_count!r}")
        count = int(vehicles_count)
    # the densest reset: every car as long as the longest, at the least placement gap
    jam_spacing = cfg["drivers"]["length"][1] + cfg["placement"]["min_gap"]
    capacity = int(lanes * road_length // jam_spacing)
    key = "vehicles_count" if vehicles_count is not None else "traffic.density"
    require(count <= capacity, key,
            f"{count} cars do not fit on {lanes} lane(s) of a {road_length:.0f} m loop "
            f"(at most {capacity} at {jam_spacing:.1f} m spacing)")
    cfg["vehicles_count"] = count
    return cfg
