"""A double of the Udacity simulator for the tests: its car on the points sent, its gating, its traffic, its judge.

Written from what the simulator is known to do: websocket-sharp's handshake checks, the ``null``
gating, the nearest-point resync with the last point never driven, float32 numbers with 7
significant digits, parked cars, respawns (with their inflated velocity) and its own
car-following traffic; its lanes are judged in its piecewise-linear frame of the waypoints.
:class:`DoubleSimulator` can switch on the quirks students meet (:class:`Quirks`).
"""

from __future__ import annotations

import math

import numpy as np
from websockets.sync.client import connect

from dataclasses import dataclass

from envs.sim.primitives import boxes_overlap
from envs.sim.road import read_udacity_map
from envs.units import MPH
from training.bridges.udacity_sim import NULL_TELEMETRY, URI_PATH, Gating, Path as SimPath, telemetry_frame

DT = 0.02


def uri(port: int) -> str:
    return f"ws://127.0.0.1:{port}{URI_PATH}"


def sim_connect(port: int):
    """A client that opens the connection the way websocket-sharp does (no compression, no
    subprotocol, its User-Agent), keeping the library's own frame checks."""
    return connect(uri(port), compression=None, user_agent_header="websocket-sharp/1.0", open_timeout=60,
                   max_size=None)


# --- the simulator's judge ----------------------------------------------------------------------

class SimulatorJudge:
    """The simulator's incident rules (as its controller and UI code them), fed one tick at a time.

    Acceleration every 10 ticks from the mean speed of the last 10 and the mean Menger curvature
    of the last 10 positions; jerk every 5 acceleration samples from their means; speed per tick;
    the lane from the simulator's piecewise-linear d: outside (0.8, 11.2) at once, inside a lane
    line's band for over 150 ticks in a row; a collision whenever the boxes overlap.
    """

    def __init__(self) -> None:
        self.positions: list[np.ndarray] = []
        self.speeds: list[float] = []
        self.lanes: set[int] = set()
        self.acc: list[float] = []
        self.v_prev: float | None = None
        self.acc_mean_prev: float | None = None
        self.band_ticks = 0
        self.incidents = {"speed": 0, "accel": 0, "jerk": 0, "lane": 0, "collision": 0}
        self.max_acc = self.max_jerk = 0.0

    @staticmethod
    def curvature(p: np.ndarray) -> float:
        """Mean over the 8 consecutive triples of 2 sin(turn angle) / |p3 - p1|."""
        values = []
        for a, b, c in zip(p[:-2], p[1:-1], p[2:], strict=True):
            u, v, chord = b - a, c - b, np.hypot(*(c - a))
            if chord == 0.0 or not (np.any(u) and np.any(v)):
                values.append(0.0)
                continue
            cos_turn = float(np.dot(u, v) / (np.hypot(*u) * np.hypot(*v)))
            values.append(1e6 if cos_turn < -0.99 else 2.0 * math.sin(math.acos(min(1.0, cos_turn))) / chord)
        return float(np.mean(values))

    def tick(self, position: np.ndarray, speed: float, d: float, collided: bool) -> None:
        self.positions.append(position.copy())
        self.speeds.append(speed)
        self.incidents["speed"] += speed > 50.0 * MPH
        self.incidents["collision"] += collided
        self.incidents["lane"] += not 0.8 < d < 11.2
        self.lanes.add(int(d // 4.0))
        in_band = 3.2 < d < 4.8 or 7.2 < d < 8.8
        self.band_ticks = self.band_ticks + 1 if in_band else 0
        self.incidents["lane"] += self.band_ticks == 151
        if len(self.speeds) % 10 == 0 and len(self.speeds) >= 10:
            v = float(np.mean(self.speeds[-10:]))
            if self.v_prev is not None:
                acc_t, acc_n = (v - self.v_prev) / 0.2, v * v * self.curvature(np.array(self.positions[-10:]))
                self.acc.append(math.hypot(acc_t, acc_n))
                self.max_acc = max(self.max_acc, self.acc[-1])
                self.incidents["accel"] += self.acc[-1] >= 10.0
                if len(self.acc) % 5 == 0:
                    mean = float(np.mean(self.acc[-5:]))
                    if self.acc_mean_prev is not None:
                        jerk = abs(mean - self.acc_mean_prev) / 1.0
                        self.max_jerk = max(self.max_jerk, jerk)
                        self.incidents["jerk"] += jerk >= 10.0
                    self.acc_mean_prev = mean
            self.v_prev = v


# --- the simulator double -------------------------------------------------------------------------

class LinearFrame:
    """The simulator's Frenet frame: straight segments between the map's waypoints (helpers.h's
    getXY / getFrenet): a point's segment ends at the waypoint nearest to it, or the one after
    when that one lies behind."""

    def __init__(self, map_file: str) -> None:
        xy, s, _ = read_udacity_map(map_file)
        self.x, self.y, self.s = xy[:, 0], xy[:, 1], s
        closing = math.hypot(self.x[0] - self.x[-1], self.y[0] - self.y[-1])
        self.length = float(s[-1] + closing)
        seg = np.roll(xy, -1, axis=0) - xy
        self.heading = np.arctan2(seg[:, 1], seg[:, 0])

    def xy(self, s: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Map points and heading at (s, d)."""
        s = np.mod(s, self.length)
        i = np.searchsorted(self.s, s, side="right") - 1
        h = self.heading[i]
        along = s - self.s[i]
        return (self.x[i] + along * np.cos(h) + d * np.sin(h), self.y[i] + along * np.sin(h) - d * np.cos(h), h)

    def frenet(self, x: float, y: float) -> tuple[float, float]:
        n = len(self.x)
        closest = int(np.argmin(np.hypot(self.x - x, self.y - y)))
        angle = math.atan2(self.y[closest] - y, self.x[closest] - x)
        if abs((self.heading[closest - 1] - angle + math.pi) % (2 * math.pi) - math.pi) > math.pi / 2:
            closest = (closest + 1) % n
        prev = (closest - 1) % n
        h = self.heading[prev]
        px, py = x - self.x[prev], y - self.y[prev]
        along = px * math.cos(h) + py * math.sin(h)
        return float((self.s[prev] + along) % self.length), px * math.sin(h) - py * math.cos(h)


@dataclass(frozen=True)
class Quirks:
    """What students see the simulator do, each switched on alone or together.

    ``zeroed_near_wrap``: the sensor-fusion rows of cars within 60 m of the start/finish line read
    ``s = d = 0``, or ``s`` a loop length too far; ``fusion_lag``: the rows are the cars a tick
    before the ego's own fields (-1) or a tick after (+1); ``null_bursts``: now and then 5-25
    ``null`` telemetries in a row while the car drives on; ``cut_in_every``: every so many seconds a
    car appears in a lane next to the ego, ahead of it, and 2 s later cuts into its lane, entering it at a
    time to collision of ``cut_in_ttc`` (at the ego's speed when it appeared). (The varying delay between telemetry and control is
    the lock-step's ``in_flight``: :data:`EXTRA_DELAY`.)
    """

    zeroed_near_wrap: bool = False
    fusion_lag: int = 0
    null_bursts: bool = False
    cut_in_every: float | None = None
    cut_in_ttc: float = 1.0


CUT_IN_CLOSING = 4.0
"""m/s: a cutting-in car is this much slower than the ego."""
CUT_IN_NOTICE = 2.0
"""s: a cutting-in car drives beside the ego's lane this long before it starts to change lanes."""

EXTRA_DELAY = (1, 2, 3, 4, 5, 6)
"""Ticks in flight per reply: 1-5 more than the usual 0-1, drawn anew for every reply."""


class DoubleSimulator:
    """The simulator's side: its car on the points sent, its gating, its traffic, its judge.

    Its traffic: ``cars`` cars within 200 m of the ego at 40-60 mph, each following the car ahead
    of it in its lane (the ego included) with IDM and changing lanes now and then when the target
    lane is clear (the ego included); every 20-60 ticks one to three cars more than 200 m away
    respawn 75-115 m behind the ego at 50-60 mph or 150-190 m ahead at 40-50 mph, and for one
    telemetry after a respawn their velocity reads 2.237 times too large. Three parked cars sit
    280 m off the road. Ids are list indices, as the simulator's.
    """

    CAR_LENGTH, CAR_WIDTH = 4.5, 1.9
    EGO_LENGTH, EGO_WIDTH = 4.8, 1.9

    def __init__(self, map_file: str, seed: int, *, cars: int = 9, locked: bool = False,
                 quirks: Quirks = Quirks(), start_s: float = 124.8) -> None:
        self.quirks = quirks
        self.nulls_left = 0
        self.cut_ins = 0
        self.frame = LinearFrame(map_file)
        self.rng = np.random.default_rng(seed)
        self.gating = Gating(locked)
        self.path = SimPath()
        self.ticks = 0
        x, y, h = self.frame.xy(np.array([start_s]), np.array([6.0]))
        self.car = np.array([x[0], y[0]]).astype(np.float32).astype(np.float64)  # at rest in lane 1
        self.yaw, self.speed = float(h[0]), 0.0
        self.judge = SimulatorJudge()
        r = self.rng
        self.s = (start_s + r.choice([-1.0, 1.0], cars) * r.uniform(40.0, 190.0, cars)) % self.frame.length
        self.d = r.choice([2.0, 6.0, 10.0], cars)
        self.v0 = r.uniform(40.0, 60.0, cars) * MPH
        self.v = self.v0.copy()
        self.change: list[tuple[float, float, int] | None] = [None] * cars  # (from d, to d, start tick)
        self.inflated = np.zeros(cars, dtype=bool)
        self.next_respawn = 30
        self.respawns = 0
        self.parked = np.array([[cars + k, *self._parked_xy(1000.0 * (k + 1)), 0.0, 0.0, 6719.219, -280.1494]
                                for k in range(3)])
        self.before = (self.s.copy(), self.d.copy())  # the cars a tick ago (fusion_lag = -1)
        self.next_cut_in = None if quirks.cut_in_every is None else int(quirks.cut_in_every / DT)
        self.cutting: tuple[int, int, float] | None = None  # (car, tick its change starts, its target d)
        self.cut_in_done: tuple[int, int] | None = None     # (car, tick its change ends)

    def _parked_xy(self, s: float) -> tuple[float, float]:
        x, y, _ = self.frame.xy(np.array([s]), np.array([-280.0]))
        return float(x[0]), float(y[0])

    # --- the protocol ---------------------------------------------------------------------------

    def on_control(self, xs, ys) -> None:
        self.path.replace(xs, ys, self.car)
        self.gating.on_control()

    def telemetry(self) -> str:
        if self.nulls_left:  # a burst of null telemetry (the gating's flag kept for later)
            self.nulls_left -= 1
            return NULL_TELEMETRY
        if not self.gating.emit():
            return NULL_TELEMETRY
        s, d = self.frame.frenet(*self.car)
        prev = self.path.points
        end_s, end_d = self.frame.frenet(*prev[-1]) if len(prev) else (0.0, 0.0)
        return telemetry_frame(self.car[0], self.car[1], math.degrees(self.yaw) % 360.0, self.speed / MPH, s, d,
                               prev, end_s, end_d, self.sensor_fusion())

    def sensor_fusion(self) -> np.ndarray:
        d_dot = np.array([self._lateral_rate(k) for k in range(len(self.s))])
        s, d = self.s, self.d
        if self.quirks.fusion_lag < 0:
            s, d = self.before
        elif self.quirks.fusion_lag > 0:
            s, d = (self.s + self.v * DT) % self.frame.length, self.d + d_dot * DT
        x, y, h = self.frame.xy(s, d)
        vx = self.v * np.cos(h) + d_dot * np.sin(h)
        vy = self.v * np.sin(h) - d_dot * np.cos(h)
        factor = np.where(self.inflated, 1.0 / MPH, 1.0)  # a respawn's first report: mph read as m/s
        self.inflated[:] = False
        rows = np.column_stack([np.arange(len(x)), x, y, vx * factor, vy * factor, s, d])
        if self.quirks.zeroed_near_wrap:
            near = (s < 60.0) | (s > self.frame.length - 60.0)
            rows[near & (np.arange(len(s)) % 2 == 0), 5:] = 0.0
            rows[near & (np.arange(len(s)) % 2 == 1), 5] += self.frame.length
        return np.vstack([rows, self.parked])

    # --- the physics tick -----------------------------------------------------------------------

    def tick(self, n: int = 1) -> None:
        for _ in range(n):
            before = self.car
            point = self.path.tick()
            if point is not None:
                ahead = self.path.points[0] if len(self.path.points) else point
                if np.any(ahead != before):
                    self.yaw = math.atan2(ahead[1] - before[1], ahead[0] - before[0])
                self.car = point
            self.speed = float(np.hypot(*(self.car - before))) / DT
            self.before = (self.s.copy(), self.d.copy())
            self._traffic_tick()
            self._quirk_tick()
            self.ticks += 1
            self.gating.on_tick()
            self.judge.tick(self.car, self.speed, self.frame.frenet(*self.car)[1], self._collided())

    def _quirk_tick(self) -> None:
        """Start a burst of null telemetry, or a cut-in, when one is due."""
        q = self.quirks
        if q.null_bursts and not self.nulls_left and self.rng.random() < 1.0 / 150:
            self.nulls_left = int(self.rng.integers(5, 26))
        self._cut_in_tick()
        if self.next_cut_in is None or self.ticks < self.next_cut_in or self.cutting is not None:
            return
        ego_s, ego_d = self._ego_frenet()
        lane = int(np.clip(round((ego_d - 2.0) / 4.0), 0, 2))
        if abs(ego_d - (2.0 + 4.0 * lane)) > 0.5 or self.speed < 15.0:
            return  # the ego is changing lanes (or slow): try again at the next tick
        side = [d for d in (lane - 1, lane + 1) if 0 <= d <= 2]
        start = 2.0 + 4.0 * side[int(self.rng.integers(len(side)))]
        # in the next lane ahead, slower by CUT_IN_CLOSING, for CUT_IN_NOTICE s; then it changes
        # lanes (3 s) and enters the ego's lane halfway, at cut_in_ttc to collision at the ego's speed
        s0 = ego_s + 0.5 * (self.EGO_LENGTH + self.CAR_LENGTH) + CUT_IN_CLOSING * (
            q.cut_in_ttc + 1.5 + CUT_IN_NOTICE)
        far = np.argsort(-np.abs((self.s - ego_s + 0.5 * self.frame.length) % self.frame.length
                                 - 0.5 * self.frame.length))
        k = int(far[0])
        if not self._clear(s0 % self.frame.length, start, 15.0, 80.0, skip=k):
            return  # (its lane clear far ahead, so that it keeps its speed until it cuts in)
        self.s[k], self.d[k], self.change[k] = s0 % self.frame.length, start, None
        self.v[k] = self.v0[k] = self.speed - CUT_IN_CLOSING
        self.cutting = (k, self.ticks + int(CUT_IN_NOTICE / DT), 2.0 + 4.0 * lane)
        self.next_cut_in = self.ticks + int(q.cut_in_every / DT)

    def _cut_in_tick(self) -> None:
        """The car placed for a cut-in starts its lane change when due; once in the ego's lane it
        drives off at a speed of its own."""
        if self.cutting is not None and self.ticks >= self.cutting[1]:
            k, _, target = self.cutting
            self.change[k] = (self.d[k], target, self.ticks)
            self.cutting = None
            self.cut_ins += 1
            self.cut_in_done = (k, self.ticks + int(3.0 / DT))
        if self.cut_in_done is not None and self.ticks >= self.cut_in_done[1]:
            self.v0[self.cut_in_done[0]] = self.rng.uniform(48.0, 56.0) * MPH
            self.cut_in_done = None

    def _ego_frenet(self) -> tuple[float, float]:
        return self.frame.frenet(*self.car)

    def _lateral_rate(self, k: int) -> float:
        c = self.change[k]
        if c is None:
            return 0.0
        u = (self.ticks - c[2]) * DT / 3.0
        return (c[1] - c[0]) * (30 * u**2 - 60 * u**3 + 30 * u**4) / 3.0

    def _traffic_tick(self) -> None:
        ego_s, ego_d = self._ego_frenet()
        ss = np.append(self.s, ego_s)
        dd = np.append(self.d, ego_d)
        vv = np.append(self.v, self.speed)
        length = self.frame.length
        for k in range(len(self.s)):
            ahead = (ss - ss[k]) % length
            same = (np.abs(dd - dd[k]) < 2.6) & (ahead > 0) & (ahead < 0.5 * length)
            same[k] = False
            gap = float(np.min(ahead[same]) - self.CAR_LENGTH) if same.any() else math.inf
            lead_v = float(vv[same][np.argmin(ahead[same])]) if same.any() else self.v[k]
            wanted = 4.0 + self.v[k] * 1.2 + self.v[k] * (self.v[k] - lead_v) / (2 * math.sqrt(3.0))
            acc = 1.5 * (1 - (self.v[k] / self.v0[k]) ** 4 - (max(wanted, 4.0) / max(gap, 0.1)) ** 2)
            self.v[k] = max(self.v[k] + max(acc, -8.0) * DT, 0.0)
            self.s[k] = (self.s[k] + self.v[k] * DT) % length
            self._lane_tick(k, gap, ss, dd)
        self._respawn(ego_s)

    def _clear(self, s: float, d: float, behind: float, ahead: float, skip: int = -1) -> bool:
        ego_s, ego_d = self._ego_frenet()
        ss, dd = np.append(self.s, ego_s), np.append(self.d, ego_d)
        gap = (ss - s + 0.5 * self.frame.length) % self.frame.length - 0.5 * self.frame.length
        near = (np.abs(dd - d) < 3.0) & (gap > -behind) & (gap < ahead)
        if skip >= 0:
            near[skip] = False
        return not near.any()

    def _lane_tick(self, k: int, gap: float, ss: np.ndarray, dd: np.ndarray) -> None:
        c = self.change[k]
        if c is not None:
            u = min((self.ticks - c[2]) * DT / 3.0, 1.0)
            self.d[k] = c[0] + (c[1] - c[0]) * (10 * u**3 - 15 * u**4 + 6 * u**5)
            if u >= 1.0:
                self.change[k] = None
        elif gap < 40.0 and self.v[k] < self.v0[k] - 2.0 and self.rng.random() < 0.01:
            target = self.d[k] + self.rng.choice([-4.0, 4.0])
            if 0.0 < target < 12.0 and self._clear(self.s[k], target, 25.0, 35.0, skip=k):
                self.change[k] = (self.d[k], target, self.ticks)

    def _respawn(self, ego_s: float) -> None:
        if self.ticks < self.next_respawn:
            return
        self.next_respawn = self.ticks + int(self.rng.integers(20, 61))
        length = self.frame.length
        far = np.flatnonzero(np.abs((self.s - ego_s + 0.5 * length) % length - 0.5 * length) > 200.0)
        for k in far[:int(self.rng.integers(1, 4))]:
            behind = self.rng.random() < 0.5
            s = ego_s + (-self.rng.uniform(75.0, 115.0) if behind else self.rng.uniform(150.0, 190.0))
            d = float(self.rng.choice([2.0, 6.0, 10.0]))
            if self._clear(s % length, d, 30.0, 30.0, skip=k):
                self.s[k], self.d[k], self.change[k] = s % length, d, None
                self.v0[k] = self.rng.uniform(50.0, 60.0) * MPH if behind else self.rng.uniform(40.0, 50.0) * MPH
                self.v[k] = self.v0[k]
                self.inflated[k] = True
                self.respawns += 1

    def _collided(self) -> bool:
        x, y, h = self.frame.xy(self.s, self.d)
        return any(boxes_overlap(self.car[0], self.car[1], self.yaw, self.EGO_LENGTH, self.EGO_WIDTH, x[k], y[k], h[k],
                                 self.CAR_LENGTH, self.CAR_WIDTH, 0.0) for k in range(len(x)))
