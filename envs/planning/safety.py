"""The safety filter: every rule that decides whether a trajectory is safe among the traffic.

The traffic is seen as a :class:`TrafficSnapshot` (the cars near the ego at one moment, in
Frenet terms) and predicted with one model: constant speed along the road, and a car in mid
lane change finishing it at its current lateral rate, stopping at its target lane centre
(:func:`predict`, and the same rule per sample time inside :func:`vet_candidates`).

The rules, with the numbers in :class:`SafetyRules` (``safety`` in ``configs/env.yaml``):

* *Vetting* (:func:`vet_candidates`, compiled, all candidates at once): at every sample time
  the ego's box (with a margin) must not overlap a car's, each box yawed to its direction of
  motion (the ego's from its candidate's ḋ/ṡ, a car's from its predicted lateral rate: a car
  moving sideways reaches into a lane with a corner first); a car ahead in the ego's path must
  stay at a time gap (TIV) of at least ``tiv_min``; a car the ego moves in front of (a new
  follower) must keep at least ``tiv_min`` behind it. Cars already behind the ego in its own
  lane are left out of the last rule (:func:`behind_in_ego_lane`): the ego cannot make room
  behind itself.
* *Beginning a lane change* (:func:`lane_change_blocked`): not with a car in the target lane
  alongside, or coming up from behind too close (TIV under ``tiv_min`` or TTC under
  ``ttc_min``). Such a car reacts to the ego cutting in, so predicting it at constant speed
  past the ego is not safe.

A lane change is so admitted only if the whole manoeuvre stays clear of a follower that does not
yield: the vetting runs over the full horizon, which covers the longest lane change (the config
refuses a horizon shorter than ``executor.change_times``), from the stitch point on (the
committed points of the latency were vetted when they were planned), with every car at its
constant speed; no abort is counted on.

(Keeping the comfortable headway is the planner's cost, not a safety rule.)
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from envs.planning.jmt import CandidateSet
from envs.sim.lanes import lane_centre
from envs.sim.primitives import KERNEL_ONLY, footprint_extents, held_position_velocity
from envs.sim.road import curvature_at, loop_ds


class TrafficSnapshot(NamedTuple):
    """The cars near the ego at one moment, as the prediction needs them (n cars)."""

    s: np.ndarray       # (n,) m along the reference line, on [0, loop length)
    d: np.ndarray       # (n,) m, lateral offset, positive to the right of the reference line
    s_dot: np.ndarray   # (n,) m/s along the reference line (Cartesian speed / (1 + κ·d))
    d_dot: np.ndarray   # (n,) m/s, lateral rate (non-zero in a lane change)
    d_goal: np.ndarray  # (n,) m, the centre of the lane each car is in or heading for
    length: np.ndarray  # (n,) m
    width: np.ndarray   # (n,) m


class PredictedCars(NamedTuple):
    """A snapshot predicted to the start of a new trajectory (t = 0 of its candidates).

    ``s`` is unwrapped around the ego: the ego's start s plus the signed distance along the
    loop, so that it compares directly with the candidates' s(t).
    """

    s: np.ndarray       # (n,) m
    d: np.ndarray       # (n,) m
    s_dot: np.ndarray   # (n,) m/s
    d_dot: np.ndarray   # (n,) m/s
    d_goal: np.ndarray  # (n,) m
    length: np.ndarray  # (n,) m
    width: np.ndarray   # (n,) m


class SafetyRules(NamedTuple):
    """The numbers of the safety rules (``safety`` in ``configs/env.yaml``)."""

    margin_s: float         # m added to the boxes along the road
    margin_d: float         # m added across the road
    tiv_min: float          # s, least time gap to a leader and from a new follower
    ttc_min: float          # s, least TTC from a new follower when a lane change begins
    min_gap: float          # m, at standstill
    own_lane_margin: float  # m of lateral slack within which a car behind shares the ego's lane

    @classmethod
    def from_config(cls, safety: dict) -> "SafetyRules":
        """The rules from the ``safety`` section of the env config."""
        return cls(float(safety["margin_s"]), float(safety["margin_d"]), float(safety["tiv_min"]),
                   float(safety["ttc_min"]), float(safety["min_gap"]), float(safety["own_lane_margin"]))


class EgoSize(NamedTuple):
    """The ego's box."""

    length: float  # m
    width: float   # m


# --- the traffic and its prediction ---------------------------------------------------------

def snapshot_from_traffic(traffic, road, ego_s: float, reach: float) -> TrafficSnapshot:
    """The cars of a :class:`envs.sim.traffic.Traffic` within ``reach`` metres of the ego along
    the road (its public arrays: s, d, v, lane, length, width, d_dot())."""
    rows = _snapshot_kernel(traffic_arrays(traffic), road_frame(road), float(ego_s), float(reach))
    return TrafficSnapshot(*rows)  # each field a row of one array: one allocation, not seven


def traffic_arrays(traffic) -> tuple:
    """What :func:`snapshot_rows` reads of a traffic: (s, d, v, lane, length, width, d_dot), the
    lateral rates as the other drivers read them (``Traffic.signalled_d_dot``)."""
    return *traffic.arrays(), traffic.signalled_d_dot()


def road_frame(road) -> tuple:
    """What :func:`snapshot_rows` reads of a road: (cx, cy, step, loop length, lane width)."""
    pieces = road.pieces
    return pieces.cx, pieces.cy, pieces.step, pieces.length, road.lane_width


@njit(cache=True, error_model="numpy")
def snapshot_rows(traffic, road, ego_s: float, reach: float) -> np.ndarray:
    """:func:`snapshot_from_traffic` for compiled callers, on :func:`traffic_arrays` and
    :func:`road_frame`: the snapshot's fields as the rows of one (7, n) array."""
    s, d, v, lane, length, width, d_dot = traffic
    cx, cy, step, loop_length, lane_width = road
    near = np.empty(s.shape[0], dtype=np.int64)
    n = 0
    for c in range(s.shape[0]):
        if abs(loop_ds(s[c], ego_s, loop_length)) < reach:
            near[n] = c
            n += 1
    rows = np.empty((7, n))
    for j in range(n):
        c = near[j]
        rows[0, j], rows[1, j] = s[c], d[c]
        rows[2, j] = v[c] / (1.0 + curvature_at(cx, cy, step, s[c]) * d[c])  # ṡ along the reference line
        rows[3, j] = d_dot[c]
        rows[4, j] = lane_centre(lane[c], lane_width)
        rows[5, j], rows[6, j] = length[c], width[c]
    return rows


@njit(cache=True, error_model="numpy")
def _snapshot_kernel(traffic, road, ego_s, reach):
    return snapshot_rows(traffic, road, ego_s, reach)


@njit(cache=True)
def predicted_d(d: float, d_dot: float, d_goal: float, t: float) -> float:
    """Lateral offset at t of a car at d moving sideways at d_dot that stops at d_goal."""
    p = d + d_dot * t
    if (d_dot > 0.0 and p > d_goal) or (d_dot < 0.0 and p < d_goal):
        return d_goal
    return p


def predict(snapshot: TrafficSnapshot, road, ego_start_s: float, t: float) -> PredictedCars:
    """The snapshot ``t`` seconds later (constant speed along the road, lane changes finished),
    with s unwrapped around the ego's (unwrapped) start ``ego_start_s``."""
    s, d = predict_positions(snapshot.s, snapshot.d, snapshot.s_dot, snapshot.d_dot, snapshot.d_goal,
                             float(road.length), float(ego_start_s), float(t))
    return PredictedCars(s, d, snapshot.s_dot, snapshot.d_dot, snapshot.d_goal, snapshot.length,
                         snapshot.width)


@njit(cache=True, error_model="numpy")
def predict_positions(s, d, s_dot, d_dot, d_goal, loop_length: float, ego_start_s: float,
                      t: float) -> tuple[np.ndarray, np.ndarray]:
    """s (unwrapped around ``ego_start_s``) and d of a snapshot's cars ``t`` seconds later: the
    arrays of :func:`predict`, for compiled callers."""
    ego_s = ego_start_s % loop_length
    n = s.shape[0]
    s_t, d_t = np.empty(n), np.empty(n)
    for c in range(n):
        s_t[c] = ego_start_s + loop_ds(s[c], ego_s, loop_length) + s_dot[c] * t
        d_t[c] = predicted_d(d[c], d_dot[c], d_goal[c], t)
    return s_t, d_t


# --- the rules --------------------------------------------------------------------------------

def behind_in_ego_lane(start: np.ndarray, cars: PredictedCars, ego_width: float,
                       rules: SafetyRules) -> np.ndarray:
    """Cars behind the ego in a lane it occupies at the start (s, ṡ, s̈, d, ḋ, d̈): their
    following distance is their business (the ego cannot make room behind itself)."""
    return behind_in_lane(float(start[0]), float(start[3]), cars.s, cars.d, cars.width, float(ego_width),
                          float(rules.own_lane_margin))


@njit(cache=True)
def behind_in_lane(start_s: float, start_d: float, s: np.ndarray, d: np.ndarray, width: np.ndarray,
                   ego_width: float, own_lane_margin: float) -> np.ndarray:
    """:func:`behind_in_ego_lane` on the cars' arrays, for compiled callers."""
    out = np.empty(s.shape[0], dtype=np.bool_)
    for c in range(s.shape[0]):
        reach = 0.5 * (width[c] + ego_width) + own_lane_margin
        out[c] = s[c] < start_s and abs(d[c] - start_d) < reach
    return out


def lane_change_blocked(start: np.ndarray, target_d: float, lane_width: float, cars: PredictedCars,
                        ego_length: float, rules: SafetyRules) -> bool:
    """Before a lane change begins: is a car in the target lane (centre ``target_d``) alongside
    the ego, or coming up from behind too close (TIV under ``tiv_min`` or TTC under ``ttc_min``)?"""
    return change_blocked(float(start[0]), float(start[1]), float(target_d), float(lane_width), cars.s, cars.d,
                          cars.s_dot, cars.length, float(ego_length), tuple(rules))


@njit(cache=True, error_model="numpy")
def change_blocked(start_s: float, start_v: float, target_d: float, lane_width: float, s: np.ndarray,
                   d: np.ndarray, s_dot: np.ndarray, length: np.ndarray, ego_length: float, rules) -> bool:
    """:func:`lane_change_blocked` on the cars' arrays (``rules`` a plain tuple), for compiled callers."""
    margin_s, _, tiv_min, ttc_min, min_gap, _ = rules
    for c in range(s.shape[0]):
        half = 0.5 * (length[c] + ego_length)
        if not (abs(d[c] - target_d) < 0.5 * lane_width and s[c] < start_s + half):
            continue  # neither behind the ego in the target lane nor alongside it
        gap = start_s - s[c] - half  # bumper to bumper, positive when the car is behind
        v = s_dot[c]
        closing = v - start_v
        if gap < margin_s or gap < min_gap + tiv_min * v or (closing > 0 and gap < ttc_min * closing):
            return True
    return False


def vet_candidates(candidates: CandidateSet, times: np.ndarray, cars: PredictedCars,
                   behind_in_lane: np.ndarray, ego: EgoSize, rules: SafetyRules,
                   loop_length: float) -> tuple[np.ndarray, np.ndarray]:
    """Safety verdict of every candidate at the sample ``times`` (s from its start).

    ``cars`` are predicted to the candidates' start; ``behind_in_lane`` is
    :func:`behind_in_ego_lane` of them. Returns (safe bool (K,), first unsafe car index (K,) or −1).
    """
    # plain tuples into the kernel: numba's fast dispatch path (see jmt.check_candidates)
    return _vet_kernel(tuple(candidates), times, tuple(cars), behind_in_lane, tuple(ego), tuple(rules),
                       loop_length)


@njit(cache=True, **KERNEL_ONLY)
def _conflict(es: float, ev: float, ed: float, ego_along: float, ego_across: float, cs_t: float, cd_t: float,
              car_v: float, car_along: float, car_across: float, behind_in_lane: bool, rules,
              loop_length: float) -> bool:
    """Whether the ego at (es, ed) moving at ev and a car at (cs_t, cd_t) moving at car_v break a
    vetting rule (boxes, TIV to a leader, TIV of a new follower); ``*_along`` / ``*_across`` are
    their yawed boxes' half extents (:func:`envs.sim.primitives.footprint_extents`)."""
    margin_s, margin_d, tiv_min, _, min_gap, _ = rules
    lateral = abs(cd_t - ed) - (car_across + ego_across)
    if lateral >= margin_d:
        return False  # clear across the road (most cars: asked first, it spares the modulo)
    ds = loop_ds(cs_t, es, loop_length)
    gap = abs(ds) - (car_along + ego_along)
    if gap < margin_s:
        return True
    if ds > 0.0:  # a car ahead of the ego in its path
        return gap < min_gap + tiv_min * ev
    # cutting in ahead of a car too closely
    return not behind_in_lane and gap < min_gap + tiv_min * car_v


@njit(cache=True)
def predicted_footprints(times, cars):
    """Every car at every sample time: s, d and its yawed box's half extents, each (T, n)."""
    car_s, car_d, car_v, car_d_dot, car_d_goal, car_length, car_width = cars
    n_t, n = times.shape[0], car_s.shape[0]
    s_t, d_t = np.empty((n_t, n)), np.empty((n_t, n))
    along, across = np.empty((n_t, n)), np.empty((n_t, n))
    for c in range(n):
        steady = car_d_dot[c] == 0.0  # not changing lanes: one box at every time
        box_along, box_across = footprint_extents(car_length[c], car_width[c], car_v[c], 0.0)
        for ti in range(n_t):
            t = times[ti]
            s_t[ti, c] = car_s[c] + car_v[c] * t
            d = predicted_d(car_d[c], car_d_dot[c], car_d_goal[c], t)
            d_t[ti, c] = d
            if not steady:
                rate = 0.0 if d == car_d_goal[c] else car_d_dot[c]  # the change is over once at its lane centre
                box_along, box_across = footprint_extents(car_length[c], car_width[c], car_v[c], rate)
            along[ti, c], across[ti, c] = box_along, box_across
    return s_t, d_t, along, across


@njit(cache=True)
def first_conflict(cs_k, cd_k, ts_k: float, td_k: float, times, footprints, car_v, behind_in_lane, ego, rules,
                   loop_length: float) -> int:
    """The first car (its index) one candidate breaks a vetting rule with, or −1 if it is safe;
    ``footprints`` are :func:`predicted_footprints` of the cars at the sample ``times``."""
    s_t, d_t, car_along, car_across = footprints
    ego_length, ego_width = ego
    for ti in range(times.shape[0]):
        t = times[ti]
        es, ev = held_position_velocity(cs_k, ts_k, t)
        ed, ed_dot = held_position_velocity(cd_k, td_k, t)
        ego_along, ego_across = footprint_extents(ego_length, ego_width, ev, ed_dot)
        for c in range(s_t.shape[1]):
            if _conflict(es, ev, ed, ego_along, ego_across, s_t[ti, c], d_t[ti, c], car_v[c],
                         car_along[ti, c], car_across[ti, c], behind_in_lane[c], rules, loop_length):
                return c
    return -1


@njit(cache=True)
def _vet_kernel(candidates, times, cars, behind_in_lane, ego, rules, loop_length):
    """:func:`vet_candidates` with the groups as plain tuples (in the fields' order)."""
    cs, cd, T_s, T_d = candidates
    footprints = predicted_footprints(times, cars)
    K = cs.shape[0]
    safe = np.ones(K, dtype=np.bool_)
    culprit = -np.ones(K, dtype=np.int64)
    for k in range(K):
        c = first_conflict(cs[k], cd[k], T_s[k], T_d[k], times, footprints, cars[2], behind_in_lane, ego, rules,
                           loop_length)
        if c >= 0:
            safe[k] = False
            culprit[k] = c
    return safe, culprit
