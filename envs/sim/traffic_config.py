"""The traffic's configuration: ``configs/traffic.yaml`` with a preset or overrides merged, checked.

Resolving a config also fixes the number of cars: a density in vehicles per km per lane times the
lanes and the loop length, unless ``vehicles_count`` is given, refused when the cars cannot fit.
"""

from __future__ import annotations

from typing import Any, Mapping

from envs.errors import ConfigError
from envs.schema import Spec, computed, integer, load_yaml, number, pair, resolve, text


def _known_preset(value: str, cfg: Mapping[str, Any]) -> str | None:
    if value in cfg["presets"]:
        return None
    return f"unknown preset {value!r}; choose {', '.join(cfg['presets'])}"


TRAFFIC_SCHEMA: dict[str, Spec] = {
    "preset": text(null=True, check=_known_preset),
    "density": number(ge=0, null=True),
    "presets.*.density": number(ge=0),

    "drivers.desired_speed_mph": pair(gt=0),
    "drivers.time_headway": pair(gt=0),
    "drivers.min_gap": pair(gt=0),
    "drivers.max_accel": pair(gt=0),
    "drivers.comfort_decel": pair(gt=0),
    "drivers.politeness": pair(ge=0, le=1),
    "drivers.length": pair(gt=0),
    "drivers.width": pair(gt=0),
    "drivers.assertive_share": number(ge=0, le=1),
    "drivers.assertive.politeness": pair(ge=0, le=1),
    "drivers.assertive.time_headway": pair(gt=0),
    "drivers.trucks_share": number(ge=0, le=1),
    "drivers.trucks.desired_speed_mph": pair(gt=0),
    "drivers.trucks.length": pair(gt=0),
    "drivers.trucks.max_accel": pair(gt=0),
    "drivers.trucks.time_headway": pair(gt=0),
    "drivers.trucks.lanes": integer(ge=1),
    "drivers.trucks.keep_right_bias": number(ge=0),

    "idm.delta": number(gt=0),
    "idm.max_decel": number(ge=computed("the top of traffic.drivers.comfort_decel",
                                        lambda c: c["drivers"]["comfort_decel"][1])),

    "mobil.threshold": number(),
    "mobil.safe_decel": number(gt=0),
    "mobil.ego_safe_decel": number(gt=0),
    "mobil.decision_interval": number(gt=0),
    "mobil.cooldown": number(ge=0),
    "mobil.duration": pair(gt=0),
    "mobil.max_yaw_deg": number(gt=0, le=45),
    "mobil.min_speed": number(ge=0),
    "mobil.max_straddle_time": number(gt=0),
    "closure.bias": number(ge=0),
    "closure.lookahead": number(ge=0),

    "ego_model.desired_speed_mph": number(gt=0),
    "ego_model.time_headway": number(gt=0),
    "ego_model.min_gap": number(gt=0),
    "ego_model.max_accel": number(gt=0),
    "ego_model.comfort_decel": number(gt=0),

    "placement.min_gap": number(ge=0),
    "placement.jitter": number(ge=0, le=1),
    "placement.adjacent_clear": number(ge=0),
    "placement.start_decel": number(ge=0),
}
"""Every key of ``configs/traffic.yaml`` (units in its comments)."""

_ROAD_LENGTH = number(gt=0)
_LANES = integer(ge=1)
_COUNT = integer(ge=0, null=True)


def traffic_settings(traffic: str | Mapping[str, Any], lanes: int | None = None) -> dict[str, Any]:
    """``configs/traffic.yaml`` with a preset name or a dict of overrides merged, checked, and
    ``density`` filled in from the preset when not set; with ``lanes`` (the road's), checked
    against the road too. Raises :class:`ConfigError` naming the ``traffic.*`` key."""
    defaults = load_yaml("traffic.yaml")
    presets = defaults["presets"]
    if isinstance(traffic, str):
        if traffic not in presets:
            raise ConfigError(f"traffic: unknown preset {traffic!r}; choose {', '.join(presets)}")
        overrides: Mapping[str, Any] = {"preset": traffic}
    elif isinstance(traffic, Mapping):
        overrides = traffic
    else:
        raise ConfigError(f"traffic: must be a preset name ({', '.join(presets)}) or a dict, got {traffic!r}")
    cfg = resolve(defaults, overrides, TRAFFIC_SCHEMA, where="traffic")
    if cfg["density"] is None:
        if cfg["preset"] is None:
            raise ConfigError("traffic.density: set a density or name a preset")
        cfg["density"] = cfg["presets"][cfg["preset"]]["density"]
    truck_lanes = cfg["drivers"]["trucks"]["lanes"]
    if lanes is not None and truck_lanes > lanes:
        raise ConfigError(f"traffic.drivers.trucks.lanes: must be an integer in [1, {lanes}] (the road's lanes: "
                          f"trucks keep to that many lanes from the right), got {truck_lanes}")
    return cfg


def _jam_spacing(cfg: Mapping[str, Any]) -> float:
    """m per car in the densest reset: every car as long as the longest, at the least placement gap."""
    return cfg["drivers"]["length"][1] + cfg["placement"]["min_gap"]


def _crowding_key(cfg: Mapping[str, Any], count: int, count_key: str, road_length: float, lanes: int) -> str:
    """The key to blame for more cars than fit: the spacing keys set above their defaults when the
    cars would fit at the defaults' spacing, else the one that set the count."""
    defaults = load_yaml("traffic.yaml")
    if count > int(lanes * road_length // _jam_spacing(defaults)):
        return count_key
    changed = [key for key, now, then in (
        ("traffic.placement.min_gap", cfg["placement"]["min_gap"], defaults["placement"]["min_gap"]),
        ("traffic.drivers.length", cfg["drivers"]["length"][1], defaults["drivers"]["length"][1]))
        if now > then]
    return " and ".join(changed)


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
    road_length = _ROAD_LENGTH.parse(road_length, "road_length")
    lanes = _LANES.parse(lanes, "lanes")
    vehicles_count = _COUNT.parse(vehicles_count, "vehicles_count")
    cfg = traffic_settings(traffic, lanes)
    if vehicles_count is None:
        count = int(round(cfg["density"] * lanes * road_length / 1000.0))
    else:
        count = vehicles_count
    jam_spacing = _jam_spacing(cfg)
    capacity = int(lanes * road_length // jam_spacing)
    if count > capacity:
        count_key = "vehicles_count" if vehicles_count is not None else "traffic.density"
        key = _crowding_key(cfg, count, count_key, road_length, lanes)
        asked = "" if key == count_key else f" (from {count_key})"
        raise ConfigError(f"{key}: {count} cars{asked} do not fit on {lanes} lane(s) of a {road_length:.0f} m "
                          f"loop at {jam_spacing:.1f} m a car, the longest of traffic.drivers.length plus "
                          f"traffic.placement.min_gap (at most {capacity})")
    cfg["vehicles_count"] = count
    return cfg
