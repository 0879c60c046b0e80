"""The candidate set around a goal, and its cost (Werling et al. 2010, "perturbed goals").

Longitudinal candidates: quartics to the target speed plus each speed offset (capped to
[0, cap]) for each manoeuvre time (velocity keeping), and, with a leader, quintics that end
``follow_min_gap + follow_headway·v`` behind its predicted position at its speed (following).
Lateral candidates: quintics to the goal lane centre at rest, for each lateral manoeuvre time.
Every longitudinal one is paired with every lateral one. The cost, in Werling's form:

    cost = w_jerk·(∫j_s² + ∫j_d²) + w_time·(T_s + T_d) + w_speed·(v_end − target)²
         + w_gap·Σ (wanted gap − gap)² over the sample times where the leader is nearer than wanted

Compiled with numba; the groups cross into the kernel as plain tuples (numba's fast dispatch).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from envs.planning.jmt import CandidateSet, jerk_integral, quartic_row, quintic_row
from envs.sim.primitives import KERNEL_ONLY, held_position_velocity
from envs.sim.road import curvature_at


class ManoeuvreTimes(NamedTuple):
    """The grid of the perturbed goals."""

    lateral: np.ndarray        # s, durations of d(t)
    longitudinal: np.ndarray   # s, durations of s(t)
    speed_offsets: np.ndarray  # m/s around the target speed (velocity keeping)


class Leader(NamedTuple):
    """The goal lane's leader, predicted to the start of the candidates."""

    s: float            # m, unwrapped like the start's s
    speed: float        # m/s along the road; negative: there is no leader
    half_length: float  # m, half the sum of its length and the ego's

    @classmethod
    def none(cls) -> "Leader":
        return cls(0.0, -1.0, 0.0)


class Following(NamedTuple):
    """The gap ACC aims for behind its leader: ``min_gap + headway·v``."""

    min_gap: float  # m
    headway: float  # s


class CostWeights(NamedTuple):
    """The weights of the Werling cost."""

    jerk: float
    time: float
    speed: float
    proximity: float


class SpeedCap(NamedTuple):
    """How the curvature ahead caps the speed along the road (:func:`speed_cap`)."""

    v_limit: float    # m/s, the Cartesian speed limit
    margin: float     # m/s kept under it
    samples: int      # points along the road ahead
    min_speed: float  # m/s: the stretch ahead is max(ṡ, min_speed)·horizon + extra long
    extra: float      # m
    horizon: float    # s


@njit(cache=True, error_model="numpy")
def speed_cap(cx: np.ndarray, cy: np.ndarray, step: float, s: float, sd: float, offsets: np.ndarray, cap) -> float:
    """ṡ that keeps the Cartesian speed ṡ·(1 + κ·d) under the limit over the road ahead of s
    (road pieces ``cx``, ``cy`` of ``step`` metres) at ṡ = sd, at each of the ``offsets`` d;
    ``cap`` a :class:`SpeedCap` as a plain tuple. The points ahead are numpy's
    ``linspace(0, reach, samples)``, bit for bit."""
    v_limit, margin, samples, min_speed, extra, horizon = cap
    reach = (min_speed if min_speed > sd else sd) * horizon + extra
    div = samples - 1
    spacing = reach / div if div > 0 else math.nan
    factor = -math.inf
    for i in range(samples):
        if div <= 0:
            along = i * reach
        elif spacing == 0.0:
            along = i / div * reach
        else:
            along = i * spacing
        along = reach if (i == samples - 1 and samples > 1) else along + 0.0
        kappa = curvature_at(cx, cy, step, s + along)
        for d in offsets:
            f = 1.0 + kappa * d
            if f > factor or f != f:  # the largest stretch; a NaN sticks, as in np.max
                factor = f
    return (v_limit - margin) / factor


@njit(cache=True, error_model="numpy")
def goal_leader(s: np.ndarray, d: np.ndarray, s_dot: np.ndarray, length: np.ndarray, ego_s: float, d_goal: float,
                lane_width: float, ego_length: float, cap: float) -> tuple[float, float, float]:
    """The :class:`Leader` (as a plain tuple) of predicted cars (s, d, ṡ, length): the nearest
    ahead of ``ego_s`` in the goal lane (centre ``d_goal``), its speed capped to ``cap``."""
    best = -1
    for c in range(s.shape[0]):
        ahead = s[c] - ego_s
        if abs(d[c] - d_goal) < 0.5 * lane_width and ahead > 0 and (best < 0 or ahead < s[best] - ego_s):
            best = c
    if best < 0:
        return 0.0, -1.0, 0.0  # Leader.none()
    v = s_dot[best]
    return s[best], cap if cap < v else v, 0.5 * (length[best] + ego_length)


def build_candidates(start: np.ndarray, d_goal: float, grid: ManoeuvreTimes, target: float, cap: float,
                     leader: Leader, following: Following, weights: CostWeights,
                     sample_times: np.ndarray) -> tuple[CandidateSet, np.ndarray]:
    """Every pairing of a longitudinal and a lateral polynomial from ``start`` (s, ṡ, s̈, d, ḋ, d̈),
    and its cost (K,): target speed ``target`` and speed cap ``cap`` [m/s along the road], goal
    lane centre ``d_goal`` [m]; the leader's closeness summed over ``sample_times`` [s]."""
    cs, cd, T_s, T_d, cost = candidate_arrays(start, d_goal, tuple(grid), target, cap, tuple(leader),
                                           tuple(following), tuple(weights), sample_times)
    return CandidateSet(cs, cd, T_s, T_d), cost


@njit(cache=True, error_model="numpy", **KERNEL_ONLY)
def _shortfall(c, T, times, leader, following):
    """Σ over the sample times of (wanted gap − gap)² where the gap to the leader is short."""
    lead_s, lead_v, lead_half = leader
    follow_min_gap, follow_headway = following
    total = 0.0
    for t in times:
        s, v = held_position_velocity(c, T, t)
        gap = lead_s + lead_v * t - lead_half - s
        want = follow_min_gap + follow_headway * v
        if gap < want:
            total += (want - gap) * (want - gap)
    return total


@njit(cache=True, error_model="numpy", **KERNEL_ONLY)
def _longitudinal(start, grid, target, cap, leader, following, weights, times):
    """The longitudinal polynomials (m, 6), their durations (m,) and costs (m,)."""
    _, long_T, offsets = grid
    lead_s, lead_v, lead_half = leader
    follow_min_gap, follow_headway = following
    w_jerk, _, w_speed, w_gap = weights
    n_long = long_T.shape[0] * (offsets.shape[0] + 1)
    cs_long = np.empty((n_long, 6))
    T_long = np.empty(n_long)
    cost_long = np.empty(n_long)
    m = 0
    for T in long_T:  # velocity keeping
        for off in offsets:
            v_end = min(max(target + off, 0.0), cap)
            quartic_row(start[0], start[1], start[2], v_end, 0.0, T, cs_long[m])
            T_long[m] = T
            cost_long[m] = w_jerk * jerk_integral(cs_long[m], T) + w_speed * (v_end - target) ** 2
            m += 1
    if lead_v >= 0.0:
        for T in long_T:  # following the leader at the time gap
            s_target = lead_s + lead_v * T - lead_half - (follow_min_gap + follow_headway * lead_v)
            if s_target > start[0]:
                quintic_row(start[0], start[1], start[2], s_target, lead_v, 0.0, T, cs_long[m])
                T_long[m] = T
                cost_long[m] = w_jerk * jerk_integral(cs_long[m], T) + w_speed * (lead_v - target) ** 2
                m += 1
        for i in range(m):  # closeness to the leader, for every longitudinal candidate
            cost_long[i] += w_gap * _shortfall(cs_long[i], T_long[i], times, leader, following)
    return cs_long[:m], T_long[:m], cost_long[:m]


@njit(cache=True, error_model="numpy")
def candidate_arrays(start, d_goal, grid, target, cap, leader, following, weights, times):
    """:func:`build_candidates` with the groups as plain tuples (in the fields' order)."""
    lat_T = grid[0]
    w_jerk, w_time, _, _ = weights
    cs_long, T_long, cost_long = _longitudinal(start, grid, target, cap, leader, following, weights, times)
    n_lat = lat_T.shape[0]
    cd_lat = np.empty((n_lat, 6))
    cost_lat = np.empty(n_lat)
    for j in range(n_lat):
        quintic_row(start[3], start[4], start[5], d_goal, 0.0, 0.0, lat_T[j], cd_lat[j])
        cost_lat[j] = w_jerk * jerk_integral(cd_lat[j], lat_T[j])
    m = cs_long.shape[0]
    K = m * n_lat
    cs = np.empty((K, 6))
    cd = np.empty((K, 6))
    T_s = np.empty(K)
    T_d = np.empty(K)
    cost = np.empty(K)
    k = 0
    for i in range(m):
        for j in range(n_lat):
            for q in range(6):  # element by element: a row view costs more than its six copies
                cs[k, q] = cs_long[i, q]
                cd[k, q] = cd_lat[j, q]
            T_s[k] = T_long[i]
            T_d[k] = lat_T[j]
            cost[k] = cost_long[i] + cost_lat[j] + w_time * (T_long[i] + lat_T[j])
            k += 1
    return cs, cd, T_s, T_d, cost
