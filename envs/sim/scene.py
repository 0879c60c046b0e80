"""The scene: what the ego's sensors report, lane by lane, in metres and m/s.

Like the simulator's sensor fusion, it sees the cars within ``sensor_range`` metres along the
road. For every lane it finds the nearest car ahead (leader) and behind (follower) and the next
few cars ahead (the lane's flow), with bumper-to-bumper gaps measured along that lane, speeds,
time-to-collision and inter-vehicular time:

    TTC = gap / (v_rear − v_front)   when the rear car is closing in, else None (no conflict)
    TIV = gap / v_rear               the rear car's time headway

A car belongs to every lane its footprint overlaps laterally, so a car in mid lane change is a
leader (or follower) in both lanes. The FSM, the observation and the baselines all read this
one scene, so they see the same world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from envs.sim.primitives import tiv, ttc


@njit(cache=True)
def lane_neighbours(s: np.ndarray, d: np.ndarray, length: np.ndarray, width: np.ndarray,
                    ego_s: float, ego_length: float, loop_length: float, lane_width: float,
                    lanes: int, sensor_range: float, ahead_count: int):
    """Per lane: indices of the ``ahead_count`` nearest cars ahead, and of the nearest behind.

    Returns (ahead (lanes, ahead_count) int, ahead_gap (lanes, ahead_count), behind (lanes,) int,
    behind_gap (lanes,)); index −1 where no car is in range. Gaps are bumper to bumper along s.
    """
    ahead = -np.ones((lanes, ahead_count), dtype=np.int64)
    ahead_gap = np.full((lanes, ahead_count), np.inf)
    behind = -np.ones(lanes, dtype=np.int64)
    behind_gap = np.full(lanes, np.inf)
    half_loop = 0.5 * loop_length
    for k in range(s.shape[0]):
        ds = (s[k] - ego_s + half_loop) % loop_length - half_loop
        if abs(ds) > sensor_range:
            continue
        gap = abs(ds) - 0.5 * (length[k] + ego_length)
        for lane in range(lanes):
            centre = (lane + 0.5) * lane_width
            if abs(d[k] - centre) >= 0.5 * lane_width + 0.5 * width[k] - 0.25:
                continue  # its footprint does not reach into this lane (0.25 m: paint tolerance)
            if ds >= 0.0:
                # insert into the sorted list of cars ahead
                j = ahead_count - 1
                if gap >= ahead_gap[lane, j]:
                    continue
                while j > 0 and ahead_gap[lane, j - 1] > gap:
                    ahead_gap[lane, j] = ahead_gap[lane, j - 1]
                    ahead[lane, j] = ahead[lane, j - 1]
                    j -= 1
                ahead_gap[lane, j] = gap
                ahead[lane, j] = k
            elif gap < behind_gap[lane]:
                behind_gap[lane] = gap
                behind[lane] = k
    return ahead, ahead_gap, behind, behind_gap


@dataclass(frozen=True)
class Neighbour:
    """One car near the ego, as the sensors see it."""

    gap: float            # m, bumper to bumper along the lane (negative: overlapping)
    speed: float          # m/s
    ttc: float | None     # s, None when the gap is not closing
    tiv: float | None     # s, None when the rear car stands still
    s: float              # m, its position along the road
    d: float              # m
    length: float         # m

    def as_dict(self) -> dict:
        return {"gap": self.gap, "speed": self.speed, "ttc": self.ttc, "tiv": self.tiv,
                "s": self.s, "d": self.d, "length": self.length}


@dataclass
class Scene:
    """The scene around the ego: per relative lane −1 (left), 0, +1 (right)."""

    ego_s: float
    ego_d: float
    ego_speed: float
    ego_length: float
    lane: int                                  # the lane the ego's centre is in
    lanes: int
    leader: dict[int, Neighbour | None]
    follower: dict[int, Neighbour | None]
    flow: dict[int, list[Neighbour]]           # the next cars ahead in each lane, nearest first
    lane_exists: dict[int, bool]

    def as_dict(self) -> dict:
        """The ``info["scene"]`` form: plain dicts keyed by relative lane."""
        def nd(n):
            return None if n is None else n.as_dict()
        return {rel: {"exists": self.lane_exists[rel], "leader": nd(self.leader[rel]),
                      "follower": nd(self.follower[rel]), "flow": [n.as_dict() for n in self.flow[rel]]}
                for rel in (-1, 0, 1)}


def build_scene(traffic, road, ego_s: float, ego_d: float, ego_speed: float, ego_length: float,
                sensor_range: float = 150.0, ahead_count: int = 3) -> Scene:
    """The scene the ego sees now (relative lane −1 is to its left, towards the yellow line)."""
    ahead, ahead_gap, behind, behind_gap = lane_neighbours(
        traffic.s, traffic.d, traffic.length, traffic.width, ego_s, ego_length, road.length,
        road.lane_width, road.lanes, sensor_range, ahead_count)
    lane = int(road.lane_of(ego_d))
    kappa = float(road.curvature(ego_s))
    leader, follower, flow, exists = {}, {}, {}, {}
    for rel in (-1, 0, 1):
        absolute = lane + rel
        exists[rel] = 0 <= absolute < road.lanes
        leader[rel], follower[rel], flow[rel] = None, None, []
        if not exists[rel]:
            continue
        # gaps along s, stretched to metres along that lane's centre
        stretch = 1.0 + kappa * float(road.lane_center(absolute))
        for j in range(ahead_count):
            k = ahead[absolute, j]
            if k < 0:
                break
            gap = float(ahead_gap[absolute, j]) * stretch
            v = float(traffic.v[k])
            flow[rel].append(Neighbour(gap, v, ttc(gap, ego_speed, v), tiv(gap, ego_speed),
                                       float(traffic.s[k]), float(traffic.d[k]), float(traffic.length[k])))
        leader[rel] = flow[rel][0] if flow[rel] else None
        k = behind[absolute]
        if k >= 0:
            gap = float(behind_gap[absolute]) * stretch
            v = float(traffic.v[k])
            follower[rel] = Neighbour(gap, v, ttc(gap, v, ego_speed), tiv(gap, v),
                                      float(traffic.s[k]), float(traffic.d[k]), float(traffic.length[k]))
    return Scene(ego_s, ego_d, ego_speed, ego_length, lane, road.lanes, leader, follower, flow, exists)


def lane_conflicts(traffic, road, ego_s: float, ego_d: float, ego_speed: float, ego_length: float,
                   reach: float) -> tuple[float | None, float | None]:
    """The least TTC and TIV [s] between the ego and its leader and follower in its own lane
    (within ``reach`` metres; gaps bumper to bumper along s), each None when undefined."""
    ahead, ahead_gap, behind, behind_gap = lane_neighbours(
        traffic.s, traffic.d, traffic.length, traffic.width, ego_s, ego_length, road.length, road.lane_width,
        road.lanes, reach, 1)
    lane = int(road.lane_of(ego_d))
    pairs = []  # (gap, rear speed, front speed)
    if ahead[lane, 0] >= 0:
        pairs.append((float(ahead_gap[lane, 0]), ego_speed, float(traffic.v[ahead[lane, 0]])))
    if behind[lane] >= 0:
        pairs.append((float(behind_gap[lane]), float(traffic.v[behind[lane]]), ego_speed))
    ttcs = [t for t in (ttc(gap, rear, front) for gap, rear, front in pairs) if t is not None]
    tivs = [t for t in (tiv(gap, rear) for gap, rear, _ in pairs) if t is not None]
    return min(ttcs, default=None), min(tivs, default=None)


def finite(x: float | None, cap: float) -> float:
    """A TTC/TIV/gap as a finite number for the observation: None and inf become ``cap``."""
    if x is None or not math.isfinite(x):
        return cap
    return min(x, cap)
