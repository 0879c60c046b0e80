"""What the Udacity simulator would judge of a drive, from its telemetry and the replies sent.

The simulator shows its incidents on screen only; :class:`DriveJudge` works them out from what
the bridge sees, the same way live (``highway-loop serve``) and offline (``highway-loop replay``
of a ``--record`` file):

* **the points driven**: the car drives the points of each reply, one per 0.02 s tick; the next
  telemetry's ``previous_path`` is the tail of that reply not driven yet, so the points before it
  were driven, the car's own position last. When the path is not a tail of the reply (a first
  telemetry, a reconnect to another scene), the car's position is the one point known.
* **its rules on them** (the simulator's own, not the env's): speed over 50 mph on a tick; every
  10 ticks the acceleration from the mean speed of the last 10 ticks and the mean curvature of
  the last 10 points, an incident at ≥ 10 m/s²; every 5 of those the jerk from their means, at
  ≥ 10 m/s³; the lane from the simulator's own d (:mod:`envs.sim.udacity_frame`), below 0.8 m or
  above 11.2 m at once, or over 3 s in one lane line's band.
* **collisions it saw coming**: at each telemetry, the cars of ``sensor_fusion`` whose box
  overlaps the ego's (``contacts``), and those ahead in the ego's lane with a time to collision
  under :data:`CLOSE_TTC` (``close_calls``, counted when one begins).
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np

from envs.sim.primitives import boxes_overlap
from envs.sim.udacity_frame import BAND_TICKS, BANDS, OUTSIDE_HIGH, OUTSIDE_LOW
from envs.units import MPH

DT = 0.02
"""s, the simulator's tick."""
MATCH = 0.01
"""m: an echoed point within this of a point sent is that point."""
SPEED_LIMIT = 50.0 * MPH
"""m/s: the simulator's speed limit."""
ACCEL_LIMIT = 10.0
"""m/s²: the simulator's (0.2 s-smoothed) acceleration limit."""
JERK_LIMIT = 10.0
"""m/s³: the simulator's (1 s-smoothed) jerk limit."""
CLOSE_TTC = 1.0
"""s: a car ahead in the ego's lane closer than this in time is a close call."""
KEPT = 12
"""ticks of points kept for the windows (10 for the acceleration, 2 more for its headings)."""


class Judged(NamedTuple):
    """The simulator's verdict so far (incident counts and the worst values)."""

    ticks: int
    seconds: float
    mean_mph: float
    max_mph: float
    speed: int                  # ticks over 50 mph
    accel: int                  # samples (every 0.2 s) at >= 10 m/s²
    jerk: int                   # samples (every 1 s) at >= 10 m/s³
    lane: int                   # ticks outside (0.8, 11.2), and straddles over 3 s
    contacts: int               # telemetries at which a sensed car overlapped the ego
    close_calls: int            # a car ahead in the lane under CLOSE_TTC, from when it began
    max_accel: float            # m/s², smoothed
    max_jerk: float             # m/s³, smoothed
    d_range: tuple[float, float]  # m, the simulator's d, least and largest

    @property
    def incidents(self) -> int:
        """What the simulator would have flagged (close calls are not incidents)."""
        return self.speed + self.accel + self.jerk + self.lane + self.contacts

    def line(self) -> str:
        """One line for the log."""
        return (f"simulator's judge: {self.seconds:.1f} s at {self.mean_mph:.1f} mph (max {self.max_mph:.1f}); "
                f"incidents {self.incidents} (speed {self.speed}, accel {self.accel}, jerk {self.jerk}, "
                f"lane {self.lane}, contacts {self.contacts}); close calls {self.close_calls}; max accel "
                f"{self.max_accel:.1f} m/s², max jerk {self.max_jerk:.1f} m/s³; its d from {self.d_range[0]:.2f} "
                f"to {self.d_range[1]:.2f} m")


def menger_curvature(p: np.ndarray) -> float:
    """Mean over consecutive triples of 2·sin(turn)/|p3 − p1| (a reversal counts as 1e6, a
    repeated point as 0), as the simulator averages its path's curvature."""
    u, v = p[1:-1] - p[:-2], p[2:] - p[1:-1]
    chord = np.hypot(*(p[2:] - p[:-2]).T)
    nu, nv = np.hypot(*u.T), np.hypot(*v.T)
    ok = (chord > 0) & (nu > 0) & (nv > 0)
    cos_turn = np.where(ok, (u * v).sum(axis=1) / np.where(ok, nu * nv, 1.0), 1.0)
    sin_turn = np.sqrt(np.clip(1.0 - cos_turn ** 2, 0.0, 1.0))
    values = np.where(cos_turn < -0.99, 1e6, np.where(ok, 2.0 * sin_turn / np.where(ok, chord, 1.0), 0.0))
    return float(values.mean()) if len(values) else 0.0


class DriveJudge:
    """The simulator's rules over a drive, fed each full telemetry and the reply sent to it.

    :param frame: the simulator's lane frame of the map (``road.sim_frame``); None judges no lanes.
    :param road: the map's road (for the sensed cars' Frenet s, d); None judges no traffic.
    :param ego_size: (length, width) m of the ego; ``car_size`` that of every sensed car.
    """

    def __init__(self, frame=None, road=None, ego_size: tuple[float, float] = (4.8, 1.9),
                 car_size: tuple[float, float] = (5.0, 2.0)) -> None:
        self.frame, self.road, self.ego_size, self.car_size = frame, road, ego_size, car_size
        self._points = np.empty((0, 2))  # the last KEPT points driven
        self._speeds: list[float] = []   # the speeds of the ticks since the last acceleration sample
        self._accels: list[float] = []   # the acceleration samples since the last jerk sample
        self._v_prev: float | None = None
        self._a_prev: float | None = None
        self._band, self._band_ticks = 0, 0
        self._sent: np.ndarray | None = None
        self._closing: set[int] = set()
        self.ticks = 0
        self.distance = 0.0
        self.counts = dict(speed=0, accel=0, jerk=0, lane=0, contacts=0, close_calls=0)
        self.max_speed = self.max_accel = self.max_jerk = 0.0
        self.d_min, self.d_max = math.inf, -math.inf

    # --- feeding --------------------------------------------------------------------------

    def feed(self, x: float, y: float, previous_x: Sequence[float], previous_y: Sequence[float],
             sensor_fusion: np.ndarray | None, next_x: Sequence[float], next_y: Sequence[float]) -> None:
        """One full telemetry (the car at ``x, y``, its previous path, its sensed cars, velocities
        in m/s) and the reply sent to it (``next_x``, ``next_y``)."""
        self._drive(self._driven(x, y, previous_x, previous_y))
        if sensor_fusion is not None and self.road is not None and len(sensor_fusion):
            self._traffic(x, y, np.asarray(sensor_fusion, dtype=np.float64))
        self._sent = np.column_stack([np.asarray(next_x, float), np.asarray(next_y, float)]).reshape(-1, 2)

    def _driven(self, x: float, y: float, previous_x: Sequence[float], previous_y: Sequence[float]) -> np.ndarray:
        """The points driven since the last telemetry, the car's own last."""
        sent, n = self._sent, len(previous_x)
        car = np.array([[x, y]])
        if sent is None or len(sent) <= n:
            return car
        tail = sent[len(sent) - n:]
        if n and (np.max(np.abs(tail[:, 0] - previous_x)) > MATCH or np.max(np.abs(tail[:, 1] - previous_y)) > MATCH):
            return car
        driven = sent[:len(sent) - n]
        if len(self._points) and np.hypot(*(driven[0] - self._points[-1])) <= MATCH:
            driven = driven[1:]  # the reply began with the car's point (a stall): not a new tick
        driven = driven.copy()
        if len(driven):
            driven[-1] = car[0]
        return driven

    def _drive(self, points: np.ndarray) -> None:
        for point in points:
            if len(self._points):
                step = float(np.hypot(*(point - self._points[-1])))
                self._tick(step / DT)
                self.distance += step
            self._points = np.vstack([self._points, point])[-KEPT:]
            self._lane(point)

    def _tick(self, speed: float) -> None:
        """The speed of one tick, and every 10 ticks an acceleration sample (every 5, a jerk one)."""
        self.ticks += 1
        self.max_speed = max(self.max_speed, speed)
        self.counts["speed"] += speed > SPEED_LIMIT
        self._speeds.append(speed)
        if len(self._speeds) < 10:
            return
        v = float(np.mean(self._speeds))
        self._speeds = []
        if self._v_prev is not None:
            accel = math.hypot((v - self._v_prev) / 0.2, v * v * menger_curvature(self._points[-10:]))
            self.max_accel = max(self.max_accel, accel)
            self.counts["accel"] += accel >= ACCEL_LIMIT
            self._accels.append(accel)
            if len(self._accels) == 5:
                mean = float(np.mean(self._accels))
                self._accels = []
                if self._a_prev is not None:
                    jerk = abs(mean - self._a_prev)
                    self.max_jerk = max(self.max_jerk, jerk)
                    self.counts["jerk"] += jerk >= JERK_LIMIT
                self._a_prev = mean
        self._v_prev = v

    def _lane(self, point: np.ndarray) -> None:
        if self.frame is None:
            return
        p = self._points
        heading = math.atan2(*(p[-1] - p[-2])[::-1]) if len(p) >= 2 else 0.0
        d = float(self.frame.frenet(point[0], point[1], heading)[1])
        self.d_min, self.d_max = min(self.d_min, d), max(self.d_max, d)
        self.counts["lane"] += not OUTSIDE_LOW <= d <= OUTSIDE_HIGH
        band = next((k for k, (low, high) in enumerate(BANDS, start=1) if low < d < high), 0)
        self._band_ticks = self._band_ticks + 1 if band and band == self._band else (1 if band else 0)
        self._band = band
        self.counts["lane"] += self._band_ticks == BAND_TICKS + 1

    def _traffic(self, x: float, y: float, rows: np.ndarray) -> None:
        """Contacts and close calls with the sensed cars at this telemetry."""
        p = self._points
        yaw = math.atan2(*(p[-1] - p[-2])[::-1]) if len(p) >= 2 else 0.0
        (ego_s, ego_d) = (float(v) for v in self.road.to_frenet(x, y))
        s, d = self.road.to_frenet(rows[:, 1], rows[:, 2])
        near = np.flatnonzero(np.hypot(rows[:, 1] - x, rows[:, 2] - y) < 15.0)
        length, width = self.ego_size
        self.counts["contacts"] += any(
            boxes_overlap(x, y, yaw, length, width, rows[k, 1], rows[k, 2], math.atan2(rows[k, 4], rows[k, 3]),
                          self.car_size[0], self.car_size[1], 0.0) for k in near)
        speed = float(np.hypot(*(p[-1] - p[-2]))) / DT if len(p) >= 2 else 0.0
        gap = self.road.ds(s, ego_s) - 0.5 * (length + self.car_size[0])
        closing = speed - np.hypot(rows[:, 3], rows[:, 4])
        lane = self.road.lane_of(ego_d)
        ahead = (gap > 0) & (self.road.lane_of(d) == lane) & (closing > 0) & (gap < CLOSE_TTC * np.maximum(closing, 1e-9))
        ids = {int(i) for i in rows[ahead, 0]}
        self.counts["close_calls"] += len(ids - self._closing)
        self._closing = ids

    # --- the verdict ----------------------------------------------------------------------

    def verdict(self) -> Judged:
        c = self.counts
        seconds = self.ticks * DT
        mean = self.distance / seconds / MPH if seconds else 0.0
        return Judged(self.ticks, seconds, mean, self.max_speed / MPH, c["speed"], c["accel"], c["jerk"], c["lane"],
                      c["contacts"], c["close_calls"], self.max_accel, self.max_jerk,
                      (self.d_min, self.d_max) if self.ticks else (math.nan, math.nan))


__all__ = ["CLOSE_TTC", "DriveJudge", "Judged", "menger_curvature"]
