"""The world: 0.02 s ticks of the ego following its committed points while the traffic moves.

The ego is driven like the Udacity simulator drives it: a "perfect controller" that visits every
committed point, one per tick. Whoever plans (the stand-in cruise controller, later the JMT
executor) commits Frenet points ahead of the ego; the world turns them into map points, moves
the ego onto the next one each tick, steps the traffic (which sees the ego as a leader and
follower like any other car), and keeps the books: collisions of oriented rectangles, leaving
the road, straddling a lane line, distance, laps, and an optional trace of every tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from envs.sim.primitives import boxes_overlap, horner, locate
from envs.sim.road import Road
from envs.sim.traffic import Traffic, _lateral_rate, _tick
from envs.sim.traffic_config import resolve_traffic_config

# layout of the ego state vector the kernel updates in place
X, Y, YAW, S, D, SPEED, TIME, PROGRESS, DISTANCE, STRADDLE, ACCEL, JERK, MAX_ACCEL, MAX_JERK = range(14)
# layout of the per-call event counters
EV_TICKS, EV_COLLISION, EV_OFF_ROAD, EV_STRADDLE, EV_LANE_CHANGES, EV_TRIGGER, EV_HARD_BRAKE = range(7)


@njit(cache=True)
def _pose(cx, cy, step, s, d):
    """Map position and road heading at (s, d) (the road's quintic pieces, inlined)."""
    i, t = locate(s, step, cx.shape[0])
    x, dx, _, _ = horner(cx, i, t)
    y, dy, _, _ = horner(cy, i, t)
    norm = math.sqrt(dx * dx + dy * dy)
    return x + d * dy / norm, y - d * dx / norm, math.atan2(dy, dx)


@njit(cache=True, error_model="numpy")
def _advance(n_ticks, stop_on_trigger, dt, ego, ego_length, ego_width, d_min, d_max, straddle_limit,
             lane_lines, history, path, next_index, events, watch_lane, watch_range, brake_trigger, hard_brake,
             cx, cy, step, loop_length,
             lane_width, lane_d, lane_total, kappa_nodes, theta_nodes, grid_step, params,
             ts, tv, tlength, v0, headway, s0, a_max, b_comf, td, ta, lane, lane_from, changing,
             lc_time, lc_duration, cooldown_left, next_decision, politeness, began, twidth, d_dot,
             order, lists, counts, record, tr_ego, tr_others):
    """Run up to ``n_ticks`` ticks: ego to its next point, traffic IDM/MOBIL, the books.

    Stops early (after the tick) on a collision or leaving the road, and, with
    ``stop_on_trigger``, when a car within ``watch_range`` begins a lane change into
    ``watch_lane`` (the executor then replans). Trace rows go to ``tr_ego`` (n, 7) and
    ``tr_others`` (5, n, N) when ``record``.
    """
    n_cars = td.shape[0]
    half_loop = 0.5 * loop_length
    for k in range(n_ticks):
        i = next_index[0]
        if i >= path.shape[0]:
            break
        next_index[0] = i + 1
        x, y, s, d = path[i, 0], path[i, 1], path[i, 2], path[i, 3]
        dx, dy = x - ego[X], y - ego[Y]
        moved = math.sqrt(dx * dx + dy * dy)
        if moved > 1e-9:  # a car at rest keeps its heading
            ego[YAW] = math.atan2(dy, dx)
        ego[SPEED] = moved / dt
        ego[PROGRESS] += (s - ego[S] + half_loop) % loop_length - half_loop
        ego[DISTANCE] += moved
        ego[X], ego[Y], ego[S], ego[D] = x, y, s, d
        ego[TIME] += dt
        # acceleration and jerk of what was executed, from the map points themselves
        m = history.shape[0]
        for j in range(m - 1):
            history[j, 0] = history[j + 1, 0]
            history[j, 1] = history[j + 1, 1]
        history[m - 1, 0], history[m - 1, 1] = x, y
        ax = history[m - 1, 0] - 2.0 * history[m - 2, 0] + history[m - 3, 0]
        ay = history[m - 1, 1] - 2.0 * history[m - 2, 1] + history[m - 3, 1]
        ego[ACCEL] = math.sqrt(ax * ax + ay * ay) / (dt * dt)
        jx = history[m - 1, 0] - 3.0 * history[m - 2, 0] + 3.0 * history[m - 3, 0] - history[m - 4, 0]
        jy = history[m - 1, 1] - 3.0 * history[m - 2, 1] + 3.0 * history[m - 3, 1] - history[m - 4, 1]
        ego[JERK] = math.sqrt(jx * jx + jy * jy) / (dt * dt * dt)
        ego[MAX_ACCEL] = max(ego[MAX_ACCEL], ego[ACCEL])
        ego[MAX_JERK] = max(ego[MAX_JERK], ego[JERK])

        # the traffic sees the ego as car index N
        ts[n_cars] = s % loop_length
        tv[n_cars] = ego[SPEED]
        tlength[n_cars] = ego_length
        events[EV_LANE_CHANGES] += _tick(dt, loop_length, lane_width, lane_d, lane_total, kappa_nodes,
                                         theta_nodes, grid_step, params, ts, tv, tlength, v0, headway,
                                         s0, a_max, b_comf, td, ta, lane, lane_from, changing, lc_time,
                                         lc_duration, cooldown_left, next_decision, politeness, began,
                                         d, ego_width, order, lists, counts)
        _lateral_rate(d_dot, changing, lane, lane_from, lc_time, lc_duration, lane_d)

        hit = False
        triggered = False
        follower, follower_ds = -1, -1e9
        for c in range(n_cars):
            ds = ts[c] - ego[S]  # both in [0, L): one fold gives the shortest signed distance
            if ds > half_loop:
                ds -= loop_length
            elif ds < -half_loop:
                ds += loop_length
            if ds < 0.0 and ds > follower_ds and abs(td[c] - d) < 0.5 * (twidth[c] + ego_width):
                follower, follower_ds = c, ds  # the car right behind the ego, in its path
            if abs(ds) < 12.0 and not hit:
                px, py, heading = _pose(cx, cy, step, ts[c], td[c])
                yaw = heading - math.atan2(d_dot[c], tv[c])
                hit = boxes_overlap(x, y, ego[YAW], ego_length, ego_width, px, py, yaw, tlength[c], twidth[c], 0.0)
            if lane[c] == watch_lane and abs(ds) < watch_range:
                # a car cutting into the ego's lane, or its leader braking harder than foreseen
                if began[c] or (ds > 0.0 and ta[c] < -brake_trigger):
                    triggered = True
        off_road = not (d_min < d < d_max)
        straddling = False
        for line in lane_lines:
            if abs(d - line) < 0.5 * ego_width:
                straddling = True
        ego[STRADDLE] = ego[STRADDLE] + dt if straddling else 0.0
        events[EV_TICKS] += 1
        events[EV_COLLISION] += hit
        events[EV_OFF_ROAD] += off_road
        events[EV_STRADDLE] += ego[STRADDLE] > straddle_limit + 1e-9
        events[EV_TRIGGER] += triggered
        if follower >= 0 and ta[follower] < -hard_brake:
            events[EV_HARD_BRAKE] += 1  # the ego made its follower brake hard
        if record:
            r = events[EV_TICKS] - 1
            tr_ego[r, 0], tr_ego[r, 1], tr_ego[r, 2] = ego[TIME], x, y
            tr_ego[r, 3], tr_ego[r, 4], tr_ego[r, 5], tr_ego[r, 6] = ego[YAW], s % loop_length, d, ego[SPEED]
            for c in range(n_cars):
                px, py, heading = _pose(cx, cy, step, ts[c], td[c])
                tr_others[0, r, c], tr_others[1, r, c] = px, py
                tr_others[2, r, c] = heading - math.atan2(d_dot[c], tv[c]) if d_dot[c] != 0.0 else heading
                tr_others[3, r, c], tr_others[4, r, c] = ts[c], td[c]
        if hit or off_road or (stop_on_trigger and triggered):
            break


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
    """Ego + traffic on a road; advanced by :meth:`advance` (or one :meth:`tick`)."""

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

    def __init__(self, road: Road, config: dict, rng: np.random.Generator) -> None:
        self.road = road
        self.config = config
        self.dt = float(config["dt"])
        ego = config["ego"]
        limits = config["limits"]
        self.ego_length = float(ego["length"])
        self.ego_width = float(ego["width"])
        self.d_min, self.d_max = float(limits["road_d_min"]), float(limits["road_d_max"])
        self.straddle_limit = float(limits["straddle_time"])
        self.hard_brake = float(limits["follower_hard_brake"])
        self.lane_lines = road.lane_width * np.arange(1, road.lanes, dtype=np.float64)

        self.traffic_config = resolve_traffic_config(config["traffic"], config["vehicles_count"],
                                                     road.length, road.lanes)
        s0 = float(road.wrap(ego["initial_s"]))
        d0 = float(road.lane_center(ego["initial_lane"]))
        self.traffic = Traffic(road, self.traffic_config, rng, s0, int(ego["initial_lane"]),
                               clear_behind=float(ego["clear_zone_behind"]),
                               clear_ahead=float(ego["clear_zone_ahead"]))

        x, y, heading, _ = road.frame(s0, d0)
        self._ego = np.zeros(14)
        self._ego[[X, Y, YAW, S, D, SPEED]] = float(x), float(y), float(heading), s0, d0, float(ego["initial_speed"])
        self.ticks = 0
        # as if it had been moving at its initial speed, so the first ticks measure no false jolt
        hx, hy = road.to_xy(s0 - self.speed * self.dt * np.arange(self._HISTORY - 1, -1, -1), d0)
        self._history = np.column_stack([hx, hy])  # the last executed map points, newest last

        # committed points not yet executed
        self._path = np.empty((0, 4))  # columns: x, y, s, d
        self._next = np.zeros(1, dtype=np.int64)
        self._d_dot = np.zeros(self.traffic.count)

        self.recording = bool(config["record_trace"])
        self._trace_chunks: list[tuple[np.ndarray, np.ndarray]] = []

    # --- the committed path ---------------------------------------------------------------

    @property
    def remaining(self) -> int:
        """Committed points the ego has not reached yet."""
        return len(self._path) - int(self._next[0])

    def pending(self) -> np.ndarray:
        """The remaining committed points as an (n, 4) array of x, y, s, d."""
        return self._path[int(self._next[0]):]

    def commit(self, s: np.ndarray, d: np.ndarray, keep: int | None = None, xy: np.ndarray | None = None) -> None:
        """Keep the next ``keep`` committed points (all if None) and append the points (s, d)
        (whose map points ``xy`` (n, 2) the caller may pass if it has them already)."""
        s = np.asarray(s, dtype=np.float64)
        d = np.asarray(d, dtype=np.float64)
        if s.shape != d.shape or s.ndim != 1:
            raise ValueError("commit needs 1-D s and d arrays of one length")
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(d))):
            raise ValueError("committed points must be finite")
        kept = self.pending() if keep is None else self.pending()[:max(int(keep), 0)]
        x, y = self.road.to_xy(s, d) if xy is None else (xy[:, 0], xy[:, 1])
        self._path = np.ascontiguousarray(np.vstack([kept, np.column_stack([x, y, self.road.wrap(s), d])]))
        self._next[0] = 0

    def executed_xy(self, n: int) -> np.ndarray:
        """The last ``n`` executed map points (n, 2), oldest first (n <= 128)."""
        return self._history[-n:].copy()

    # --- ticks ------------------------------------------------------------------------------

    def advance(self, n_ticks: int, *, watch_lane: int = -1, watch_range: float = 0.0,
                brake_trigger: float = 2.0) -> TickEvents:
        """Run up to ``n_ticks`` ticks; stop early on a collision, off road, or (with a
        ``watch_lane``) when a car within ``watch_range`` begins a lane change into it or, ahead
        in it, brakes harder than ``brake_trigger`` m/s²."""
        if self.remaining == 0:
            raise RuntimeError("the ego has no committed points left: the planner must commit "
                               "points ahead of the world before each tick")
        n_ticks = min(int(n_ticks), self.remaining)
        tr = self.traffic
        events = np.zeros(7, dtype=np.int64)
        self._ego[MAX_ACCEL] = self._ego[MAX_JERK] = 0.0
        if self.recording:
            tr_ego, tr_others = np.empty((n_ticks, 7)), np.empty((5, n_ticks, tr.count))
        else:
            tr_ego, tr_others = np.empty((0, 7)), np.empty((5, 0, tr.count))
        _advance(n_ticks, watch_lane >= 0, self.dt, self._ego, self.ego_length, self.ego_width,
                 self.d_min, self.d_max, self.straddle_limit, self.lane_lines, self._history,
                 self._path, self._next, events, int(watch_lane), float(watch_range), float(brake_trigger), self.hard_brake,
                 self.road._cx, self.road._cy, self.road.step, self.road.length,
                 *tr.kernel_arguments(), tr.width, self._d_dot,
                 tr._order, tr._lists, tr._counts, self.recording, tr_ego, tr_others)
        done = int(events[EV_TICKS])
        self.ticks += done
        tr._lane_changes += int(events[EV_LANE_CHANGES])
        if self.recording:
            self._trace_chunks.append((tr_ego[:done], tr_others[:, :done]))
        return TickEvents(ticks=done, collision=bool(events[EV_COLLISION]), off_road=bool(events[EV_OFF_ROAD]),
                          straddle_exceeded=bool(events[EV_STRADDLE]), triggered=bool(events[EV_TRIGGER]),
                          follower_hard_brakes=int(events[EV_HARD_BRAKE]))

    def tick(self) -> TickEvents:
        """Move the ego to its next committed point and the traffic by one tick."""
        return self.advance(1)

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
