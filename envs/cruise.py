"""A stand-in ego driver: keep the lane at the speed the leader allows, one point per tick.

Until the JMT executor drives the ego, this is the "built-in cruise-control baseline" the
Quickstart lap uses. Longitudinally it is IDM with a jerk limit on the commanded acceleration;
it caps ṡ so that the *Cartesian* speed ṡ·(1 + κ·d) stays under the limit on the curvature
ahead. It commits exactly one point ahead of the world each tick (no latency).
"""

from __future__ import annotations

import math

import numpy as np

from envs.world import World

MPH = 0.44704  # m/s per mph


class CruiseDriver:
    """IDM lane keeping with a jerk-limited acceleration; commits one point per tick."""

    def __init__(self, world: World, *, headway: float = 1.2, min_gap: float = 4.0,
                 max_accel: float = 2.0, comfort_decel: float = 3.0, max_decel: float = 8.0,
                 max_jerk: float = 8.0, speed_margin: float = 0.98, lookahead: float = 80.0) -> None:
        self.world = world
        road = world.road
        self.v_limit = road_speed_limit(world.config) * speed_margin
        self.headway, self.min_gap = headway, min_gap
        self.max_accel, self.comfort_decel, self.max_decel = max_accel, comfort_decel, max_decel
        self.max_jerk = max_jerk
        self.lookahead = np.linspace(0.0, lookahead, 9)
        self.lane = int(road.lane_of(world.d))
        self.d = float(road.lane_center(self.lane))
        self.s = world.s
        self.s_dot = world.speed / (1.0 + float(road.curvature(world.s)) * self.d)
        self.s_ddot = 0.0

    def _leader(self) -> tuple[float, float]:
        """Gap [m, bumper to bumper along s] and speed of the nearest car ahead in the lane."""
        w, tr = self.world, self.world.traffic
        lane_half = 0.5 * w.road.lane_width + 0.5 * w.ego_width
        in_lane = np.abs(tr.d - self.d) < lane_half
        ahead = w.road.ds(tr.s, self.s)
        mask = in_lane & (ahead > 0)
        if not mask.any():
            return math.inf, 0.0
        k = np.flatnonzero(mask)[np.argmin(ahead[mask])]
        return float(ahead[k] - 0.5 * (tr.length[k] + w.ego_length)), float(tr.v[k])

    def plan_tick(self) -> None:
        """Commit the point the ego will reach next tick."""
        road, dt = self.world.road, self.world.dt
        kappa_ahead = road.curvature(self.s + self.lookahead)
        v_cap = self.v_limit / float(np.max(1.0 + kappa_ahead * self.d))  # ṡ that keeps |v| under the limit
        gap, v_lead = self._leader()
        v = self.s_dot
        free = 1.0 - (v / v_cap) ** 4
        if math.isfinite(gap):
            desired = self.min_gap + v * self.headway + v * (v - v_lead) / (2 * math.sqrt(self.max_accel * self.comfort_decel))
            a_cmd = self.max_accel * (free - (max(desired, 0.0) / max(gap, 0.1)) ** 2)
        else:
            a_cmd = self.max_accel * free
        a_cmd = min(max(a_cmd, -self.max_decel), self.max_accel)
        step = self.max_jerk * dt
        self.s_ddot += min(max(a_cmd - self.s_ddot, -step), step)
        if self.s_dot + self.s_ddot * dt < 0.0:  # come to rest, never roll back
            self.s_ddot = -self.s_dot / dt
        self.s_dot += self.s_ddot * dt
        self.s += self.s_dot * dt
        self.world.commit(np.array([self.s]), np.array([self.d]))


def road_speed_limit(config: dict) -> float:
    """The speed limit of an env config in m/s."""
    return float(config["road"]["speed_limit_mph"]) * MPH
