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

from envs.geometry import boxes_overlap
from envs.road import Road
from envs.traffic import Traffic, resolve_traffic_config


@dataclass
class TickEvents:
    """What happened in one tick."""

    collision: bool = False
    off_road: bool = False
    straddle_exceeded: bool = False


class World:
    """Ego + traffic on a road; advanced one tick at a time by :meth:`tick`."""

    # cars farther than this along s cannot touch the ego, so their boxes are not tested
    _COLLISION_WINDOW = 12.0
    # executed points kept for measuring: the simulator's smoothed jerk spans 1.2 s of ticks
    _HISTORY = 128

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
        self.lane_lines = road.lane_width * np.arange(1, road.lanes)

        self.traffic_config = resolve_traffic_config(config["traffic"], config["vehicles_count"],
                                                     road.length, road.lanes)
        s0 = float(road.wrap(ego["initial_s"]))
        d0 = float(road.lane_center(ego["initial_lane"]))
        self.traffic = Traffic(road, self.traffic_config, rng, s0, int(ego["initial_lane"]),
                               clear_behind=float(ego["clear_zone_behind"]),
                               clear_ahead=float(ego["clear_zone_ahead"]))

        # ego state, as executed
        x, y, heading, _ = road.frame(s0, d0)
        self.x, self.y, self.yaw = float(x), float(y), float(heading)
        self.s, self.d = s0, d0
        self.speed = float(ego["initial_speed"])
        self.time = 0.0
        self.progress = 0.0        # m along the reference line since reset (unwrapped)
        self.distance = 0.0        # m of the ego's Cartesian path since reset
        self.straddle_time = 0.0   # s across a lane line, current stretch
        self.ticks = 0
        self.accel = 0.0           # m/s², |second difference| of the last three executed points
        self.jerk = 0.0            # m/s³, |third difference| of the last four
        # as if it had been moving at its initial speed, so the first ticks measure no false jolt
        hx, hy = road.to_xy(s0 - self.speed * self.dt * np.arange(self._HISTORY - 1, -1, -1), d0)
        self._history = np.column_stack([hx, hy])  # the last executed map points, newest last

        # committed points not yet executed
        self._path = np.empty((0, 4))  # columns: x, y, s, d
        self._next = 0

        self.recording = bool(config["record_trace"])
        self._trace: dict[str, list] = {}
        self._clear_trace()

    # --- the committed path ---------------------------------------------------------------

    @property
    def remaining(self) -> int:
        """Committed points the ego has not reached yet."""
        return len(self._path) - self._next

    def pending(self) -> np.ndarray:
        """The remaining committed points as an (n, 4) array of x, y, s, d."""
        return self._path[self._next:]

    def commit(self, s: np.ndarray, d: np.ndarray, keep: int | None = None) -> None:
        """Keep the next ``keep`` committed points (all if None) and append the points (s, d)."""
        s = np.asarray(s, dtype=np.float64)
        d = np.asarray(d, dtype=np.float64)
        if s.shape != d.shape or s.ndim != 1:
            raise ValueError("commit needs 1-D s and d arrays of one length")
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(d))):
            raise ValueError("committed points must be finite")
        kept = self.pending() if keep is None else self.pending()[:max(int(keep), 0)]
        x, y = self.road.to_xy(s, d)
        self._path = np.vstack([kept, np.column_stack([x, y, self.road.wrap(s), d])])
        self._next = 0

    # --- one tick ---------------------------------------------------------------------------

    def tick(self) -> TickEvents:
        """Move the ego to its next committed point and the traffic by one tick."""
        if self.remaining == 0:
            raise RuntimeError("the ego has no committed points left: the planner must commit "
                               "points ahead of the world before each tick")
        x, y, s, d = self._path[self._next]
        self._next += 1
        step = math.hypot(x - self.x, y - self.y)
        if step > 1e-9:  # a car at rest keeps its heading
            self.yaw = math.atan2(y - self.y, x - self.x)
        self.speed = step / self.dt
        self.progress += float(self.road.ds(s, self.s))
        self.distance += step
        self.x, self.y, self.s, self.d = float(x), float(y), float(s), float(d)
        self._measure()
        self.time += self.dt
        self.ticks += 1

        self.traffic.step(self.dt, self.s, self.d, self.speed, self.ego_length, self.ego_width)

        events = TickEvents(collision=self._collides(), off_road=not (self.d_min < self.d < self.d_max))
        if np.any(np.abs(self.d - self.lane_lines) < 0.5 * self.ego_width):
            self.straddle_time += self.dt
        else:
            self.straddle_time = 0.0
        events.straddle_exceeded = self.straddle_time > self.straddle_limit + 1e-9
        if self.recording:
            self._record()
        return events

    def _measure(self) -> None:
        """Acceleration and jerk of what was executed, from the Cartesian points themselves."""
        h = self._history
        h[:-1] = h[1:]
        h[-1] = (self.x, self.y)
        dt = self.dt
        self.accel = float(np.hypot(*(h[-1] - 2 * h[-2] + h[-3])) / dt**2)
        self.jerk = float(np.hypot(*(h[-1] - 3 * h[-2] + 3 * h[-3] - h[-4])) / dt**3)

    def executed_xy(self, n: int) -> np.ndarray:
        """The last ``n`` executed map points (n, 2), oldest first (n <= 128)."""
        return self._history[-n:].copy()

    def traffic_poses(self, index: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Map position and yaw of the traffic cars (all, or those in ``index``)."""
        tr = self.traffic
        sel = slice(None) if index is None else index
        x, y, heading, _ = self.road.frame(tr.s[sel], tr.d[sel])
        return x, y, heading + tr.heading_offset()[sel]

    def _collides(self) -> bool:
        tr = self.traffic
        near = np.flatnonzero(np.abs(self.road.ds(tr.s, self.s)) < self._COLLISION_WINDOW)
        if near.size == 0:
            return False
        x, y, yaw = self.traffic_poses(near)
        hits = boxes_overlap(self.x, self.y, self.yaw, self.ego_length, self.ego_width,
                             x, y, yaw, tr.length[near], tr.width[near], 0.0)
        return bool(hits.any())

    # --- trace ------------------------------------------------------------------------------

    def _clear_trace(self) -> None:
        self._trace = {k: [] for k in ("t", "x", "y", "yaw", "s", "d", "speed",
                                       "others_x", "others_y", "others_yaw", "others_s", "others_d")}

    def _record(self) -> None:
        tr = self._trace
        for key, value in (("t", self.time), ("x", self.x), ("y", self.y), ("yaw", self.yaw),
                           ("s", self.s), ("d", self.d), ("speed", self.speed)):
            tr[key].append(value)
        ox, oy, oyaw = self.traffic_poses()
        tr["others_x"].append(ox)
        tr["others_y"].append(oy)
        tr["others_yaw"].append(oyaw)
        tr["others_s"].append(self.traffic.s.copy())
        tr["others_d"].append(self.traffic.d.copy())

    def take_trace(self) -> dict:
        """The ticks recorded since the last call, as float64 arrays (DESIGN's trace format)."""
        tr = self._trace
        n, cars = len(tr["t"]), self.traffic.count
        out = {k: np.asarray(tr[k], dtype=np.float64) for k in ("t", "x", "y", "yaw", "s", "d", "speed")}
        out["others"] = {k: np.asarray(tr[f"others_{k}"], dtype=np.float64).reshape(n, cars)
                         for k in ("x", "y", "yaw", "s", "d")}
        self._clear_trace()
        return out
