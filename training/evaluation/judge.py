"""The judge: incidents measured from an executed trace, the way the Udacity simulator judges.

It reads only the trace (ego and traffic map points at every 0.02 s tick, and the car sizes) and
shares no formula with the planner or the executor: speed, acceleration and jerk are finite
differences of the executed map points; the smoothed forms follow the simulator (speed averaged
over 0.2 s → tangential acceleration, plus v²·curvature of the driven path; jerk from 1 s
averages of that); collisions are overlaps of oriented rectangles; off-road and straddling come
from the executed d.

A closure's stationary blocks are in the traffic too (``info["others_static"]`` marks them): an
overlap with one is a *closure incursion*, counted apart from the collisions with cars (once per
entry, however many ticks it lasts), an incident of its own kind.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from envs.sim.primitives import boxes_overlap
from envs.units import MPH


@dataclass
class Verdict:
    """Worst values and incident counts over a trace."""

    ticks: int
    max_speed: float            # m/s
    max_accel: float            # m/s², per tick
    max_jerk: float             # m/s³, per tick
    max_smoothed_accel: float   # m/s²
    max_smoothed_jerk: float    # m/s³
    speed_violations: int       # ticks over the limit
    accel_violations: int
    jerk_violations: int
    smoothed_accel_violations: int
    smoothed_jerk_violations: int
    collisions: int             # ticks with an overlap of another car
    off_road: int               # ticks outside (d_min, d_max)
    longest_straddle: float     # s

    @property
    def incidents(self) -> int:
        """Incidents of every kind (a straddle over the limit counts once, a closure incursion
        once per entry)."""
        return (self.speed_violations + self.accel_violations + self.jerk_violations
                + self.smoothed_accel_violations + self.smoothed_jerk_violations
                + self.collisions + self.off_road + int(self.longest_straddle > self.straddle_limit)
                + self.closures)

    straddle_limit: float = 3.0
    closures: int = 0           # closure incursions: entries into an overlap with a closure's static block


def _moving_average(x: np.ndarray, n: int) -> np.ndarray:
    """Trailing mean over n samples (valid part only)."""
    if len(x) < n:
        return np.empty(0)
    c = np.cumsum(np.concatenate([[0.0], x]))
    return (c[n:] - c[:-n]) / n


@njit(cache=True)
def _overlap_flags(x, y, yaw, length, width, ox, oy, oyaw, ol, ow) -> np.ndarray:
    """(ticks,) bool: whether the ego's box overlaps any of the others' at each tick."""
    flags = np.zeros(x.shape[0], dtype=np.bool_)
    for k in range(x.shape[0]):
        for c in range(ox.shape[1]):
            if boxes_overlap(x[k], y[k], yaw[k], length, width, ox[k, c], oy[k, c], oyaw[k, c], ol[c], ow[c], 0.0):
                flags[k] = True
                break
    return flags


def overlap_ticks(trace: dict, vehicle_size: tuple[float, float],
                  others_size: tuple[np.ndarray, np.ndarray] | None = None,
                  among: np.ndarray | None = None) -> np.ndarray:
    """(ticks,) bool: whether the ego's rectangle overlaps that of any of the others ``among``
    selects (a bool (N,) mask; None: all of them) at each tick of ``trace``. Others without a
    size (``others_size`` None) are the ego's size."""
    others = trace["others"]
    x, y, yaw = (np.ascontiguousarray(trace[k], dtype=float) for k in ("x", "y", "yaw"))
    columns = slice(None) if among is None or np.all(among) else np.asarray(among, dtype=bool)
    ox, oy, oyaw = (np.ascontiguousarray(np.asarray(others[k], dtype=float)[:, columns]) for k in ("x", "y", "yaw"))
    if ox.size == 0:
        return np.zeros(len(x), dtype=bool)
    if others_size is None:
        ol = np.full(ox.shape[1], float(vehicle_size[0]))
        ow = np.full(ox.shape[1], float(vehicle_size[1]))
    else:
        ol, ow = (np.ascontiguousarray(np.asarray(a, dtype=float)[columns]) for a in others_size)
    return _overlap_flags(x, y, yaw, float(vehicle_size[0]), float(vehicle_size[1]), ox, oy, oyaw, ol, ow)


def static_mask(trace: dict, others_static: np.ndarray | None) -> np.ndarray:
    """(N,) bool: which of the trace's others are a closure's static blocks (None: none, all cars)."""
    count = np.shape(trace["others"]["x"])[1]
    if others_static is None:
        return np.zeros(count, dtype=bool)
    return np.asarray(others_static, dtype=bool).reshape(count)


def count_collisions(trace: dict, vehicle_size: tuple[float, float],
                     others_size: tuple[np.ndarray, np.ndarray] | None = None,
                     others_static: np.ndarray | None = None) -> int:
    """Ticks at which the ego's rectangle overlaps any other car's (a closure's static blocks,
    marked by ``others_static``, are not cars: see :func:`count_closure_incursions`)."""
    cars = ~static_mask(trace, others_static)
    return int(overlap_ticks(trace, vehicle_size, others_size, cars).sum())


def entries(flags: np.ndarray, inside_before: bool = False) -> int:
    """The runs of True in ``flags`` (ticks), a run that goes on from before (``inside_before``)
    not counted again."""
    flags = np.asarray(flags, dtype=bool)
    if flags.size == 0:
        return 0
    before = np.concatenate([[inside_before], flags[:-1]])
    return int(np.sum(flags & ~before))


def count_closure_incursions(trace: dict, vehicle_size: tuple[float, float],
                             others_size: tuple[np.ndarray, np.ndarray] | None = None,
                             others_static: np.ndarray | None = None) -> int:
    """Closure incursions: the entries of the ego's rectangle into an overlap with a closure's
    static block (``others_static``; none without it)."""
    blocks = static_mask(trace, others_static)
    return entries(overlap_ticks(trace, vehicle_size, others_size, blocks)) if blocks.any() else 0


class StreamJudge:
    """Judges an episode step by step from ``info["trace"]``: keeps the ego's points (small),
    counts collisions and closure incursions chunk by chunk and drops the traffic's (large)."""

    def __init__(self, **limits) -> None:
        self.limits = limits
        self._ego: dict[str, list[np.ndarray]] = {k: [] for k in ("t", "x", "y", "yaw", "s", "d", "speed")}
        self.collisions = 0
        self.closures = 0
        self._in_closure = False  # the last tick fed overlapped a block (an incursion going on)
        self.vehicle_size: tuple[float, float] | None = None

    def feed(self, info: dict) -> None:
        trace = info["trace"]
        self.vehicle_size = info["vehicle_size"]
        for key in self._ego:
            self._ego[key].append(np.asarray(trace[key], float))
        size, static = info.get("others_size"), info.get("others_static")
        self.collisions += count_collisions(trace, self.vehicle_size, size, static)
        blocks = static_mask(trace, static)
        if blocks.any():
            inside = overlap_ticks(trace, self.vehicle_size, size, blocks)
            self.closures += entries(inside, self._in_closure)
            self._in_closure = bool(inside[-1]) if inside.size else self._in_closure

    def ego_trace(self) -> dict:
        return {k: np.concatenate(v) if v else np.zeros(0) for k, v in self._ego.items()}

    def verdict(self) -> "Verdict":
        v = judge(self.ego_trace(), self.vehicle_size, **self.limits)
        v.collisions, v.closures = self.collisions, self.closures
        return v


def judge(trace: dict, vehicle_size: tuple[float, float], *, dt: float = 0.02,
          speed_limit: float = 50 * MPH, max_accel: float = 10.0, max_jerk: float = 50.0,
          smoothed_accel: float = 10.0, smoothed_jerk: float = 10.0, d_min: float = 0.8,
          d_max: float = 11.2, lane_width: float = 4.0, lanes: int = 3, straddle_limit: float = 3.0,
          others_size: tuple[np.ndarray, np.ndarray] | None = None,
          others_static: np.ndarray | None = None) -> Verdict:
    """Judge one continuous trace (``t, x, y, yaw, s, d, speed`` and ``others``, of which
    ``others_static`` marks a closure's blocks)."""
    x, y = np.asarray(trace["x"], float), np.asarray(trace["y"], float)
    n = len(x)
    p = np.column_stack([x, y])
    v_vec = np.diff(p, axis=0) / dt
    speed = np.hypot(*v_vec.T)
    acc = np.hypot(*(np.diff(p, 2, axis=0) / dt**2).T) if n >= 3 else np.zeros(0)
    jerk = np.hypot(*(np.diff(p, 3, axis=0) / dt**3).T) if n >= 4 else np.zeros(0)

    # the simulator's smoothed forms: 0.2 s and 1 s windows
    w_short, w_long = max(int(round(0.2 / dt)), 1), max(int(round(1.0 / dt)), 1)
    heading = np.unwrap(np.arctan2(v_vec[:, 1], v_vec[:, 0])) if len(v_vec) else np.zeros(0)
    v_avg = _moving_average(speed, w_short)
    if len(v_avg) > w_short:
        a_tan = (v_avg[w_short:] - v_avg[:-w_short]) / (w_short * dt)
        yaw_rate = (heading[w_short:] - heading[:-w_short]) / (w_short * dt)
        yaw_rate = _moving_average(yaw_rate, w_short)
        m = min(len(a_tan), len(yaw_rate))
        a_norm = v_avg[w_short:][-m:] * yaw_rate[-m:]  # v²·κ = v·ψ̇
        a_smooth = np.hypot(a_tan[-m:], a_norm)
    else:
        a_smooth = np.zeros(0)
    a_avg = _moving_average(a_smooth, w_long)
    j_smooth = np.abs(a_avg[w_long:] - a_avg[:-w_long]) / (w_long * dt) if len(a_avg) > w_long else np.zeros(0)

    has_others = trace.get("others") is not None
    collisions = count_collisions(trace, vehicle_size, others_size, others_static) if has_others else 0
    closures = count_closure_incursions(trace, vehicle_size, others_size, others_static) if has_others else 0

    d = np.asarray(trace["d"], float)
    lines = lane_width * np.arange(1, lanes)
    straddling = np.any(np.abs(d[:, None] - lines[None, :]) < 0.5 * vehicle_size[1], axis=1)
    longest, run = 0, 0
    for flag in straddling:
        run = run + 1 if flag else 0
        longest = max(longest, run)

    def worst(a: np.ndarray) -> float:
        return float(a.max()) if a.size else 0.0

    tol = 1e-9
    return Verdict(
        ticks=n, max_speed=worst(speed), max_accel=worst(acc), max_jerk=worst(jerk),
        max_smoothed_accel=worst(a_smooth), max_smoothed_jerk=worst(j_smooth),
        speed_violations=int(np.sum(speed > speed_limit + tol)),
        accel_violations=int(np.sum(acc > max_accel + tol)),
        jerk_violations=int(np.sum(jerk > max_jerk + tol)),
        smoothed_accel_violations=int(np.sum(a_smooth >= smoothed_accel)),
        smoothed_jerk_violations=int(np.sum(j_smooth >= smoothed_jerk)),
        collisions=collisions, off_road=int(np.sum((d <= d_min) | (d >= d_max))),
        longest_straddle=longest * dt, straddle_limit=straddle_limit, closures=closures)


def limits_from_config(config: dict) -> dict:
    """The judge's keyword arguments for an env config (its limits and road)."""
    lim, road = config["limits"], config["road"]
    return dict(dt=float(config["dt"]), speed_limit=float(road["speed_limit_mph"]) * MPH,
                max_accel=lim["max_accel"], max_jerk=lim["max_jerk"], smoothed_accel=lim["smoothed_accel"],
                smoothed_jerk=lim["smoothed_jerk"], d_min=lim["road_d_min"], d_max=lim["road_d_max"],
                lane_width=road["lane_width"], lanes=road["lanes"], straddle_limit=lim["straddle_time"])
