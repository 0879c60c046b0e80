"""The named groups the planner's compiled kernels take, and the sampling of one candidate.

:class:`CandidateSet` (K candidate polynomials s(t), d(t) and their durations),
:class:`RoadPieces` (the reference line's quintic pieces, :func:`road_pieces`), :class:`Limits`
(the per-tick hard limits), :class:`Verdicts` (what the check found) and :class:`PlanChecks`
(everything a candidate must pass); then the tick-by-tick sampling of a candidate's s and d
(:func:`sample_candidate`, :func:`sample_states`) and the map point of an (s, d) followed from
tick to tick (:func:`follow_interval`, :func:`lane_point`), which the limit check in
:mod:`envs.planning.jmt` shares, so that what was checked is exactly what is committed. Past its
duration T a polynomial holds its end state (constant velocity, zero acceleration).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from envs.sim.primitives import end_state, held_position, held_rates, horner, locate

# --- the named groups the compiled kernels take -------------------------------------------------

class CandidateSet(NamedTuple):
    """K candidate trajectories: the polynomials s(t) and d(t) and their durations.

    Each polynomial holds its end state past its duration (see the module docstring).
    """

    cs: np.ndarray   # (K, 6) coefficients of s(t) [m, m/s, m/s², ...]
    cd: np.ndarray   # (K, 6) coefficients of d(t), d to the right of the reference line
    T_s: np.ndarray  # (K,) s, duration of s(t)
    T_d: np.ndarray  # (K,) s, duration of d(t)

    def take(self, index) -> "CandidateSet":
        """The candidates at ``index`` (an index array or a slice), as a new set."""
        return CandidateSet(self.cs[index], self.cd[index], self.T_s[index], self.T_d[index])


class RoadPieces(NamedTuple):
    """The road as the compiled kernels read it: the reference line's quintic pieces and lanes."""

    cx: np.ndarray     # (n, 6) coefficients of x(s) on each piece [m]
    cy: np.ndarray     # (n, 6) coefficients of y(s)
    step: float        # m, length of every piece
    lane_width: float  # m
    lanes: int


class Limits(NamedTuple):
    """The per-tick hard limits, measured on the map points (see :func:`check_candidates`)."""

    v_max: float                   # m/s, speed
    a_max: float                   # m/s², total acceleration
    j_max: float                   # m/s³, jerk
    d_min: float                   # m, the car's centre stays inside (d_min, d_max)
    d_max: float
    half_width: float = 0.0        # m, half the car's width; 0 switches the lane-line rule off
    max_straddle_ticks: int = 1 << 30  # ticks in a row the car may be across a lane line


class Verdicts(NamedTuple):
    """What :func:`check_candidates` found, per candidate (K,)."""

    feasible: np.ndarray          # bool
    first_violation: np.ndarray   # int64, the 1-based failing tick, −1 if feasible
    max_speed: np.ndarray         # m/s over the ticks checked
    max_accel: np.ndarray         # m/s²
    max_jerk: np.ndarray          # m/s³


class PlanChecks(NamedTuple):
    """What a candidate must pass to be committed (:func:`first_legal`): the per-tick limits over
    the horizon (:func:`check_candidates`), then the simulator's smoothed ones
    (:func:`smoothed_accel_jerk`, each under its bound)."""

    n_ticks: int          # ticks checked and committed (the horizon)
    dt: float             # s, one tick
    road: RoadPieces
    limits: Limits
    accel_window: int     # ticks of the smoothed acceleration's speed average
    jerk_window: int      # ticks of the smoothed jerk's acceleration average
    accel_bound: float    # m/s², the smoothed acceleration stays under it
    jerk_bound: float     # m/s³, the smoothed jerk likewise

    def plain(self) -> tuple:
        """The group as the compiled kernels take it: plain tuples all the way down."""
        return (self.n_ticks, self.dt, tuple(self.road), tuple(self.limits), self.accel_window, self.jerk_window,
                self.accel_bound, self.jerk_bound)


def road_pieces(road) -> RoadPieces:
    """The kernels' view of a :class:`envs.sim.road.Road`.

    The one place that knows where a road keeps its per-interval quintics, so that renaming them
    is a one-line change.
    """
    return RoadPieces(road._cx, road._cy, float(road.step), float(road.lane_width), int(road.lanes))


# --- sampling a candidate (numba) ---------------------------------------------------------------

@njit(cache=True, error_model="numpy")
def follow_interval(s: float, i: int, base: float, m: int, step: float,
                     n: int) -> tuple[int, float, int, float]:
    """The road interval holding the finite arc length s, following it from the last tick.

    State: interval i begins at the unwrapped arc length base + m·step. A car moves well under
    one interval per tick, so the interval is usually the same or the next one; only a jump
    (and the first tick, with base = NaN) locates s afresh with the road's ``locate``. This
    spares a floating-point modulo per tick (the kernel is about a third faster) and agrees
    with ``locate`` to rounding (~1e-12 m). Returns (i, base, m, offset into interval i).
    """
    u = s - (base + m * step)
    if 0.0 <= u < step:
        return i, base, m, u
    if -2.0 * step <= u < 3.0 * step:
        while u >= step:
            m += 1
            i = 0 if i == n - 1 else i + 1
            u = s - (base + m * step)
        while u < 0.0:
            m -= 1
            i = n - 1 if i == 0 else i - 1
            u = s - (base + m * step)
        return i, base, m, u
    i, u = locate(s, step, n)
    return i, s - u, 0, u


@njit(cache=True, error_model="numpy")
def lane_point(cx: np.ndarray, cy: np.ndarray, i: int, u: float, d: float) -> tuple[float, float]:
    """Map point at offset u into road interval i and lateral offset d (to the right)."""
    rx, drx, _, _ = horner(cx, i, u)
    ry, dry, _, _ = horner(cy, i, u)
    # The reference line is parameterised by arc length, so |r'|² = q is 1 to ~1e-10 and one
    # Newton step from 1 gives 1/√q to ~4e-14; a road that is not falls back to the root.
    q = drx * drx + dry * dry
    if abs(q - 1.0) < 1e-7:
        inv = 1.5 - 0.5 * q
    else:
        inv = 1.0 / math.sqrt(q)
    return rx + d * (dry * inv), ry - d * (drx * inv)


@njit(cache=True)
def _held(c: np.ndarray, T: float) -> tuple[float, float, float, float, float, float, float, float, float]:
    """A coefficient row (6,) unpacked, with its duration and end position and velocity: what
    :func:`held_position` and :func:`held_rates` take, computed once per candidate."""
    p_end, v_end = end_state(c[0], c[1], c[2], c[3], c[4], c[5], T)
    return c[0], c[1], c[2], c[3], c[4], c[5], T, p_end, v_end


@njit(cache=True)
def _position(h, t: float) -> float:
    """Position at t of a row unpacked by :func:`_held` (the end state held past T)."""
    return held_position(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8], t)


@njit(cache=True)
def _rates(h, t: float) -> tuple[float, float]:
    """Velocity and acceleration at t of a row unpacked by :func:`_held`."""
    return held_rates(h[0], h[1], h[2], h[3], h[4], h[5], h[6], t)


@njit(cache=True, error_model="numpy")
def sample_candidate(cs_k: np.ndarray, cd_k: np.ndarray, T_s: float, T_d: float, n_ticks: int,
                     dt: float) -> tuple[np.ndarray, np.ndarray]:
    """s and d (n_ticks,) of one candidate at t = dt, 2·dt, …, n_ticks·dt (end state held).

    The very sampling :func:`check_candidates` checks. s is not wrapped onto the loop.
    """
    hs, hd = _held(cs_k, T_s), _held(cd_k, T_d)
    s = np.empty(n_ticks)
    d = np.empty(n_ticks)
    for tick in range(1, n_ticks + 1):
        t = tick * dt
        s[tick - 1] = _position(hs, t)
        d[tick - 1] = _position(hd, t)
    return s, d


@njit(cache=True, error_model="numpy")
def sample_states(cs_k: np.ndarray, cd_k: np.ndarray, T_s: float, T_d: float, n_ticks: int,
                  dt: float) -> np.ndarray:
    """(n_ticks, 6) rows of s, ṡ, s̈, d, ḋ, d̈ at the ticks :func:`sample_candidate` samples
    (positions by the very same code), for committing a plan and stitching the next onto it."""
    hs, hd = _held(cs_k, T_s), _held(cd_k, T_d)
    out = np.empty((n_ticks, 6))
    for tick in range(1, n_ticks + 1):
        t = tick * dt
        out[tick - 1, 0] = _position(hs, t)
        out[tick - 1, 1], out[tick - 1, 2] = _rates(hs, t)
        out[tick - 1, 3] = _position(hd, t)
        out[tick - 1, 4], out[tick - 1, 5] = _rates(hd, t)
    return out
