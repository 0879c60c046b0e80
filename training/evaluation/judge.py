"""The judge: incidents measured from an executed trace, the way the Udacity simulator judges.

It reads only the trace (ego and traffic map points at every 0.02 s tick, and the car sizes) and
shares no formula with the planner or the executor: speed, acceleration and jerk are finite
differences of the executed map points; the smoothed forms follow the simulator (speed averaged
over 0.2 s → tangential acceleration, plus v²·curvature of the driven path; jerk from 1 s
averages of that); collisions are overlaps of oriented rectangles; off-road and straddling come
from the executed d; on a Udacity-format map, also from the d of the simulator's own
piecewise-linear frame (:mod:`envs.sim.udacity_frame`), whose rules the simulator applies.

A closure's stationary blocks are in the traffic too (``info["others_static"]`` marks them): an
overlap with one is a *closure incursion*, counted apart from the collisions with cars (once per
entry, however many ticks it lasts), an incident of its own kind.

**Whose fault a collision was** (:func:`collision_faults`, the stream judge with a loop length):
each entry of the ego into an overlap with a car is classed from the trace's Frenet s, d over the
``FAULT_WINDOW`` (1 s, a driver's reaction time) up to the first overlapping tick:

1. *Lateral* — |Δd| of the two shrank by at least ``LATERAL_CLOSING`` in the window: one of them
   was moving across into the other's path (changing lanes into it, or still settling into the
   lane it cut into). Each one's part of the closing is its own lateral displacement towards
   the other; the ego is at fault when its part is at least half (a car that changes lanes into
   the ego and does most of the closing is at fault, not the ego).
2. *Rear-end* — otherwise both kept their lanes: the ego is at fault when it is the follower at
   contact (the other's s is ahead on the loop: the ego drove into an occupied gap) ...
3. *Rear-ended* — ... and, as the leader, only when it braked harder than ``BRAKE_LIMIT`` in the
   window (the fastest drop of its speed along the path, from the map points, averaged over a
   centred 0.2 s first): 3 m/s², the traffic's MOBIL ``safe_decel``, the most its drivers ever
   make a follower brake by their own manoeuvre, and over their comfortable IDM braking (b in
   [1.5, 2.5] m/s²). A follower keeping its headway is owed a leader that brakes no harder;
   braking harder than that (a brake check, or braking late for what was in view) is the ego's
   manoeuvre.
A tick at which the ego enters several cars counts once, at fault when it is for any of them, so
``at_fault_collisions`` never exceeds ``collisions`` (ticks of overlap).

**Comfort** (:func:`comfort_share`, nuPlan's ``ego_is_comfortable`` bounds): the share of ticks
with the longitudinal acceleration in [−4.05, 2.40] m/s², |lateral acceleration| ≤ 4.89 m/s² and
the jerk's magnitude ≤ 8.37 m/s³, from the map points averaged over a centred 0.2 s window (11
ticks) before differencing — raw 0.02 s third differences amplify a position's rounding 1/dt³
times. The heading that splits the acceleration is the trace's yaw (the direction of the executed
motion, kept at rest). nuPlan's yaw-rate, yaw-acceleration and longitudinal-jerk bounds are not
used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from envs.sim.lanes import lane_lines
from envs.sim.primitives import boxes_overlap
from envs.sim.road import load_road
from envs.sim.udacity_frame import SimulatorFrame, lane_verdict
from envs.units import MPH


FAULT_WINDOW = 1.0
"""s before the first overlapping tick over which a collision's cause is read (a reaction time)."""

LATERAL_CLOSING = 0.2
"""m: |Δd| shrinking by at least this in the window (a mean lateral speed of 0.2 m/s, the rate under
which the executor counts a lane change settled, ``executor.lane_done_rate``) makes a collision
lateral; a car keeping its lane moves across by centimetres, a lane change by 4 m in ~3 s."""

BRAKE_LIMIT = 3.0
"""m/s²: a leader braking harder than this in the window is at fault when rear-ended (the
traffic's MOBIL ``safe_decel`` in configs/traffic.yaml)."""

SMOOTHING = 0.2
"""s, the centred moving average taken before differencing (the comfort bounds' map points, the
speed whose drop is a fault's braking)."""

MIN_LON_ACCEL = -4.05
"""m/s², nuPlan's ``ego_is_comfortable`` least longitudinal acceleration (min_lon_accel)."""

MAX_LON_ACCEL = 2.40
"""m/s², nuPlan's ``ego_is_comfortable`` largest longitudinal acceleration (max_lon_accel)."""

MAX_LAT_ACCEL = 4.89
"""m/s², nuPlan's ``ego_is_comfortable`` largest |lateral acceleration| (max_abs_lat_accel)."""

MAX_JERK_MAGNITUDE = 8.37
"""m/s³, nuPlan's ``ego_is_comfortable`` largest jerk magnitude (max_abs_mag_jerk)."""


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
                + self.closures + self.sim_outside + self.sim_straddles)

    straddle_limit: float = 3.0
    closures: int = 0           # closure incursions: entries into an overlap with a closure's static block
    at_fault_collisions: int | None = None  # entry ticks into a car at the ego's fault (None: not attributed)
    # the Udacity simulator's own lane frame (a Udacity-format map's road.sim_frame; zeros without one)
    sim_outside: int = 0        # ticks with its d < 0.8 or > 11.2
    sim_straddles: int = 0      # runs of over 3 s inside a lane line's band, by its d
    sim_longest_band: float = 0.0  # s
    sim_d_range: tuple[float, float] | None = None  # m, its d's least and largest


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
    ol, ow = (np.ascontiguousarray(a[columns]) for a in _sizes(vehicle_size, others_size, np.shape(others["x"])[1]))
    return _overlap_flags(x, y, yaw, float(vehicle_size[0]), float(vehicle_size[1]), ox, oy, oyaw, ol, ow)


def _sizes(vehicle_size: tuple[float, float], others_size: tuple[np.ndarray, np.ndarray] | None,
           count: int) -> tuple[np.ndarray, np.ndarray]:
    """(N,) lengths and widths of the others [m]; without ``others_size``, the ego's size."""
    if others_size is None:
        return np.full(count, float(vehicle_size[0])), np.full(count, float(vehicle_size[1]))
    return tuple(np.asarray(a, dtype=float).reshape(count) for a in others_size)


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


@njit(cache=True)
def _overlap_pairs(x, y, yaw, length, width, ox, oy, oyaw, ol, ow) -> np.ndarray:
    """(ticks, N) bool: whether the ego's box overlaps each of the others' at each tick."""
    out = np.zeros(ox.shape, dtype=np.bool_)
    for k in range(ox.shape[0]):
        for c in range(ox.shape[1]):
            out[k, c] = boxes_overlap(x[k], y[k], yaw[k], length, width, ox[k, c], oy[k, c], oyaw[k, c], ol[c], ow[c],
                                      0.0)
    return out


def _entries(trace: dict, flags: np.ndarray, vehicle_size: tuple[float, float],
             others_size: tuple[np.ndarray, np.ndarray] | None, cars: np.ndarray,
             touching: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`collision_entries` from the trace's overlap ticks ``flags`` (of the ``cars``)."""
    count = len(cars)
    ticks = np.flatnonzero(flags)
    if not ticks.size:
        return ticks, ticks.copy(), np.zeros(count, dtype=bool)
    pick = {k: np.ascontiguousarray(np.asarray(trace[k], dtype=float)[ticks]) for k in ("x", "y", "yaw")}
    other = {k: np.ascontiguousarray(np.asarray(trace["others"][k], dtype=float)[ticks]) for k in ("x", "y", "yaw")}
    ol, ow = _sizes(vehicle_size, others_size, count)
    pairs = _overlap_pairs(pick["x"], pick["y"], pick["yaw"], float(vehicle_size[0]), float(vehicle_size[1]),
                           other["x"], other["y"], other["yaw"], ol, ow) & cars
    before = np.zeros_like(pairs)                      # each flagged tick's overlaps at the tick before it
    follows = np.flatnonzero(ticks[1:] == ticks[:-1] + 1) + 1
    before[follows] = pairs[follows - 1]
    if ticks[0] == 0 and touching is not None:
        before[0] = touching
    rows, columns = np.nonzero(pairs & ~before)
    after = pairs[-1] if ticks[-1] == len(flags) - 1 else np.zeros(count, dtype=bool)
    return ticks[rows], columns, after


def collision_entries(trace: dict, vehicle_size: tuple[float, float],
                      others_size: tuple[np.ndarray, np.ndarray] | None = None,
                      others_static: np.ndarray | None = None,
                      touching: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each entry of the ego into an overlap with a car (not a closure's block): ``(ticks, cars,
    touching_after)``, the tick and the others' column of every entry in tick order, and the (N,)
    overlaps at the trace's last tick; ``touching``, the (N,) overlaps at the tick before the
    trace (a stream's previous step; None: none)."""
    cars = ~static_mask(trace, others_static)
    flags = overlap_ticks(trace, vehicle_size, others_size, cars)
    return _entries(trace, flags, vehicle_size, others_size, cars, touching)


@dataclass(frozen=True)
class Collision:
    """One entry of the ego into an overlap with a car, and whose fault it was (module docstring)."""

    tick: int           # the first overlapping tick (index into the judged trace, or the stream's ticks)
    car: int            # the car's column in the trace's others
    kind: str           # "lateral", "rear-end" (the ego behind) or "rear-ended" (the ego ahead)
    at_fault: bool
    ego_share: float    # the ego's part of the lateral closing (NaN unless lateral)
    ego_brake: float    # m/s², the ego's hardest braking in the window (>= 0)


def _window_samples(seconds: float, dt: float) -> int:
    """Ticks in ``seconds``, at least 1."""
    return max(int(round(seconds / dt)), 1)


def _centred_samples(seconds: float, dt: float) -> int:
    """The odd number of ticks of a centred window spanning ``seconds`` (11 for 0.2 s at 0.02 s)."""
    return 2 * int(round(0.5 * seconds / dt)) + 1


def hardest_braking(x: np.ndarray, y: np.ndarray, dt: float = 0.02) -> float:
    """m/s² (>= 0): the fastest drop of the speed along the path given by the map points ``x, y``,
    the speed averaged over a centred ``SMOOTHING`` window (or all of it, when shorter) first."""
    speed = np.hypot(np.diff(x), np.diff(y)) / dt
    if len(speed) < 2:
        return 0.0
    smooth = _moving_average(speed, min(_centred_samples(SMOOTHING, dt), len(speed) - 1))
    return max(float(-np.min(np.diff(smooth))) / dt, 0.0) if len(smooth) > 1 else 0.0


def _ahead(ds: float, loop_length: float | None) -> float:
    """Δs [m] folded onto (−L/2, L/2] of the loop (as given without a loop length)."""
    if loop_length is None:
        return float(ds)
    half = 0.5 * loop_length
    return float(np.mod(ds + half, loop_length) - half)


def classify_collision(trace: dict, tick: int, car: int, loop_length: float | None, dt: float = 0.02) -> Collision:
    """Whose fault the ego's entry at ``tick`` into an overlap with the others' column ``car`` was,
    from the ``FAULT_WINDOW`` before it (the module docstring gives the rule). ``trace`` needs the
    ego's ``x, y, s, d`` and the others' ``s, d``; Δs is folded onto the loop of ``loop_length``
    (None: taken as it is)."""
    span = slice(max(tick - _window_samples(FAULT_WINDOW, dt), 0), tick + 1)
    ego_d, car_d = np.asarray(trace["d"], float)[span], np.asarray(trace["others"]["d"], float)[span, car]
    brake = hardest_braking(np.asarray(trace["x"], float)[span], np.asarray(trace["y"], float)[span], dt)
    closing = abs(car_d[0] - ego_d[0]) - abs(car_d[-1] - ego_d[-1])
    if closing >= LATERAL_CLOSING:
        # whose lateral motion towards the other closed |Δd|
        side = np.sign(car_d[0] - ego_d[0])
        ego_move = max(side * (ego_d[-1] - ego_d[0]), 0.0)
        car_move = max(-side * (car_d[-1] - car_d[0]), 0.0)
        share = ego_move / (ego_move + car_move)       # their sum is at least the closing
        return Collision(tick, car, "lateral", bool(share >= 0.5), float(share), brake)
    # both kept their lanes: the follower drove into the other, unless the leader braked too hard
    ahead = _ahead(trace["others"]["s"][tick, car] - trace["s"][tick], loop_length)
    if ahead > 0.0:
        return Collision(tick, car, "rear-end", True, math.nan, brake)
    return Collision(tick, car, "rear-ended", bool(brake > BRAKE_LIMIT), math.nan, brake)


def collision_faults(trace: dict, vehicle_size: tuple[float, float], loop_length: float | None,
                     others_size: tuple[np.ndarray, np.ndarray] | None = None,
                     others_static: np.ndarray | None = None, dt: float = 0.02) -> list[Collision]:
    """Every entry of the ego into an overlap with a car in one continuous ``trace``, classed."""
    ticks, cars, _ = collision_entries(trace, vehicle_size, others_size, others_static)
    return [classify_collision(trace, int(k), int(c), loop_length, dt) for k, c in zip(ticks, cars, strict=True)]


def at_fault_ticks(collisions: list[Collision]) -> int:
    """The entry ticks at which the ego was at fault for any of the cars it entered."""
    return len({c.tick for c in collisions if c.at_fault})


def comfort_share(trace: dict, dt: float = 0.02) -> float | None:
    """The share of ticks at which the ego is within nuPlan's comfort bounds (module docstring),
    from ``x, y, yaw``; None for a trace too short to measure (under 14 ticks at 0.02 s)."""
    n = _centred_samples(SMOOTHING, dt)
    x, y = (_moving_average(np.asarray(trace[k], float), n) for k in ("x", "y"))
    if len(x) < 4:
        return None
    p = np.column_stack([x, y])             # smoothed point j is the trace's tick j + n // 2
    accel = (p[2:-1] - 2.0 * p[1:-2] + p[:-3]) / dt**2           # at smoothed points 1 … m − 3
    jerk = np.hypot(*(np.diff(p, 3, axis=0) / dt**3).T)          # half a tick after each of those
    yaw = np.asarray(trace["yaw"], float)[n // 2 + 1:][:len(accel)]
    c, s = np.cos(yaw), np.sin(yaw)
    lon, lat = accel[:, 0] * c + accel[:, 1] * s, accel[:, 1] * c - accel[:, 0] * s
    ok = ((lon >= MIN_LON_ACCEL) & (lon <= MAX_LON_ACCEL) & (np.abs(lat) <= MAX_LAT_ACCEL)
          & (jerk <= MAX_JERK_MAGNITUDE))
    return float(np.mean(ok))


def _joined(recent: dict | None, trace: dict) -> dict:
    """The ego's ``x, y, s, d`` and the others' ``s, d`` of ``recent`` (the ticks kept from the
    steps before) followed by ``trace``'s: what :func:`classify_collision` reads."""
    ego = {k: np.asarray(trace[k], float) for k in ("x", "y", "s", "d")}
    others = {k: np.asarray(trace["others"][k], float) for k in ("s", "d")}
    if recent is not None and np.shape(recent["others"]["s"])[1] == others["s"].shape[1]:
        ego = {k: np.concatenate([recent[k], v]) for k, v in ego.items()}
        others = {k: np.concatenate([recent["others"][k], v]) for k, v in others.items()}
    return {**ego, "others": others}


def _last(recent: dict | None, trace: dict, keep: int) -> dict:
    """The last ``keep`` ticks of :func:`_joined` (of ``trace`` alone when it is that long)."""
    joined = _joined(recent if len(trace["s"]) < keep else None, trace)
    return {**{k: joined[k][-keep:].copy() for k in ("x", "y", "s", "d")},
            "others": {k: v[-keep:].copy() for k, v in joined["others"].items()}}


class StreamJudge:
    """Judges an episode step by step from ``info["trace"]``: keeps the ego's points (small),
    counts collisions and closure incursions chunk by chunk and drops the traffic's (large).

    Given the ``loop_length`` [m] it also classes every collision (:func:`classify_collision`),
    keeping the traffic's s, d of the last ``FAULT_WINDOW`` for a collision early in a step.
    """

    def __init__(self, loop_length: float | None = None, **limits) -> None:
        self.limits = limits
        self.loop_length = loop_length
        self._ego: dict[str, list[np.ndarray]] = {k: [] for k in ("t", "x", "y", "yaw", "s", "d", "speed")}
        self.collisions = 0
        self.closures = 0
        self.faults: list[Collision] = []   # each entry into a car, classed (with a loop length); ticks of the episode
        self._in_closure = False  # the last tick fed overlapped a block (an incursion going on)
        self._touching: np.ndarray | None = None  # (N,) the cars overlapped at the last tick fed
        self._recent: dict | None = None          # the last FAULT_WINDOW of s, d (and the ego's x, y)
        self._ticks = 0                           # ticks fed before this step
        self.vehicle_size: tuple[float, float] | None = None

    def feed(self, info: dict) -> None:
        trace = info["trace"]
        self.vehicle_size = info["vehicle_size"]
        for key in self._ego:
            self._ego[key].append(np.asarray(trace[key], float))
        size, static = info.get("others_size"), info.get("others_static")
        blocks = static_mask(trace, static)
        flags = overlap_ticks(trace, self.vehicle_size, size, ~blocks)
        self.collisions += int(flags.sum())
        if self.loop_length is not None:
            self._attribute(trace, flags, size, ~blocks)
        if blocks.any():
            inside = overlap_ticks(trace, self.vehicle_size, size, blocks)
            self.closures += entries(inside, self._in_closure)
            self._in_closure = bool(inside[-1]) if inside.size else self._in_closure

    def _attribute(self, trace: dict, flags: np.ndarray, size: tuple[np.ndarray, np.ndarray] | None,
                   cars: np.ndarray) -> None:
        """Class this step's entries into cars, from the window that reaches into the steps before."""
        dt = float(self.limits.get("dt", 0.02))
        touching = self._touching if self._touching is not None and len(self._touching) == len(cars) else None
        ticks, columns, self._touching = _entries(trace, flags, self.vehicle_size, size, cars, touching)
        if ticks.size:
            joined = _joined(self._recent, trace)
            offset = len(joined["s"]) - len(flags)
            for k, c in zip(ticks.tolist(), columns.tolist(), strict=True):
                judged = classify_collision(joined, offset + k, c, self.loop_length, dt)
                self.faults.append(replace(judged, tick=self._ticks + k))
        self._recent = _last(self._recent, trace, _window_samples(FAULT_WINDOW, dt))
        self._ticks += len(flags)

    def ego_trace(self) -> dict:
        return {k: np.concatenate(v) if v else np.zeros(0) for k, v in self._ego.items()}

    def verdict(self) -> "Verdict":
        v = judge(self.ego_trace(), self.vehicle_size, **self.limits)
        v.collisions, v.closures = self.collisions, self.closures
        v.at_fault_collisions = at_fault_ticks(self.faults) if self.loop_length is not None else None
        return v


def judge(trace: dict, vehicle_size: tuple[float, float], *, dt: float = 0.02,
          speed_limit: float = 50 * MPH, max_accel: float = 10.0, max_jerk: float = 50.0,
          smoothed_accel: float = 10.0, smoothed_jerk: float = 10.0, d_min: float = 0.8,
          d_max: float = 11.2, lane_width: float = 4.0, lanes: int = 3, straddle_limit: float = 3.0,
          others_size: tuple[np.ndarray, np.ndarray] | None = None,
          others_static: np.ndarray | None = None, loop_length: float | None = None,
          sim_frame: SimulatorFrame | None = None) -> Verdict:
    """Judge one continuous trace (``t, x, y, yaw, s, d, speed`` and ``others``, of which
    ``others_static`` marks a closure's blocks); with the ``loop_length`` [m] (and the others'
    ``s, d``) it also says which collisions were the ego's fault. With ``sim_frame`` (a
    Udacity-format map's :attr:`~envs.sim.road.Road.sim_frame`) the executed points are also
    judged by the simulator's own lane rules, in its frame (``sim_*`` of the verdict)."""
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
    at_fault = None
    if has_others and loop_length is not None:
        at_fault = at_fault_ticks(collision_faults(trace, vehicle_size, loop_length, others_size, others_static, dt))

    d = np.asarray(trace["d"], float)
    lines = lane_lines(float(lane_width), int(lanes))
    straddling = np.any(np.abs(d[:, None] - lines[None, :]) < 0.5 * vehicle_size[1], axis=1)
    longest, run = 0, 0
    for flag in straddling:
        run = run + 1 if flag else 0
        longest = max(longest, run)

    def worst(a: np.ndarray) -> float:
        return float(a.max()) if a.size else 0.0

    tol = 1e-9
    sim = {}
    if sim_frame is not None and n:
        lanes_sim = lane_verdict(sim_frame.path_frenet(x, y)[1], dt)
        sim = dict(sim_outside=lanes_sim.outside_ticks, sim_straddles=lanes_sim.straddles,
                   sim_longest_band=lanes_sim.longest_band, sim_d_range=(lanes_sim.min_d, lanes_sim.max_d))
    return Verdict(
        ticks=n, max_speed=worst(speed), max_accel=worst(acc), max_jerk=worst(jerk),
        max_smoothed_accel=worst(a_smooth), max_smoothed_jerk=worst(j_smooth),
        speed_violations=int(np.sum(speed > speed_limit + tol)),
        accel_violations=int(np.sum(acc > max_accel + tol)),
        jerk_violations=int(np.sum(jerk > max_jerk + tol)),
        smoothed_accel_violations=int(np.sum(a_smooth >= smoothed_accel)),
        smoothed_jerk_violations=int(np.sum(j_smooth >= smoothed_jerk)),
        collisions=collisions, off_road=int(np.sum((d <= d_min) | (d >= d_max))),
        longest_straddle=longest * dt, straddle_limit=straddle_limit, closures=closures,
        at_fault_collisions=at_fault, **sim)


def limits_from_config(config: dict) -> dict:
    """The judge's keyword arguments for an env config (its limits and road; on a Udacity-format
    map, the simulator's own lane frame too)."""
    lim, road = config["limits"], config["road"]
    extra = {}
    if config.get("map", "default") != "default":
        extra["sim_frame"] = load_road(config["map"], road["lanes"], float(road["lane_width"]),
                                       float(road["reference_step"])).sim_frame
    return dict(**extra, dt=float(config["dt"]), speed_limit=float(road["speed_limit_mph"]) * MPH,
                max_accel=lim["max_accel"], max_jerk=lim["max_jerk"], smoothed_accel=lim["smoothed_accel"],
                smoothed_jerk=lim["smoothed_jerk"], d_min=lim["road_d_min"], d_max=lim["road_d_max"],
                lane_width=road["lane_width"], lanes=road["lanes"], straddle_limit=lim["straddle_time"])
