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

import math
from typing import Any, Callable, Mapping

import numpy as np

from envs.errors import ConfigError, require
from envs.schema import (Computed, Spec, choice, computed, flag, free, get_key, infer_schema, infer_spec,
                         integer, load_yaml, mapping, merge, number, numbers, pair, path, resolve,
                         schema_gaps, spec_for, text)
from envs.sim.traffic_config import traffic_settings
from envs.task import task_settings
from envs.units import MPH

__all__ = ["ENV_SCHEMA", "FLOAT32_MAX", "MAX_DECISION_TICKS", "REWARD_HEADROOM", "env_config",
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


def _whole_ticks(value: float, cfg: Mapping[str, Any]) -> str | None:
    """A period the simulator can run: a whole number (>= 1) of ticks of ``dt``."""
    ticks = value / cfg["dt"]
    if abs(ticks - round(ticks)) < 1e-9 and round(ticks) >= 1:
        return None
    return f"must be a positive multiple of dt={cfg['dt']!r}, got {value!r}"


def _replan_default(cfg: Mapping[str, Any], base: Mapping[str, Any]) -> float:
    """The replan period when unset: the default's, or, where that is no whole number of ticks
    or outlasts the decision period, its nearest whole ticks within the period. The executor
    replans on the same ticks either way (it runs whole ticks, and none inside a period that the
    replan period outlasts), so a shorter decision period needs no replan period of its own."""
    default, dt, period = base["executor"]["replan_period"], cfg["dt"], cfg["decision_period"]
    if _whole_ticks(default, cfg) is None and default <= period:
        return default
    return min(max(round(default / dt), 1) * dt, period)


MAX_DECISION_TICKS = 10_000
"""The most simulator ticks in one decision period (a finer dt makes each step take minutes)."""


def _scene_only(value: bool, cfg: Mapping[str, Any]) -> str | None:
    if value and cfg["observation"]["type"] != "scene":
        return ("adds to the scene observation only (observation.type: scene); the kinematics rows carry "
                "each car's lateral offset already")
    return None


def _tick_count(value: float, cfg: Mapping[str, Any]) -> str | None:
    if cfg["decision_period"] / value <= MAX_DECISION_TICKS:
        return None
    return (f"must be >= decision_period / {MAX_DECISION_TICKS} = {cfg['decision_period'] / MAX_DECISION_TICKS:g} s "
            f"(at most {MAX_DECISION_TICKS} ticks per decision period), got {value!r}")


def _latency(value: int, cfg: Mapping[str, Any]) -> str | None:
    ticks = round(cfg["decision_period"] / cfg["dt"])
    if value < ticks:
        return None
    return (f"must be an integer in [0, {ticks}) (the ticks of one decision period, decision_period / dt = "
            f"{cfg['decision_period']:g} / {cfg['dt']:g}), got {value!r}")


def _traffic_entry(value: Any, cfg: Mapping[str, Any]) -> str | None:
    traffic_settings(_plain_data(value), lanes=cfg["road"]["lanes"])  # raises ConfigError naming the traffic key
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


def _quickest_start(value: list[float], cfg: Mapping[str, Any]) -> str | None:
    """The shortest manoeuvre time of s(t) is the quickest the ego can reach a speed (from rest,
    and after each replan: with replans every period the speed closes in on its target with a
    time constant of half the manoeuvre time); one longer than the episode leaves the ego at rest."""
    if min(value) <= cfg["time_limit"]:
        return None
    return (f"the shortest, the quickest start from rest to a speed, must be <= time_limit = {cfg['time_limit']:g} s "
            f"(the episode), got {value!r}: the ego could not get up to speed in the episode")


FLOAT32_MAX = float(np.finfo(np.float32).max)
"""The largest float32: the learners keep rewards and returns in float32 (SB3's buffers)."""

REWARD_HEADROOM = 16
"""What one reward weight may count in a decision step, at most, over all parts: 8 parts, each
counting an event (0 or 1), a few missed exits, or the progress of a period (about 1)."""


def _reward_steps(cfg: Mapping[str, Any]) -> float:
    """The decision steps of the longest episode: time_limit / decision_period."""
    return cfg["time_limit"] / cfg["decision_period"]


def _finite_return(value: float, cfg: Mapping[str, Any]) -> str | None:
    cap = FLOAT32_MAX / (REWARD_HEADROOM * _reward_steps(cfg))
    if abs(value) <= cap:
        return None
    return (f"must be a number in [-{cap:.3g}, {cap:.3g}], got {value!r}: an episode's return ({_reward_steps(cfg):g} "
            f"steps, time_limit / decision_period, each up to {REWARD_HEADROOM} × the weight) would overflow "
            f"float32 ({FLOAT32_MAX:.3g}, the learners' reward type) to inf")


def _plain_data(value: Any) -> Any:
    """A mapping (or a read-noting view of one) as nested dicts, lists and Python scalars."""
    if isinstance(value, Mapping):
        return {k: _plain_data(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain_data(v) for v in value]
    return value.item() if isinstance(value, np.generic) else value


_SPACINGS: dict[str, float] = {}
"""The tightest spacing of each traffic entry seen (keyed by the entry written out)."""


def _tightest_spacing(cfg: Mapping[str, Any]) -> float:
    """m from a car's front to the next one's where the traffic packs tightest: its shortest car
    (traffic.drivers.length or .trucks.length) at its least standstill gap (traffic.drivers.min_gap)."""
    traffic = _plain_data(cfg["traffic"])
    key = repr(traffic)
    if key not in _SPACINGS:
        drivers = traffic_settings(traffic)["drivers"]
        if len(_SPACINGS) >= 64:
            _SPACINGS.clear()
        _SPACINGS[key] = min(drivers["length"][0], drivers["trucks"]["length"][0]) + drivers["min_gap"][0]
    return _SPACINGS[key]


def _cars_in_range(cfg: Mapping[str, Any], span: float) -> int:
    """The most cars of one lane within a stretch of ``span`` sensor ranges."""
    return math.floor(span * cfg["observation"]["sensor_range"] / _tightest_spacing(cfg)) + 1


def _spacing_text(cfg: Mapping[str, Any]) -> str:
    return f"{_tightest_spacing(cfg):.3g} m (the traffic's shortest car at its least gap)"


def _lane_ahead_label(cfg: Mapping[str, Any]) -> str:
    return (f"the most cars ahead in a lane: observation.sensor_range = {cfg['observation']['sensor_range']:g} m "
            f"over {_spacing_text(cfg)}, + 1")


def _in_sight_label(cfg: Mapping[str, Any]) -> str:
    return (f"the ego and the most cars in sight: 1 + road.lanes × (2 × observation.sensor_range = "
            f"{2 * cfg['observation']['sensor_range']:g} m over {_spacing_text(cfg)}, + 1)")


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
    "decision_period": number(gt=0, check=_whole_ticks),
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

    "executor.replan_period": number(gt=0, le="decision_period", check=_whole_ticks, derive=_replan_default,
                                     why="the executor replans on whole ticks inside a decision period, "
                                         "and each period begins with a plan"),
    "executor.watch_range": number(ge=0),
    "executor.horizon": number(gt=0, check=_covers_lane_change),
    "executor.keep_times": numbers(gt=0, from_text=True),
    "executor.change_times": numbers(gt=0, from_text=True),
    "executor.longitudinal_times": numbers(gt=0, check=_quickest_start, from_text=True),
    "executor.speed_offsets": numbers(from_text=True),
    "executor.speed_margin": number(ge=0, lt=computed("the speed limit, m/s", _speed_limit)),
    "executor.accel_speed_margin": number(ge=0),
    "executor.follow_headway": number(ge=0),
    "executor.follow_min_gap": number(ge=0),
    "executor.smoothed_margin": number(ge=0),
    "executor.straddle_margin": number(ge=0, lt="limits.straddle_time"),
    "executor.lane_done": number(gt=0, lt=computed("half a lane, road.lane_width / 2",
                                                   lambda c: c["road"]["lane_width"] / 2)),
    "executor.weights.*": number(ge=0),
    "executor.emergency_times": numbers(gt=0, from_text=True),
    "executor.last_resort_times": numbers(gt=0, from_text=True),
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
    "observation.flow_cars": integer(ge=1, le=computed(_lane_ahead_label, lambda c: _cars_in_range(c, 1)),
                                     why="entries past those are always empty"),
    "observation.kinematics_vehicles": integer(
        ge=1, le=computed(_in_sight_label, lambda c: 1 + c["road"]["lanes"] * _cars_in_range(c, 2)),
        why="rows past those are always empty"),
    "observation.max_ttc": number(gt=0),
    "observation.max_tiv": number(gt=0),
    "observation.max_lateral_speed": number(gt=0),
    "observation.task_features": flag(),
    "observation.neighbour_offsets": flag(check=_scene_only),
    "observation.exit_range": number(gt=0),
    "observation.closure_range": number(gt=0),

    "reward.*": number(check=_finite_return),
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
