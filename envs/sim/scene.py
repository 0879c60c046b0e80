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
from typing import NamedTuple

import numpy as np
from numba import njit

from envs.sim.primitives import tiv, ttc
from envs.sim.road import loop_ds


@njit(cache=True, inline="always")
def _find_neighbours(s, d, length, width, ego_s, ego_length, loop_length, lane_width, lanes, sensor_range,
                     ahead, ahead_gap, behind, behind_gap) -> None:
    """Fill ``ahead`` (lanes, count) / ``ahead_gap`` and ``behind`` (lanes,) / ``behind_gap``
    (index −1 and gap inf where none) for the lanes in ``lanes``; see :func:`lane_neighbours`."""
    ahead_count = ahead.shape[1]
    for k in range(s.shape[0]):
        ds = loop_ds(s[k], ego_s, loop_length)
        if abs(ds) > sensor_range:
            continue
        gap = abs(ds) - 0.5 * (length[k] + ego_length)
        for lane in lanes:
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
    _find_neighbours(s, d, length, width, ego_s, ego_length, loop_length, lane_width, range(lanes), sensor_range,
                     ahead, ahead_gap, behind, behind_gap)
    return ahead, ahead_gap, behind, behind_gap


@njit(cache=True)
def lane_pair(s: np.ndarray, d: np.ndarray, length: np.ndarray, width: np.ndarray, ego_s: float, ego_length: float,
              loop_length: float, lane_width: float, lane: int, reach: float) -> tuple[int, float, int, float]:
    """:func:`lane_neighbours` of one lane with one car ahead: (leader index, its gap, follower
    index, its gap), index −1 where none is within ``reach``."""
    ahead = -np.ones((lane + 1, 1), dtype=np.int64)
    ahead_gap = np.full((lane + 1, 1), np.inf)
    behind = -np.ones(lane + 1, dtype=np.int64)
    behind_gap = np.full(lane + 1, np.inf)
    _find_neighbours(s, d, length, width, ego_s, ego_length, loop_length, lane_width, range(lane, lane + 1), reach,
                     ahead, ahead_gap, behind, behind_gap)
    return ahead[lane, 0], ahead_gap[lane, 0], behind[lane], behind_gap[lane]


class Neighbour(NamedTuple):
    """One car near the ego, as the sensors see it."""

    gap: float            # m, bumper to bumper along the lane (negative: overlapping)
    speed: float          # m/s
    ttc: float | None     # s, None when the gap is not closing
    tiv: float | None     # s, None when the rear car stands still
    s: float              # m, its position along the road
    d: float              # m
    length: float         # m

    def as_dict(self) -> dict:
        gap, speed, ttc_, tiv_, s, d, length = self  # unpacked: half the time of seven attribute reads
        return {"gap": gap, "speed": speed, "ttc": ttc_, "tiv": tiv_, "s": s, "d": d, "length": length}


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


@njit(cache=True)
def scene_rows(s: np.ndarray, d: np.ndarray, length: np.ndarray, width: np.ndarray, v: np.ndarray, ego_s: float,
               ego_length: float, loop_length: float, lane_width: float, lanes: int, sensor_range: float,
               ahead_count: int) -> np.ndarray:
    """:func:`lane_neighbours` with the cars' numbers gathered: (lanes, ahead_count + 1, 6) rows
    of (present, gap along s, speed, s, d, length), the cars ahead nearest first, then the one
    behind; present is 1.0 for a car, 0.0 for none (and then none further ahead either)."""
    ahead, ahead_gap, behind, behind_gap = lane_neighbours(s, d, length, width, ego_s, ego_length, loop_length,
                                                           lane_width, lanes, sensor_range, ahead_count)
    rows = np.zeros((lanes, ahead_count + 1, 6))
    for lane in range(lanes):
        for j in range(ahead_count + 1):
            k = ahead[lane, j] if j < ahead_count else behind[lane]
            if k < 0:
                continue
            gap = ahead_gap[lane, j] if j < ahead_count else behind_gap[lane]
            rows[lane, j, 0], rows[lane, j, 1], rows[lane, j, 2] = 1.0, gap, v[k]
            rows[lane, j, 3], rows[lane, j, 4], rows[lane, j, 5] = s[k], d[k], length[k]
    return rows


def build_scene(traffic, road, ego_s: float, ego_d: float, ego_speed: float, ego_length: float,
                sensor_range: float = 150.0, ahead_count: int = 3) -> Scene:
    """The scene the ego sees now (relative lane −1 is to its left, towards the yellow line)."""
    rows = scene_rows(traffic.s, traffic.d, traffic.length, traffic.width, traffic.v, ego_s, ego_length,
                      road.length, road.lane_width, road.lanes, sensor_range, ahead_count).tolist()
    lane = int(road.lane_of(ego_d))
    kappa = float(road.curvature(ego_s))
    leader, follower, flow, exists = {}, {}, {}, {}
    for rel in (-1, 0, 1):
        absolute = lane + rel
        exists[rel] = 0 <= absolute < road.lanes
        leader[rel], follower[rel], flow[rel] = None, None, []
        if not exists[rel]:
            continue
        # gaps along s, stretched to metres along that lane's centre (Road.lane_center)
        stretch = 1.0 + kappa * ((absolute + 0.5) * road.lane_width)
        *ahead, behind = rows[absolute]
        cars = flow[rel]
        for present, gap, speed, s, d, length in ahead:
            if not present:
                break  # no more cars ahead
            gap *= stretch
            cars.append(Neighbour(gap, speed, ttc(gap, ego_speed, speed), tiv(gap, ego_speed), s, d, length))
        leader[rel] = cars[0] if cars else None
        present, gap, speed, s, d, length = behind
        if present:
            gap *= stretch
            follower[rel] = Neighbour(gap, speed, ttc(gap, speed, ego_speed), tiv(gap, speed), s, d, length)
    return Scene(ego_s, ego_d, ego_speed, ego_length, lane, road.lanes, leader, follower, flow, exists)


def lane_conflicts(traffic, road, ego_s: float, ego_d: float, ego_speed: float, ego_length: float,
                   reach: float) -> tuple[float | None, float | None]:
    """The least TTC and TIV [s] between the ego and its leader and follower in its own lane
    (within ``reach`` metres; gaps bumper to bumper along s), each None when undefined."""
    lead, lead_gap, follow, follow_gap = lane_pair(traffic.s, traffic.d, traffic.length, traffic.width, ego_s,
                                                   ego_length, road.length, road.lane_width,
                                                   int(road.lane_of(ego_d)), reach)
    least_ttc = least_tiv = None
    if lead >= 0:  # the ego behind its leader
        least_ttc, least_tiv = ttc(lead_gap, ego_speed, traffic.v.item(lead)), tiv(lead_gap, ego_speed)
    if follow >= 0:  # the follower behind the ego
        v = traffic.v.item(follow)
        least_ttc, least_tiv = _least(least_ttc, ttc(follow_gap, v, ego_speed)), _least(least_tiv, tiv(follow_gap, v))
    return least_ttc, least_tiv


def _least(first: float | None, then: float | None) -> float | None:
    """``min`` of the values that are not None (the first of equals), or None."""
    if first is None:
        return then
    return first if then is None or not then < first else then


def finite(x: float | None, cap: float) -> float:
    """A TTC/TIV/gap as a finite number for the observation: None and inf become ``cap``."""
    if x is None or not math.isfinite(x):
        return cap
    return min(x, cap)
