"""The env's config: the schema of ``configs/env.yaml`` (``ENV_SCHEMA``) and :func:`env_config`.

``env_config(overrides)`` is what ``gymnasium.make("HighwayLoop-v0", config=...)`` resolves: the
YAML defaults with the user's nested dict merged in, every value checked before anything is
built, a bad one refused with a :class:`ConfigError` (a ``ValueError``) that names its dotted key
and what it allows. Besides each value's kind and sign, the schema holds the bounds that keep an
episode meaningful, derived from the physics (each spelled out where it is set): trajectories that
can start the ego from rest and reach the road's speed, replans on whole simulator ticks inside a
decision period, rewards whose sum over an episode stays finite, an observation no wider than the
traffic it can see, lanes that exist.

The machinery (specs, merging, the checks' order) is :mod:`envs.schema`, the traffic's section
:mod:`envs.sim.traffic_config`, the task's :mod:`envs.task`; this module builds on all three
and none of them on it. For the callers that read the whole config API from one place, the
machinery's public names are re-exported here.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping

from envs.errors import ConfigError, require
from envs.schema import (Computed, Spec, choice, computed, flag, free, get_key, infer_schema, infer_spec,
                         integer, load_yaml, mapping, merge, number, numbers, pair, path, resolve,
                         schema_gaps, spec_for, text)
from envs.sim.traffic_config import traffic_settings
from envs.task import task_settings
from envs.units import MPH

__all__ = ["ENV_SCHEMA", "MAX_DECISION_TICKS", "env_config",
           # the machinery (envs.schema) and the error (envs.errors), re-exported
           "Computed", "ConfigError", "Spec", "choice", "computed", "flag", "free", "get_key", "infer_schema",
           "infer_spec", "integer", "load_yaml", "mapping", "merge", "number", "numbers", "pair", "path",
           "require", "resolve", "schema_gaps", "spec_for", "text"]

# --- the env's schema (configs/env.yaml) --------------------------------------------------------

def _road_width(cfg: Mapping[str, Any]) -> float:
    return cfg["road"]["lanes"] * cfg["road"]["lane_width"]


def _speed_limit(cfg: Mapping[str, Any]) -> float:
    """m/s."""
    return cfg["road"]["speed_limit_mph"] * MPH


def _start_from_rest(cfg: Mapping[str, Any]) -> tuple[float, float]:
    """(Δv, T) of the gentlest start from rest the executor can choose: a quartic s(t) from
    standstill to its lowest target speed (the speed cap plus the most negative offset, clipped to
    [0, cap] as the executor does) over its longest manoeuvre time. Its speed follows
    Δv·(3τ² − 2τ³), τ = t/T: peak acceleration 1.5·Δv/T (at τ = ½), peak jerk 6·Δv/T² (at τ = 0)."""
    ex = cfg["executor"]
    cap = _speed_limit(cfg) - ex["speed_margin"]
    dv = min(max(cap + min(ex["speed_offsets"]), 0.0), cap)
    return dv, max(ex["longitudinal_times"])


def _start_accel(cfg: Mapping[str, Any]) -> float:
    dv, T = _start_from_rest(cfg)
    return 1.5 * dv / T


def _start_jerk(cfg: Mapping[str, Any]) -> float:
    dv, T = _start_from_rest(cfg)
    return 6.0 * dv / T ** 2


def _start_label(formula: str) -> Callable[[Mapping[str, Any]], str]:
    def label(cfg: Mapping[str, Any]) -> str:
        dv, T = _start_from_rest(cfg)
        return (f"the gentlest start from rest, {formula}: Δv = {dv:.4g} m/s, road.speed_limit_mph in m/s "
                f"− executor.speed_margin + min(executor.speed_offsets); T = {T:g} s, "
                f"max(executor.longitudinal_times)")
    return label


_FROM_REST = "below it no trajectory can start the ego from rest: it would stand still"


def _decision_ticks(value: float, cfg: Mapping[str, Any]) -> str | None:
    ticks = value / cfg["dt"]
    if abs(ticks - round(ticks)) < 1e-9 and round(ticks) >= 1:
        return None
    return f"must be a positive multiple of dt={cfg['dt']!r}, got {value!r}"


MAX_DECISION_TICKS = 10_000
"""The most simulator ticks in one decision period (a finer dt makes each step take minutes)."""


def _tick_count(value: float, cfg: Mapping[str, Any]) -> str | None:
    if cfg["decision_period"] / value <= MAX_DECISION_TICKS:
        return None
    return (f"must be >= decision_period / {MAX_DECISION_TICKS} = {cfg['decision_period'] / MAX_DECISION_TICKS:g} s "
            f"(at most {MAX_DECISION_TICKS} ticks per decision period), got {value!r}")


def _latency(value: int, cfg: Mapping[str, Any]) -> str | None:
    ticks = round(cfg["decision_period"] / cfg["dt"])
    if value < ticks:
        return None
    return f"must be an integer in [0, {ticks}) (ticks of one decision period), got {value!r}"


def _traffic_entry(value: Any, cfg: Mapping[str, Any]) -> str | None:
    traffic_settings(value)  # raises ConfigError naming the traffic key
    return None


def _task_entry(value: Any, cfg: Mapping[str, Any]) -> str | None:
    task_settings(value, cfg["road"]["lanes"])  # raises ConfigError naming the task key (the loop's checks: TaskSpec)
    return None


def _covers_lane_change(value: float, cfg: Mapping[str, Any]) -> str | None:
    need = max(max(cfg["executor"]["change_times"]), cfg["decision_period"])
    if value >= need:
        return None
    return (f"must cover the longest lane change (max of executor.change_times) and a decision period: "
            f">= {need!r} s, got {value!r}")


ENV_SCHEMA: dict[str, Spec] = {
    "map": path(),
    "road.lanes": integer(ge=2),
    "road.lane_width": number(gt=0),
    "road.speed_limit_mph": number(gt=0, le=100, why="posted limits stop near 85 mph"),
    "road.reference_step": number(ge=0.1, le=10, why="finer steps build millions of pieces for no accuracy; "
                                                     "coarser ones are longer than a car"),
    "dt": number(gt=0, check=_tick_count),
    "laps": integer(ge=1),
    "time_limit": number(gt=0, derive=lambda cfg, base: base["time_limit"] * cfg["laps"]),
    "decision_period": number(gt=0, check=_decision_ticks),
    "latency_ticks": integer(ge=0, check=_latency),
    "safety_filter": flag(),
    "record_trace": flag(),
    "traffic": free(check=_traffic_entry),
    "task": free(check=_task_entry),
    "vehicles_count": integer(ge=0, null=True),

    "ego.length": number(gt=0),
    "ego.width": number(gt=0, lt="road.lane_width"),
    "ego.initial_lane": integer(ge=0, lt="road.lanes"),
    "ego.initial_s": number(),
    "ego.initial_speed": number(ge=0, le=computed("the speed limit less executor.speed_margin, m/s",
                                                  lambda c: _speed_limit(c) - c["executor"]["speed_margin"]),
                                why="a faster start has no legal first trajectory"),
    "ego.clear_zone_behind": number(ge=0),
    "ego.clear_zone_ahead": number(ge=0),

    "limits.road_d_min": number(ge=0, lt=computed("the centre of lane 0, road.lane_width / 2",
                                                  lambda c: c["road"]["lane_width"] / 2)),
    "limits.road_d_max": number(
        gt=computed("the centre of the outer lane, (road.lanes - 0.5) × road.lane_width",
                    lambda c: _road_width(c) - c["road"]["lane_width"] / 2),
        le=computed("the road's width, road.lanes × road.lane_width", _road_width),
        # unset: as far inside the outer edge as the defaults are, whatever the lanes
        derive=lambda cfg, base: base["limits"]["road_d_max"] + (_road_width(cfg) - _road_width(base))),
    "limits.straddle_time": number(gt=0),
    "limits.max_accel": number(gt=0, ge=computed(_start_label("1.5·Δv/T"), _start_accel),
                               why=_FROM_REST),
    "limits.max_jerk": number(gt=0, ge=computed(_start_label("6·Δv/T²"), _start_jerk),
                              why=_FROM_REST),
    "limits.smoothed_accel": number(gt=computed(_start_label("1.5·Δv/T + executor.smoothed_margin"),
                                                lambda c: _start_accel(c) + c["executor"]["smoothed_margin"]),
                                    why=_FROM_REST),
    "limits.smoothed_jerk": number(gt="executor.smoothed_margin"),
    "limits.follower_hard_brake": number(gt=0),

    "executor.replan_period": number(gt=0),
    "executor.watch_range": number(ge=0),
    "executor.horizon": number(gt=0, check=_covers_lane_change),
    "executor.keep_times": numbers(gt=0),
    "executor.change_times": numbers(gt=0),
    "executor.longitudinal_times": numbers(gt=0),
    "executor.speed_offsets": numbers(),
    "executor.speed_margin": number(ge=0, lt=computed("the speed limit, m/s", _speed_limit)),
    "executor.accel_speed_margin": number(ge=0),
    "executor.follow_headway": number(ge=0),
    "executor.follow_min_gap": number(ge=0),
    "executor.smoothed_margin": number(ge=0),
    "executor.straddle_margin": number(ge=0, lt="limits.straddle_time"),
    "executor.lane_done": number(gt=0, lt=computed("half a lane, road.lane_width / 2",
                                                   lambda c: c["road"]["lane_width"] / 2)),
    "executor.weights.*": number(ge=0),
    "executor.emergency_times": numbers(gt=0),
    "executor.last_resort_times": numbers(gt=0),
    "executor.brake_trigger": number(gt=0),
    "executor.conflict_range": number(gt=0),
    "executor.lane_done_rate": number(gt=0),
    "executor.speed_cap_min_speed": number(gt=0),
    "executor.speed_cap_extra": number(ge=0),
    "executor.accel_leader_gap": number(ge=0),
    "executor.accel_leader_headway": number(ge=0),
    "executor.vet_batch": integer(ge=1),
    "executor.speed_cap_samples": integer(ge=2),

    "safety.margin_s": number(ge=0),
    "safety.margin_d": number(ge=0),
    "safety.tiv_min": number(ge=0),
    "safety.ttc_min": number(ge=0),
    "safety.min_gap": number(ge=0),
    "safety.sample_period": number(gt=0, le="executor.horizon"),
    "safety.range": number(gt=0),
    "safety.own_lane_margin": number(ge=0),

    "observation.type": choice("scene", "kinematics"),
    "observation.sensor_range": number(gt=0),
    "observation.flow_cars": integer(ge=1),
    "observation.kinematics_vehicles": integer(ge=1),
    "observation.max_ttc": number(gt=0),
    "observation.max_tiv": number(gt=0),
    "observation.max_lateral_speed": number(gt=0),
    "observation.task_features": flag(),
    "observation.exit_range": number(gt=0),
    "observation.closure_range": number(gt=0),

    "reward.*": number(),
}
"""Every key of ``configs/env.yaml`` (units in its comments). Keys another module adds to the
YAML get a line here; until then they are checked against their default's kind."""


def env_config(overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The resolved config of one environment: ``configs/env.yaml`` with ``overrides`` merged.

    Every value is checked (the traffic entry against ``configs/traffic.yaml``; the car count
    against the road once the road is built). Left unset, ``time_limit`` scales with ``laps``
    and ``limits.road_d_max`` follows the road's width (``road.lanes × road.lane_width``).
    """
    return resolve(load_yaml("env.yaml"), overrides, ENV_SCHEMA)
