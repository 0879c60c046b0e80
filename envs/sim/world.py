"""The world: 0.02 s ticks of the ego following its committed points while the traffic moves.

The ego is driven like the Udacity simulator drives it: a "perfect controller" that visits every
committed point, one per tick. Whoever plans (the stand-in cruise controller, later the JMT
executor) commits Frenet points ahead of the ego; the world turns them into map points, moves
the ego onto the next one each tick, steps the traffic (which sees the ego as a leader and
follower like any other car), and keeps the books: collisions of oriented rectangles, leaving
the road, straddling a lane line, distance, laps, and an optional trace of every tick.

One compiled kernel runs the ticks of a :meth:`World.advance` call. Its state travels as named
groups: the ego vector (indices ``X`` … ``MAX_JERK``), the :class:`CommittedPath`, the
:class:`WorldRules`, the :class:`Watch` of the call, the :class:`TraceRows` to fill, the road's
:class:`~envs.sim.road.RoadPieces` and the traffic's kernel groups (``envs.sim.traffic``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from envs.sim.compile_notice import announce_if_cold
from envs.sim.driving_rules import count_before
from envs.sim.lanes import lane_lines
from envs.sim.primitives import KERNEL_ONLY, Specialised, boxes_overlap, copy_rows, horner, locate
from envs.sim.road import Road, RoadPieces, loop_wrap
from envs.sim.traffic import Traffic
from envs.sim.traffic_config import resolve_traffic_config
from envs.sim.traffic_state import NO_RUNTIME, CarState, Closures, DriverParams, LaneGeometry, ModelConstants, Scratch
from envs.sim.traffic_tick import tick

# layout of the ego state vector the kernel updates in place
X, Y, YAW, S, D, SPEED, TIME, PROGRESS, DISTANCE, STRADDLE, ACCEL, JERK, MAX_ACCEL, MAX_JERK = range(14)
# layout of the per-call event counters
EV_TICKS, EV_COLLISION, EV_OFF_ROAD, EV_STRADDLE, EV_TRIGGER, EV_HARD_BRAKE = range(6)

CURVATURE_MARGIN = 1.05
"""Factor on the road's sampled largest curvature in :func:`collision_reach`: κ is sampled every
0.5 m, and between samples a quintic piece may curve a little more; 5 % on κ moves the reach by
well under 1 %."""


class WorldRules(NamedTuple):
    """The constants of the books, from the env config (``dt``, ``ego``, ``limits``)."""

    dt: float               # s, one tick
    ego_length: float       # m
    ego_width: float        # m
    d_min: float            # m, the ego is off the road at d <= d_min ...
    d_max: float            # m, ... or d >= d_max
    straddle_limit: float   # s, longest stretch across a lane line
    hard_brake: float       # m/s², a follower braking harder than this was made to brake hard
    collision_reach: float  # m, |Δs| beyond which no car can touch the ego (collision_reach)
    lane_lines: np.ndarray  # (lanes - 1,) m, d of the lines between lanes


class CommittedPath(NamedTuple):
    """The committed points and what has been executed of them."""

    path: np.ndarray        # (n, 4) x, y, s, d of the committed points
    next_index: np.ndarray  # (1,) int64, the next point the ego moves onto
    history: np.ndarray     # (128, 2) the last executed map points, a ring: ...
    newest: np.ndarray      # (1,) int64, ... the row of the newest (the oldest follows it)


class Watch(NamedTuple):
    """What ends an :meth:`World.advance` call early besides a collision or leaving the road."""

    stop_on_trigger: bool  # stop after a tick at which the watched lane triggered
    lane: int              # the watched lane (-1: none)
    within: float          # m, |Δs| of the cars watched
    brake_trigger: float   # m/s², a leader in the lane braking harder than this triggers


class TraceRows(NamedTuple):
    """Where the kernel writes one row per tick when ``record`` (see :meth:`World.take_trace`)."""

    record: bool
    ego: np.ndarray     # (ticks, 7) t, x, y, yaw, s, d, speed
    others: np.ndarray  # (5, ticks, N) x, y, yaw, s, d of every car


def collision_reach(ego_radius: float, car_radius: float, max_curvature: float, max_offset: float) -> float:
    """The largest |Δs| [m] at which a car can touch the ego: the collision check's broad phase.

    Two boxes cannot overlap while their centres are farther apart than the sum R of their
    circumscribed radii. Let the ego be at station s₁ (any offset) and a car at s₂ = s₁ + Δs,
    offset |d₂| <= ``max_offset`` = D, on a reference line with |κ| <= ``max_curvature`` = K.
    Projected on the ego's tangent t₁, the car is ahead by
    ``∫cos(θ(u) − θ₁) du + d₂ sin(θ₂ − θ₁) >= sin(KΔs)/K − D sin(KΔs) = sin(KΔs)(1 − KD)/K``
    (the ego's own offset lies along the normal and drops out; valid for KΔs <= π/2). So no
    overlap is possible beyond ``Δs = asin(R K / (1 − KD)) / K``. Returns inf (check every car)
    when the road is too tight for the bound to hold. Like any bound in Δs it assumes the loop
    does not come back near itself (a self-intersecting map would).

    On the default loop (K ≈ 1/122 m, D = 12 m, R ≈ 5.3 m) this is about 5.9 m, so fewer cars
    reach the exact test than with the fixed 12 m it replaces, and every one that can touch
    the ego still does: the same hits, bit for bit.
    """
    reach = ego_radius + car_radius
    if max_curvature <= 0.0:
        return reach
    stretch = 1.0 - max_curvature * max_offset
    if stretch <= 0.0 or reach * max_curvature >= stretch:
        return math.inf
    return math.asin(reach * max_curvature / stretch) / max_curvature


# --- the phases of one tick -----------------------------------------------------------------------

@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def _pose(pieces: RoadPieces, s: float, d: float) -> tuple[float, float, float]:
    """Map position and road heading at (s, d) (the road's quintic pieces, inlined)."""
    cx, cy = pieces.cx, pieces.cy
    i, t = locate(s, pieces.step, cx.shape[0])
    x, dx, _, _ = horner(cx, i, t)
    y, dy, _, _ = horner(cy, i, t)
    norm = math.sqrt(dx * dx + dy * dy)
    return x + d * dy / norm, y - d * dx / norm, math.atan2(dy, dx)


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
def _move_ego(ego: np.ndarray, x: float, y: float, s: float, d: float, dt: float, loop_length: float) -> None:
    """The ego onto its next committed point: heading, speed, progress and distance of the move."""
    half_loop = 0.5 * loop_length
    dx, dy = x - ego[X], y - ego[Y]
    moved = math.sqrt(dx * dx + dy * dy)
    if moved > 1e-9:  # a car at rest keeps its heading (1 nm: rounding, not motion)
        ego[YAW] = math.atan2(dy, dx)
    ego[SPEED] = moved / dt
    ego[PROGRESS] += (s - ego[S] + half_loop) % loop_length - half_loop
    ego[DISTANCE] += moved
    ego[X], ego[Y], ego[S], ego[D] = x, y, s, d
    ego[TIME] += dt


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
def _back(row: int, k: int, m: int) -> int:
    """The row k places before ``row`` in a ring of m rows (k < m)."""
    return row - k if row >= k else row - k + m


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
def _measure_accel_jerk(ego: np.ndarray, committed: CommittedPath, x: float, y: float, dt: float) -> None:
    """Acceleration and jerk of what was executed, from the last map points themselves (kept in
    a ring, so a tick writes one point instead of shifting them all)."""
    history = committed.history
    m = history.shape[0]
    p1 = _back(committed.newest[0], m - 1, m)  # one row on
    committed.newest[0] = p1
    history[p1, 0], history[p1, 1] = x, y
    p2, p3, p4 = _back(p1, np.int64(1), m), _back(p1, np.int64(2), m), _back(p1, np.int64(3), m)
    ax = history[p1, 0] - 2.0 * history[p2, 0] + history[p3, 0]
    ay = history[p1, 1] - 2.0 * history[p2, 1] + history[p3, 1]
    ego[ACCEL] = math.sqrt(ax * ax + ay * ay) / (dt * dt)
    jx = history[p1, 0] - 3.0 * history[p2, 0] + 3.0 * history[p3, 0] - history[p4, 0]
    jy = history[p1, 1] - 3.0 * history[p2, 1] + 3.0 * history[p3, 1] - history[p4, 1]
    ego[JERK] = math.sqrt(jx * jx + jy * jy) / (dt * dt * dt)
    ego[MAX_ACCEL] = max(ego[MAX_ACCEL], ego[ACCEL])
    ego[MAX_JERK] = max(ego[MAX_JERK], ego[JERK])


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
def _signed_ds(s: float, ego_s: float, loop_length: float) -> float:
    """Shortest signed distance along the loop from the ego's station to s (both in [0, L))."""
    ds = s - ego_s  # one fold gives the shortest signed distance (selects: the cars come in no order of s)
    ds = ds - loop_length if ds > 0.5 * loop_length else ds
    return ds + loop_length if ds < -0.5 * loop_length else ds


ORDER_SLACK = 1e-6
"""m added to the tick's farthest move when the watch trusts the traffic's order of s: the
rounding of the stations, not a distance anyone drives."""


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
def _largest(x: np.ndarray) -> float:
    """The largest of the non-negative ``x`` (0 if empty), in four independent running maxima
    (one would chain every comparison on the last)."""
    m0 = m1 = m2 = m3 = 0.0
    i, n = 0, x.shape[0]
    while i + 4 <= n:
        m0, m1, m2, m3 = max(m0, x[i]), max(m1, x[i + 1]), max(m2, x[i + 2]), max(m3, x[i + 3])
        i += 4
    while i < n:
        m0 = max(m0, x[i])
        i += 1
    return max(max(m0, m1), max(m2, m3))


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
def _watch_car(c: int, ds: float, ego: np.ndarray, rules: WorldRules, watch: Watch, pieces: RoadPieces,
               cars: CarState, d_dot: np.ndarray, seen: tuple[bool, bool, int, float]) -> tuple[bool, bool, int, float]:
    """One car (``ds`` ahead of the ego along the loop) into what the watch has seen so far:
    (hit, triggered, follower, the follower's ds)."""
    hit, triggered, follower, follower_ds = seen
    if ds < 0.0 and (ds > follower_ds or (ds == follower_ds and c < follower)) \
            and abs(cars.d[c] - ego[D]) < 0.5 * (cars.width[c] + rules.ego_width):
        follower, follower_ds = c, ds  # the car right behind the ego in its path (ties: the lowest index)
    if cars.lane[c] == watch.lane and abs(ds) < watch.within:
        # a car cutting into the ego's lane, or its leader braking harder than foreseen
        if cars.began_change[c] or (ds > 0.0 and cars.a[c] < -watch.brake_trigger):
            triggered = True
    if not hit and abs(ds) <= rules.collision_reach:  # the exact test only for cars within reach
        px, py, heading = _pose(pieces, cars.s[c], cars.d[c])
        yaw = heading - math.atan2(d_dot[c], cars.v[c])
        hit = boxes_overlap(ego[X], ego[Y], ego[YAW], rules.ego_length, rules.ego_width, px, py, yaw,
                            cars.length[c], cars.width[c], 0.0)
    return hit, triggered, follower, follower_ds


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def _watch_cars(ego: np.ndarray, rules: WorldRules, watch: Watch, pieces: RoadPieces, cars: CarState,
                scratch: Scratch) -> tuple[bool, bool, int]:
    """Whether a car's box overlaps the ego's, whether the watched lane triggered, and the car
    right behind the ego in its path (-1: none).

    Only the cars near the ego are looked at, walking the traffic's order of s out from the
    ego's place in it. The order was sorted at the start of this tick, and no car moved farther
    forward since than the largest of ``scratch.travel``, so once a car is farther than the watch's reach
    plus that move, every car beyond it in the walk is out of reach too (and, walking back,
    behind the follower found). The same cars as a pass over all of them, in a few dozen steps.
    """
    n_cars = cars.d.shape[0]
    order, s, loop_length = scratch.order, cars.s, pieces.length
    slack = _largest(scratch.travel) + ORDER_SLACK
    reach = max(rules.collision_reach, watch.within if watch.lane >= 0 else 0.0)
    seen = (np.bool_(False), np.bool_(False), np.int64(-1), -1e9)  # no follower yet: any car behind is nearer than 1e9 m
    start = count_before(order, n_cars, s, ego[S])
    j = start if start < n_cars else 0
    for _ in range(n_cars):  # ahead
        c = order[j]
        ds = _signed_ds(s[c], ego[S], loop_length)
        if ds > reach + slack:
            break
        seen = _watch_car(c, ds, ego, rules, watch, pieces, cars, scratch.d_dot, seen)
        j = j + 1 if j + 1 < n_cars else 0
    j = start - 1 if start > 0 else n_cars - 1
    for _ in range(n_cars):  # behind, until out of reach and behind the follower found
        c = order[j]
        ds = _signed_ds(s[c], ego[S], loop_length)
        if ds < -(reach + slack) and seen[2] >= 0 and ds < seen[3] - slack:
            break
        seen = _watch_car(c, ds, ego, rules, watch, pieces, cars, scratch.d_dot, seen)
        j = j - 1 if j > 0 else n_cars - 1
    return seen[0], seen[1], seen[2]


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
def _keep_books(ego: np.ndarray, rules: WorldRules, events: np.ndarray, hit: bool, triggered: bool,
                follower: int, cars: CarState) -> bool:
    """Count this tick's events: straddling a lane line, leaving the road (returned), collision,
    trigger, and the follower made to brake hard."""
    d = ego[D]
    off_road = not (rules.d_min < d < rules.d_max)
    straddling = False
    for line in rules.lane_lines:
        if abs(d - line) < 0.5 * rules.ego_width:
            straddling = True
    ego[STRADDLE] = ego[STRADDLE] + rules.dt if straddling else 0.0
    events[EV_TICKS] += 1
    events[EV_COLLISION] += hit
    events[EV_OFF_ROAD] += off_road
    events[EV_STRADDLE] += ego[STRADDLE] > rules.straddle_limit + 1e-9  # 1e-9 s: float sums of dt
    events[EV_TRIGGER] += triggered
    if follower >= 0 and cars.a[follower] < -rules.hard_brake:
        events[EV_HARD_BRAKE] += 1  # the ego made its follower brake hard
    return off_road


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
def _trace_row(r: int, ego: np.ndarray, rows: TraceRows, pieces: RoadPieces, cars: CarState,
               d_dot: np.ndarray) -> None:
    """Row r of the trace: the ego and the map pose of every car."""
    rows.ego[r, 0], rows.ego[r, 1], rows.ego[r, 2] = ego[TIME], ego[X], ego[Y]
    rows.ego[r, 3], rows.ego[r, 4] = ego[YAW], loop_wrap(ego[S], pieces.length)
    rows.ego[r, 5], rows.ego[r, 6] = ego[D], ego[SPEED]
    others = rows.others
    for c in range(cars.d.shape[0]):
        px, py, heading = _pose(pieces, cars.s[c], cars.d[c])
        others[0, r, c], others[1, r, c] = px, py
        others[2, r, c] = heading - math.atan2(d_dot[c], cars.v[c]) if d_dot[c] != 0.0 else heading
        others[3, r, c], others[4, r, c] = cars.s[c], cars.d[c]


# nogil: envs stepped in threads of one process overlap here (training.vec_envs.ThreadVecEnv)
@njit(cache=True, error_model="numpy", nogil=True, **NO_RUNTIME)
def advance_ticks(n_ticks: int, ego: np.ndarray, committed: CommittedPath, rules: WorldRules, watch: Watch,
             events: np.ndarray, rows: TraceRows, pieces: RoadPieces, cars: CarState, drivers: DriverParams,
             geometry: LaneGeometry, model: ModelConstants, scratch: Scratch, first_row: int) -> None:
    """Run up to ``n_ticks`` ticks: ego to its next point, traffic IDM/MOBIL, the books (the
    trace from row ``first_row`` of ``rows`` on).

    Stops early (after the tick) on a collision or leaving the road, and, with
    ``watch.stop_on_trigger``, when a car within ``watch.within`` begins a lane change into
    ``watch.lane`` (the executor then replans).
    """
    for j in range(events.shape[0]):
        events[j] = 0
    ego[MAX_ACCEL] = ego[MAX_JERK] = 0.0  # the most of this call
    path = committed.path
    for _ in range(n_ticks):
        i = committed.next_index[0]
        if i >= path.shape[0]:
            break
        committed.next_index[0] = i + 1
        x, y, s, d = path[i, 0], path[i, 1], path[i, 2], path[i, 3]
        _move_ego(ego, x, y, s, d, rules.dt, pieces.length)
        _measure_accel_jerk(ego, committed, x, y, rules.dt)
        # the traffic sees the ego as car index N, in the lane its plan ends in as well
        tick(rules.dt, s, d, path[path.shape[0] - 1, 3], ego[SPEED], rules.ego_length, rules.ego_width, cars,
             drivers, geometry, model, scratch)
        hit, triggered, follower = _watch_cars(ego, rules, watch, pieces, cars, scratch)
        off_road = _keep_books(ego, rules, events, hit, triggered, follower, cars)
        if rows.record:
            _trace_row(first_row + events[EV_TICKS] - 1, ego, rows, pieces, cars, scratch.d_dot)
        if hit or off_road or (watch.stop_on_trigger and triggered):
            break


_advance_specialised = Specialised(advance_ticks)


@njit(cache=True, nogil=True)
def joined_path(kept: np.ndarray, s: np.ndarray, d: np.ndarray, xy: np.ndarray, loop_length: float):
    """(finite, path): whether every new s and d is finite (if not, the path is left unfinished),
    and the committed path (k + n, 4): the ``kept`` rows (of :meth:`World.pending`), then x, y, s
    folded onto the loop (``Road.wrap``'s bits) and d of the new points. (Compiled: a commit runs
    at every plan; the executor calls it inside its own compiled plan, and hands the path to
    :meth:`World.commit_path`.)"""
    k, n = kept.shape[0], s.shape[0]
    path = np.empty((k + n, 4))
    copy_rows(path, np.int64(0), kept)
    for i in range(n):
        if not (math.isfinite(s[i]) and math.isfinite(d[i])):
            return False, path
        path[k + i, 0], path[k + i, 1] = xy[i, 0], xy[i, 1]
        path[k + i, 2], path[k + i, 3] = loop_wrap(s[i], loop_length), d[i]
    return True, path


@dataclass
class TickEvents:
    """What happened in the ticks of one :meth:`World.advance` call."""

    ticks: int = 0
    collision: bool = False
    off_road: bool = False
    straddle_exceeded: bool = False
    triggered: bool = False    # a car near the ego began a lane change into the watched lane
    follower_hard_brakes: int = 0  # ticks at which the ego's follower braked harder than limits.follower_hard_brake


def _ego_property(index: int, doc: str) -> property:
    def get(self) -> float:
        return float(self._ego[index])
    return property(get, doc=doc)



class World:
    """Ego + traffic on a road; advanced by :meth:`advance` (or one :meth:`tick`).

    Every array is stored once (the ego vector, the :class:`CommittedPath`, the traffic's kernel
    groups), so ``copy.deepcopy`` and pickle give a world that runs on like the original, bit for
    bit.
    """

    # executed points kept for measuring: the simulator's smoothed jerk spans 1.2 s of ticks
    _HISTORY = 128

    x = _ego_property(X, "m, map position of the ego")
    y = _ego_property(Y, "m")
    yaw = _ego_property(YAW, "rad, heading of the ego's motion")
    s = _ego_property(S, "m, Frenet s of the ego (wrapped)")
    d = _ego_property(D, "m, Frenet d of the ego")
    speed = _ego_property(SPEED, "m/s, executed (Cartesian) speed")
    time = _ego_property(TIME, "s since reset")
    progress = _ego_property(PROGRESS, "m along the reference line since reset (unwrapped)")
    distance = _ego_property(DISTANCE, "m of the ego's Cartesian path since reset")
    straddle_time = _ego_property(STRADDLE, "s across a lane line, current stretch")
    max_accel_seen = _ego_property(MAX_ACCEL, "m/s², the most of ``accel`` in the last advance call")
    max_jerk_seen = _ego_property(MAX_JERK, "m/s³, the most of ``jerk`` in the last advance call")
    accel = _ego_property(ACCEL, "m/s², |second difference| of the last three executed points")
    jerk = _ego_property(JERK, "m/s³, |third difference| of the last four executed points")

    def __init__(self, road: Road, config: dict, rng: np.random.Generator, traffic_config: dict | None = None, *,
                 ego_start: tuple[float, int] | None = None, closures: Closures | None = None) -> None:
        announce_if_cold(tick, advance_ticks)  # the first world of a process on a new machine compiles them
        self.road = road
        self.config = config
        ego = config["ego"]
        limits = config["limits"]
        # (an env passes the one it resolved at its first reset: resolving takes ~1.5 ms, most of a reset)
        self.traffic_config = traffic_config if traffic_config is not None else resolve_traffic_config(
            config["traffic"], config["vehicles_count"], road.length, road.lanes)
        # (a task may draw the ego's start: ``ego_start`` = (s, lane))
        start_s, start_lane = (ego["initial_s"], ego["initial_lane"]) if ego_start is None else ego_start
        s0 = float(road.wrap(start_s))
        d0 = float(road.lane_center(start_lane))
        self.traffic = Traffic(road, self.traffic_config, rng, s0, int(start_lane),
                               clear_behind=float(ego["clear_zone_behind"]),
                               clear_ahead=float(ego["clear_zone_ahead"]), closures=closures)
        drivers = self.traffic_config["drivers"]
        ego_length, ego_width = float(ego["length"]), float(ego["width"])
        # the longest body on the road bounds the reach: trucks and a closure's blocks outgrow the cars
        longest = max(drivers["length"][1], float(self.traffic.length.max(initial=0.0)))
        widest = max(drivers["width"][1], float(self.traffic.width.max(initial=0.0)))
        reach = collision_reach(0.5 * math.hypot(ego_length, ego_width), 0.5 * math.hypot(longest, widest),
                                CURVATURE_MARGIN * road.max_curvature, road.width)
        self.rules = WorldRules(
            dt=float(config["dt"]), ego_length=ego_length, ego_width=ego_width,
            d_min=float(limits["road_d_min"]), d_max=float(limits["road_d_max"]),
            straddle_limit=float(limits["straddle_time"]), hard_brake=float(limits["follower_hard_brake"]),
            collision_reach=reach, lane_lines=lane_lines(float(road.lane_width), int(road.lanes)))

        x, y, heading, _ = road.frame(s0, d0)
        self._ego = np.zeros(14)
        self._ego[[X, Y, YAW, S, D, SPEED]] = float(x), float(y), float(heading), s0, d0, float(ego["initial_speed"])
        self.ticks = 0
        # as if it had been moving at its initial speed, so the first ticks measure no false jolt:
        # at offset d0 a speed v is ṡ = v / (1 + κ·d0) along the reference line (as the executor starts)
        s_dot = self.speed / (1.0 + float(road.curvature(s0)) * d0)
        hx, hy = road.to_xy(s0 - s_dot * self.dt * np.arange(self._HISTORY - 1, -1, -1), d0)
        # no committed points yet (columns: x, y, s, d)
        self._committed = CommittedPath(path=np.empty((0, 4)), next_index=np.zeros(1, dtype=np.int64),
                                        history=np.column_stack([hx, hy]),
                                        newest=np.array([self._HISTORY - 1], dtype=np.int64))
        self.recording = bool(config["record_trace"])
        self._trace_chunks: list[tuple[np.ndarray, np.ndarray]] = []
        # built once, not per advance call: the kernel's event counters and the empty trace rows
        self._events = np.zeros(6, dtype=np.int64)
        self._no_trace = TraceRows(False, np.empty((0, 7)), np.empty((5, 0, self.traffic.count)))

    @property
    def dt(self) -> float:
        """s, one tick."""
        return self.rules.dt

    @property
    def ego_length(self) -> float:
        """m."""
        return self.rules.ego_length

    @property
    def ego_width(self) -> float:
        """m."""
        return self.rules.ego_width

    # --- the committed path ---------------------------------------------------------------

    @property
    def remaining(self) -> int:
        """Committed points the ego has not reached yet."""
        return len(self._committed.path) - int(self._committed.next_index[0])

    def pending(self) -> np.ndarray:
        """The remaining committed points as an (n, 4) array of x, y, s, d."""
        return self._committed.path[int(self._committed.next_index[0]):]

    def commit(self, s: np.ndarray, d: np.ndarray, keep: int | None = None, xy: np.ndarray | None = None) -> None:
        """Keep the next ``keep`` committed points (all if None) and append the points (s, d)
        (whose map points ``xy`` (n, 2) the caller may pass if it has them already)."""
        s = np.asarray(s, dtype=np.float64)
        d = np.asarray(d, dtype=np.float64)
        if s.shape != d.shape or s.ndim != 1:
            raise ValueError("commit needs 1-D s and d arrays of one length")
        kept = self.pending() if keep is None else self.pending()[:max(int(keep), 0)]
        if xy is None and np.isfinite(s).all() and np.isfinite(d).all():  # (others are refused below, unmapped)
            xy = np.column_stack(self.road.to_xy(s, d))
        elif xy is not None:
            xy = np.asarray(xy, dtype=np.float64)
            if xy.shape != (len(s), 2):
                raise ValueError(f"commit: xy must be the ({len(s)}, 2) map points of (s, d), got shape {xy.shape}")
        finite, path = (False, None) if xy is None else joined_path(kept, s, d, xy, self.road.length)
        if not finite:
            raise ValueError("committed points must be finite")
        self.commit_path(path)

    def commit_path(self, path: np.ndarray, driven: bool = False) -> None:
        """Make ``path`` the committed points: a C-ordered float64 (n, 4) array of x, y, s, d that
        :func:`joined_path` built from this world's pending points (not checked here); with
        ``driven``, one that a compiled caller committed and drove on already (its next index
        stands)."""
        committed = self._committed
        if not driven:
            committed.next_index[0] = 0
        # (built, not ``_replace``d: a plan commits twice a decision, and _replace costs ~1.5 µs)
        self._committed = CommittedPath(path, committed.next_index, committed.history, committed.newest)

    def executed_ring(self) -> tuple[np.ndarray, int]:
        """The last 128 executed map points as the world keeps them, a ring (128, 2), and the row
        of the newest (the oldest follows it): :meth:`executed_xy` without the copy."""
        return self._committed.history, int(self._committed.newest[0])

    def executed_xy(self, n: int) -> np.ndarray:
        """The last ``n`` executed map points (n, 2), oldest first (n <= 128)."""
        history, newest = self._committed.history, int(self._committed.newest[0])
        n = min(max(int(n), 0), len(history))
        return history[np.arange(newest - n + 1, newest + 1) % len(history)]

    # --- ticks ------------------------------------------------------------------------------

    def advance(self, n_ticks: int, *, watch_lane: int = -1, watch_range: float = 0.0,
                brake_trigger: float = 2.0) -> TickEvents:
        """Run up to ``n_ticks`` ticks; stop early on a collision, off road, or (with a
        ``watch_lane``) when a car within ``watch_range`` begins a lane change into it or, ahead
        in it, brakes harder than ``brake_trigger`` m/s²."""
        remaining = self.remaining
        if remaining == 0:
            raise RuntimeError(f"World.advance: the ego has no committed points left at t = {self.time:.2f} s: "
                               "commit points ahead of it (World.commit) before each tick")
        n_ticks = min(int(n_ticks), remaining)
        tr = self.traffic
        events = self._events  # zeroed by the kernel
        rows = self.trace_rows(n_ticks)
        watch = Watch(watch_lane >= 0, int(watch_lane), float(watch_range), float(brake_trigger))
        _advance_specialised(n_ticks, self._ego, self._committed, self.rules, watch, events, rows, self.road.pieces,
                             tr.cars, tr.drivers, tr.geometry, tr.model, tr.scratch, 0)
        done, collision, off_road, straddle, triggered, hard_brakes = events.tolist()
        self.ran(done, rows)
        return TickEvents(ticks=done, collision=collision > 0, off_road=off_road > 0, straddle_exceeded=straddle > 0,
                          triggered=triggered > 0, follower_hard_brakes=hard_brakes)

    def trace_rows(self, n_ticks: int) -> TraceRows:
        """Where the kernel records ``n_ticks`` ticks (nothing unless the world records a trace)."""
        if self.recording:
            return TraceRows(True, np.empty((n_ticks, 7)), np.empty((5, n_ticks, self.traffic.count)))
        return self._no_trace

    def kernel_groups(self) -> tuple:
        """What :func:`advance_ticks` reads and updates besides the call's own watch and trace rows:
        (ego, committed path, rules, events, road pieces, and the traffic's cars, drivers,
        geometry, model, scratch), for a compiled caller that runs ticks itself (and then reports
        them: :meth:`commit_path`, :meth:`ran`)."""
        tr = self.traffic
        return (self._ego, self._committed, self.rules, self._events, self.road.pieces, tr.cars, tr.drivers,
                tr.geometry, tr.model, tr.scratch)

    def ran(self, done: int, rows: TraceRows) -> None:
        """Count in ``done`` ticks that a kernel ran, and their trace rows."""
        self.ticks += done
        if self.recording:
            self._trace_chunks.append((rows.ego[:done], rows.others[:, :done]))

    def tick(self) -> TickEvents:
        """Move the ego to its next committed point and the traffic by one tick."""
        return self.advance(1)

    def touching(self) -> np.ndarray:
        """Indices of the traffic entries (cars and blocks) whose box overlaps the ego's now."""
        tr = self.traffic
        near = np.flatnonzero(np.abs(self.road.ds(tr.s, self.s)) <= self.rules.collision_reach)
        if near.size == 0:
            return near
        x, y, yaw = self.traffic_poses(near)
        hit = [boxes_overlap(self.x, self.y, self.yaw, self.ego_length, self.ego_width, float(x[j]), float(y[j]),
                             float(yaw[j]), float(tr.length[c]), float(tr.width[c]), 0.0) for j, c in enumerate(near)]
        return near[np.asarray(hit, dtype=bool)]

    def traffic_poses(self, index: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Map position and yaw of the traffic cars (all, or those in ``index``)."""
        tr = self.traffic
        sel = slice(None) if index is None else index
        x, y, heading, _ = self.road.frame(tr.s[sel], tr.d[sel])
        return x, y, heading + tr.heading_offset()[sel]

    # --- trace ------------------------------------------------------------------------------

    def take_trace(self) -> dict:
        """The ticks recorded since the last call, as float64 arrays (DESIGN's trace format)."""
        cars = self.traffic.count
        if self._trace_chunks:
            ego = np.concatenate([c[0] for c in self._trace_chunks])
            others = np.concatenate([c[1] for c in self._trace_chunks], axis=1)
        else:
            ego, others = np.empty((0, 7)), np.empty((5, 0, cars))
        self._trace_chunks = []
        out = {key: np.ascontiguousarray(ego[:, j]) for j, key in enumerate(("t", "x", "y", "yaw", "s", "d", "speed"))}
        out["others"] = {key: np.ascontiguousarray(others[j]) for j, key in enumerate(("x", "y", "yaw", "s", "d"))}
        return out
