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

from typing import NamedTuple

import numpy as np
from numba import njit

from envs.sim.lanes import lane_centre, lane_of
from envs.sim.primitives import CLOSING_EPS, KERNEL_ONLY, tiv, ttc
from envs.sim.road import curvature_at, loop_ds


@njit(cache=True, **KERNEL_ONLY)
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
            centre = lane_centre(lane, lane_width)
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


@njit(cache=True, nogil=True)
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


class Scene:
    """The scene around the ego: per relative lane −1 (left), 0, +1 (right).

    ``leader`` / ``follower`` map a relative lane to its nearest car ahead / behind (or None),
    ``flow`` to the next cars ahead, nearest first, and ``lane_exists`` to whether the lane is
    there. :func:`build_scene` makes a scene from the sensor rows (:meth:`sensed`): their
    :class:`Neighbour` objects are built when first read, since a training step reads only the
    observation, which is computed from :attr:`table` directly.
    """

    def __init__(self, ego_s: float, ego_d: float, ego_speed: float, ego_length: float, lane: int, lanes: int,
                 leader: dict[int, Neighbour | None], follower: dict[int, Neighbour | None],
                 flow: dict[int, list[Neighbour]], lane_exists: dict[int, bool]) -> None:
        self.ego_s, self.ego_d, self.ego_speed, self.ego_length = ego_s, ego_d, ego_speed, ego_length
        self.lane, self.lanes, self.lane_exists = lane, lanes, lane_exists
        self._neighbours: tuple | None = (leader, follower, flow)
        self._table: np.ndarray | None = None

    @classmethod
    def sensed(cls, table: np.ndarray, ego_s: float, ego_d: float, ego_speed: float, ego_length: float, lane: int,
               lanes: int) -> "Scene":
        """The scene of a :func:`lane_table`; its neighbours are read from the table when first asked for."""
        scene = cls.__new__(cls)
        scene.ego_s, scene.ego_d, scene.ego_speed, scene.ego_length = ego_s, ego_d, ego_speed, ego_length
        scene.lane, scene.lanes = lane, lanes
        scene.lane_exists = {rel: 0 <= lane + rel < lanes for rel in RELATIVE_LANES}
        scene._neighbours, scene._table = None, table
        return scene

    @property
    def leader(self) -> dict[int, Neighbour | None]:
        return self._lanes()[0]

    def leader_in(self, rel: int) -> Neighbour | None:
        """``leader.get(rel)``, read from the table without building the other neighbours (a
        goal that reads one leader need not pay for the whole scene's)."""
        if self._neighbours is not None or rel not in RELATIVE_LANES:
            return self._lanes()[0].get(rel)
        present, gap, speed, s, d, length = self._table[rel + 1, 0].tolist()
        if not present:
            return None
        return Neighbour(gap, speed, ttc(gap, self.ego_speed, speed), tiv(gap, self.ego_speed), s, d, length)

    @property
    def follower(self) -> dict[int, Neighbour | None]:
        return self._lanes()[1]

    @property
    def flow(self) -> dict[int, list[Neighbour]]:
        return self._lanes()[2]

    @property
    def table(self) -> np.ndarray:
        """The scene as a :func:`lane_table`: (3, ahead + 1, 6) rows of (present, gap, speed, s,
        d, length) per relative lane −1, 0, +1, the cars ahead nearest first, then the one behind."""
        if self._table is None:
            self._table = _table_of(*self._lanes())
        return self._table

    def _lanes(self) -> tuple:
        if self._neighbours is None:
            self._neighbours = _neighbours_of(self._table.tolist(), self.ego_speed)
        return self._neighbours

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scene):
            return NotImplemented
        return self._fields() == other._fields()

    def _fields(self) -> tuple:
        return (self.ego_s, self.ego_d, self.ego_speed, self.ego_length, self.lane, self.lanes, self.leader,
                self.follower, self.flow, self.lane_exists)

    def __repr__(self) -> str:
        names = ("ego_s", "ego_d", "ego_speed", "ego_length", "lane", "lanes", "leader", "follower", "flow",
                 "lane_exists")
        return "Scene(" + ", ".join(f"{n}={v!r}" for n, v in zip(names, self._fields(), strict=True)) + ")"

    def as_dict(self) -> dict:
        """The ``info["scene"]`` form: plain dicts keyed by relative lane."""
        def nd(n):
            return None if n is None else n.as_dict()
        leader, follower, flow = self._lanes()
        return {rel: {"exists": self.lane_exists[rel], "leader": nd(leader[rel]),
                      "follower": nd(follower[rel]), "flow": [n.as_dict() for n in flow[rel]]}
                for rel in RELATIVE_LANES}


RELATIVE_LANES = (-1, 0, 1)
"""Left, own, right: the lanes a scene describes (rows 0, 1, 2 of its table)."""


def _neighbours_of(table: list, ego_speed: float) -> tuple:
    """(leader, follower, flow) of a :func:`lane_table` (as nested lists)."""
    leader, follower, flow = {}, {}, {}
    for rel, slots in zip(RELATIVE_LANES, table, strict=True):
        *ahead, behind = slots
        cars = flow[rel] = []
        for present, gap, speed, s, d, length in ahead:
            if not present:
                break  # no more cars ahead
            cars.append(Neighbour(gap, speed, ttc(gap, ego_speed, speed), tiv(gap, ego_speed), s, d, length))
        leader[rel] = cars[0] if cars else None
        present, gap, speed, s, d, length = behind
        follower[rel] = Neighbour(gap, speed, ttc(gap, speed, ego_speed), tiv(gap, speed), s, d, length) \
            if present else None
    return leader, follower, flow


def _table_of(leader: dict, follower: dict, flow: dict) -> np.ndarray:
    """The :func:`lane_table` of a scene given by its neighbours (as the simulator bridges build it)."""
    ahead = max([1] + [len(cars) for cars in flow.values()])
    table = np.zeros((3, ahead + 1, 6))
    for r, rel in enumerate(RELATIVE_LANES):
        cars = flow.get(rel) or ([leader[rel]] if leader.get(rel) is not None else [])
        for j, n in enumerate(cars):
            table[r, j] = (1.0, n.gap, n.speed, n.s, n.d, n.length)
        if follower.get(rel) is not None:
            n = follower[rel]
            table[r, ahead] = (1.0, n.gap, n.speed, n.s, n.d, n.length)
    return table


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
def lane_table(s: np.ndarray, d: np.ndarray, length: np.ndarray, width: np.ndarray, v: np.ndarray, ego_s: float,
               ego_length: float, loop_length: float, lane_width: float, lanes: int, sensor_range: float,
               ahead_count: int, lane: int, kappa: float) -> np.ndarray:
    """:func:`scene_rows` of the lanes left of, at and right of ``lane`` (rows 0, 1, 2; no car
    in a lane that is not there), their gaps stretched from s to metres along each lane's centre
    (``Road.lane_center``) at curvature ``kappa``: the (3, ahead_count + 1, 6) table of a Scene."""
    rows = scene_rows(s, d, length, width, v, ego_s, ego_length, loop_length, lane_width, lanes, sensor_range,
                      ahead_count)
    table = np.zeros((3, ahead_count + 1, 6))
    for r in range(3):
        absolute = lane + r - 1
        if absolute < 0 or absolute >= lanes:
            continue
        stretch = 1.0 + kappa * lane_centre(absolute, lane_width)
        for j in range(ahead_count + 1):
            if rows[absolute, j, 0] != 0.0:
                table[r, j] = rows[absolute, j]
                table[r, j, 1] = rows[absolute, j, 1] * stretch
    return table


def build_scene(traffic, road, ego_s: float, ego_d: float, ego_speed: float, ego_length: float,
                sensor_range: float = 150.0, ahead_count: int = 3) -> Scene:
    """The scene the ego sees now (relative lane −1 is to its left, towards the yellow line)."""
    p = road.pieces
    table, lane = _sensed_table(traffic.s, traffic.d, traffic.length, traffic.width, traffic.v, ego_s, ego_d,
                                ego_length, road.length, road.lane_width, road.lanes, sensor_range, ahead_count, p.cx,
                                p.cy, p.step)
    return Scene.sensed(table, ego_s, ego_d, ego_speed, ego_length, lane, road.lanes)


@njit(cache=True, nogil=True)
def _sensed_table(s, d, length, width, v, ego_s, ego_d, ego_length, loop_length, lane_width, lanes, sensor_range,
                  ahead_count, cx, cy, step):
    """:func:`build_scene`'s lane (``Road.lane_of``) and :func:`lane_table` at the reference
    line's curvature under the ego (``Road.curvature``), in one compiled call."""
    lane = lane_of(ego_d, lane_width, lanes)
    table = lane_table(s, d, length, width, v, ego_s, ego_length, loop_length, lane_width, lanes, sensor_range,
                       ahead_count, lane, curvature_at(cx, cy, step, ego_s))
    return table, lane


@njit(cache=True, nogil=True)
def conflict_times(s, d, length, width, v, ego_s, ego_length, ego_speed, loop_length, lane_width, lane, reach):
    """:func:`lane_conflicts`' TTC and TIV in one compiled call, NaN for None."""
    lead, lead_gap, follow, follow_gap = lane_pair(s, d, length, width, ego_s, ego_length, loop_length, lane_width,
                                                   lane, reach)
    least_ttc = least_tiv = np.nan
    if lead >= 0:  # the ego behind its leader
        least_ttc, least_tiv = time_or_nan(lead_gap, ego_speed - v[lead]), time_or_nan(lead_gap, ego_speed)
    if follow >= 0:  # the follower behind the ego
        least_ttc = least_time(least_ttc, time_or_nan(follow_gap, v[follow] - ego_speed))
        least_tiv = least_time(least_tiv, time_or_nan(follow_gap, v[follow]))
    return least_ttc, least_tiv


@njit(cache=True)
def time_or_nan(gap: float, rate: float) -> float:
    """``ttc`` / ``tiv``'s max(gap, 0) / rate (their rate is the closing speed / the rear speed), NaN for
    None: their compiled form, for the compiled readings of a scene (here and ``envs.observation``)."""
    if rate <= CLOSING_EPS:
        return np.nan
    return (0.0 if 0.0 > gap else gap) / rate


@njit(cache=True)
def least_time(first: float, then: float) -> float:
    """The lesser of two times, NaN for None (a time seen first wins a tie)."""
    if first != first:
        return then
    return first if then != then or not then < first else then


def lane_conflicts(traffic, road, ego_s: float, ego_d: float, ego_speed: float, ego_length: float,
                   reach: float) -> tuple[float | None, float | None]:
    """The least TTC and TIV [s] between the ego and its leader and follower in its own lane
    (within ``reach`` metres; gaps bumper to bumper along s), each None when undefined."""
    s, d, v, _, length, width = traffic.arrays()
    least_ttc, least_tiv = conflict_times(s, d, length, width, v, ego_s, ego_length, ego_speed, road.length,
                                           road.lane_width, int(road.lane_of(ego_d)), reach)
    return (None if least_ttc != least_ttc else least_ttc), (None if least_tiv != least_tiv else least_tiv)
