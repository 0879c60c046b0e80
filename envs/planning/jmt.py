"""Jerk-minimising trajectories (JMT) in the Frenet frame, and their limit check in map space.

The executor plans s(t) and d(t) separately, as polynomials that minimise ∫ jerk² dt between
a start state and a goal state (Werling et al., "Optimal trajectory generation for dynamic
street scenarios in a Frénet frame", 2010):

* ``quintic``: position, velocity and acceleration fixed at both ends (lane changes, following
  a leader to a gap). Six boundary conditions, six coefficients.
* ``quartic``: position, velocity and acceleration fixed at the start, only velocity and
  acceleration at the end (velocity keeping). The end position is free, so c5 = 0; both
  families are stored as six coefficients and share one evaluator.

Everything here is vectorised over K candidates: arrays of shape (K, 6) of coefficients
c0..c5 of p(t) = Σ c_i tⁱ, valid on 0 ≤ t ≤ T. Past T a trajectory *holds its end state*: it
coasts at its end velocity, p(t) = p(T) + ṗ(T)·(t − T), with zero acceleration and jerk.

The limits are not judged on these polynomials but on the map points the car will drive
through, every 0.02 s tick, the way the simulator judges them (curvature and the lane offset
included). :func:`check_candidates` does that for K candidates at once, numba-compiled, and
gives up on a candidate at its first violating tick, which is what makes it cheap: most bad
candidates fail within a few ticks. :func:`sample_states` (and :func:`sample_candidate`) produce the points of the
chosen candidate with the same sampling code, so what was checked is exactly what is committed.
The kernels take their arrays in named groups: :class:`CandidateSet`, :class:`RoadPieces`,
:class:`Limits`, and return :class:`Verdicts` (defined, with the sampling, in
:mod:`envs.planning.sampling`, and importable from here).
:func:`smoothed_accel_jerk` measures the simulator's smoothed acceleration and jerk on the one
chosen candidate joined to the recently driven points.

Notes for callers. Holding the end state means a goal with a non-zero end acceleration jumps
to zero acceleration at T; the checker sees (and rejects) that jump like any other. The
checker follows the road's intervals incrementally instead of calling ``locate`` every tick,
so its points agree with ``Road.to_xy`` of the sampled (s, d) to ~1e-12 m rather than bit for
bit. The compiled kernels call ``envs.sim.primitives.locate``/``horner``/``held_position``, and
numba's on-disk cache keeps their machine code inside the callers' without noticing edits to
another module: after changing those, delete ``envs/planning/__pycache__/jmt.*``.

Closed forms used below. With the start state (p0, v0, a0), the end state (p1, v1, a1) and the
duration T, the first three coefficients are c0 = p0, c1 = v0, c2 = a0/2. What is left for the
higher terms is

    Δp = p1 − (p0 + v0·T + a0·T²/2),   Δv = v1 − (v0 + a0·T),   Δa = a1 − a0,

and in the scaled unknowns x_i = c_i·Tⁱ the end conditions read

    x3 +  x4 +  x5 = Δp
    3x3 + 4x4 + 5x5 = Δv·T
    6x3 + 12x4 + 20x5 = Δa·T²

whose inverse (a constant 3×3 matrix, so no solve per candidate) gives

    x3 =  10Δp − 4Δv·T + Δa·T²/2
    x4 = −15Δp + 7Δv·T − Δa·T²
    x5 =   6Δp − 3Δv·T + Δa·T²/2.

For the quartic, with y3 = c3·T² and y4 = c4·T³: 3y3 + 4y4 = Δv and 6y3 + 12y4 = Δa·T, so
y4 = (Δa·T − 2Δv)/4 and y3 = Δv − Δa·T/3.

The jerk j(t) = 6c3 + 24c4·t + 60c5·t² squared and integrated over [0, T]:

    ∫ j² dt = 36c3²T + 144c3c4T² + (192c4² + 240c3c5)T³ + 720c4c5T⁴ + 720c5²T⁵.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from numba import njit

from envs.planning.sampling import (
    CandidateSet,
    Limits,
    PlanChecks,
    RoadPieces,
    Verdicts,
    follow_interval,
    lane_point,
    road_pieces,
    sample_candidate,
    sample_states,
)
from envs.sim.lanes import on_lane_line
from envs.sim.primitives import KERNEL_ONLY, copy_rows, end_state, held_position
from envs.sim.road import lane_xy

# --- the polynomials (numpy, vectorised over candidates) --------------------------------------

def _states(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must be a (K, 3) array of [position, velocity, acceleration], "
                         f"got shape {a.shape}")
    return a


def _per_candidate(x, k: int, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (k,):
        raise ValueError(f"{name} must have shape ({k},), got {a.shape}")
    return a


def _durations(T, k: int) -> np.ndarray:
    T = _per_candidate(T, k, "T")
    if not np.all(T > 0.0) or not np.all(np.isfinite(T)):
        raise ValueError("durations T must be finite and > 0")
    return T


@njit(cache=True, error_model="numpy")
def quintic_row(p0: float, v0: float, a0: float, p1: float, v1: float, a1: float, T: float,
                out: np.ndarray) -> None:
    """The quintic from (p0, v0, a0) to (p1, v1, a1) in T seconds, written into ``out`` (6,)."""
    T2 = T * T
    dp = p1 - (p0 + v0 * T + 0.5 * a0 * T2)
    dvT = (v1 - (v0 + a0 * T)) * T
    daT2 = (a1 - a0) * T2
    out[0] = p0
    out[1] = v0
    out[2] = 0.5 * a0
    out[3] = (10.0 * dp - 4.0 * dvT + 0.5 * daT2) / (T2 * T)
    out[4] = (-15.0 * dp + 7.0 * dvT - daT2) / (T2 * T2)
    out[5] = (6.0 * dp - 3.0 * dvT + 0.5 * daT2) / (T2 * T2 * T)


@njit(cache=True, error_model="numpy")
def quartic_row(p0: float, v0: float, a0: float, v1: float, a1: float, T: float, out: np.ndarray) -> None:
    """The quartic from (p0, v0, a0) to velocity v1 and acceleration a1 in T seconds (c5 = 0)."""
    dv = v1 - (v0 + a0 * T)
    daT = (a1 - a0) * T
    out[0] = p0
    out[1] = v0
    out[2] = 0.5 * a0
    out[3] = (dv - daT / 3.0) / (T * T)
    out[4] = (daT - 2.0 * dv) / (4.0 * T * T * T)
    out[5] = 0.0


@njit(cache=True, error_model="numpy")
def jerk_integral(c: np.ndarray, T: float) -> float:
    """∫₀ᵀ j(t)² dt of one polynomial (6,) in closed form (see the module docstring)."""
    c3, c4, c5 = c[3], c[4], c[5]
    return T * (36.0 * c3 * c3 + T * (144.0 * c3 * c4 + T * (192.0 * c4 * c4 + 240.0 * c3 * c5
                + T * (720.0 * c4 * c5 + T * 720.0 * c5 * c5))))


@njit(cache=True, error_model="numpy")
def _quintic_rows(start, end, T, out):
    for k in range(start.shape[0]):
        quintic_row(start[k, 0], start[k, 1], start[k, 2], end[k, 0], end[k, 1], end[k, 2], T[k], out[k])


@njit(cache=True, error_model="numpy")
def _quartic_rows(start, v1, a1, T, out):
    for k in range(start.shape[0]):
        quartic_row(start[k, 0], start[k, 1], start[k, 2], v1[k], a1[k], T[k], out[k])


def quintic(start, end, T) -> np.ndarray:
    """Coefficients (K, 6) of the quintics from ``start`` (K, 3) to ``end`` (K, 3) in T (K,) s.

    Rows of start and end are [position, velocity, acceleration].
    """
    start = _states(start, "start")
    end = _states(end, "end")
    if end.shape != start.shape:
        raise ValueError(f"start {start.shape} and end {end.shape} must have the same shape")
    T = _durations(T, start.shape[0])
    coef = np.empty((start.shape[0], 6))
    _quintic_rows(np.ascontiguousarray(start), np.ascontiguousarray(end), T, coef)
    return coef


def quartic(start, end_vel, end_acc, T) -> np.ndarray:
    """Coefficients (K, 6), c5 = 0, of the quartics from ``start`` (K, 3) to the end velocity
    and acceleration (K,) in T (K,) s: velocity keeping, the end position left free."""
    start = _states(start, "start")
    k = start.shape[0]
    v1 = _per_candidate(end_vel, k, "end_vel")
    a1 = _per_candidate(end_acc, k, "end_acc")
    T = _durations(T, k)
    coef = np.empty((k, 6))
    _quartic_rows(np.ascontiguousarray(start), v1, a1, T, coef)
    return coef


def _coefficients(coef) -> np.ndarray:
    c = np.asarray(coef, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 6:
        raise ValueError(f"coef must be a (K, 6) array, got shape {c.shape}")
    return c


def evaluate(coef, t, T) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity, acceleration and jerk, each (K, n), at times t ((n,) or (K, n)).

    Past each candidate's duration T (K,) the end state is held: constant velocity, zero
    acceleration and jerk. Pass ``np.full(K, np.inf)`` for the bare polynomials.
    """
    c = _coefficients(coef)
    k = c.shape[0]
    T = _per_candidate(T, k, "T")
    t = np.asarray(t, dtype=np.float64)
    if t.ndim == 1:
        t = np.broadcast_to(t[None, :], (k, t.shape[0]))
    elif t.ndim != 2 or t.shape[0] != k:
        raise ValueError(f"t must be (n,) or ({k}, n), got shape {t.shape}")
    tc = np.minimum(t, T[:, None])  # the polynomial's own time, frozen at T
    c0, c1, c2, c3, c4, c5 = (c[:, i:i + 1] for i in range(6))
    p = c0 + tc * (c1 + tc * (c2 + tc * (c3 + tc * (c4 + tc * c5))))
    v = c1 + tc * (2.0 * c2 + tc * (3.0 * c3 + tc * (4.0 * c4 + tc * 5.0 * c5)))
    a = 2.0 * c2 + tc * (6.0 * c3 + tc * (12.0 * c4 + tc * 20.0 * c5))
    j = 6.0 * c3 + tc * (24.0 * c4 + tc * 60.0 * c5)
    past = t > T[:, None]
    p = p + v * (t - tc)  # coasting after T (t − tc is exactly 0 before it)
    a = np.where(past, 0.0, a)
    j = np.where(past, 0.0, j)
    return p, v, a, j


def jerk_cost(coef, T) -> np.ndarray:
    """∫₀ᵀ j(t)² dt for each candidate (K,), in closed form (see the module docstring)."""
    c = _coefficients(coef)
    T = _per_candidate(T, c.shape[0], "T")
    return np.array([jerk_integral(c[k], T[k]) for k in range(c.shape[0])])


# --- the Cartesian limit check (numba) -------------------------------------------------------------

@njit(cache=True, **KERNEL_ONLY)
def _squared_bounds(limits, dt: float) -> tuple[float, float, float]:
    """The speed, acceleration and jerk limits as bounds on the squared norms of the raw first,
    second and third differences of the points, so that the tick loop needs no square root."""
    v_max, a_max, j_max = limits[0], limits[1], limits[2]
    dt2 = dt * dt
    return (v_max * dt) ** 2, (a_max * dt2) ** 2, (j_max * dt2 * dt) ** 2


@njit(cache=True, **KERNEL_ONLY)
def _history_motion(history_xy: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """The last of the three points before t = 0, its displacement and its second difference."""
    hx, hy = history_xy[2, 0], history_xy[2, 1]
    hvx, hvy = hx - history_xy[1, 0], hy - history_xy[1, 1]
    hax = hvx - (history_xy[1, 0] - history_xy[0, 0])
    hay = hvy - (history_xy[1, 1] - history_xy[0, 1])
    return hx, hy, hvx, hvy, hax, hay


@njit(cache=True, error_model="numpy", **KERNEL_ONLY)
def _first_violation(cs: np.ndarray, cd: np.ndarray, k: int, T_s: float, T_d: float, n_ticks: int,
                     dt: float, motion, road, limits, bounds,
                     straddle_ticks0: int) -> tuple[int, float, float, float]:
    """Candidate k's tick loop: (first failing tick or −1, and the largest squared first,
    second and third differences of its points over the ticks checked). ``road`` and
    ``limits`` are :class:`RoadPieces` and :class:`Limits` as plain tuples. (Rows are read as
    ``cs[k, i]``: a row view would cost a reference count per candidate.)"""
    cx, cy, step, lane_width, lanes = road
    _, _, _, d_min, d_max, half_width, max_straddle_ticks = limits
    a0, a1, a2, a3, a4, a5 = cs[k, 0], cs[k, 1], cs[k, 2], cs[k, 3], cs[k, 4], cs[k, 5]
    b0, b1, b2, b3, b4, b5 = cd[k, 0], cd[k, 1], cd[k, 2], cd[k, 3], cd[k, 4], cd[k, 5]
    s_end, vs_end = end_state(a0, a1, a2, a3, a4, a5, T_s)
    d_end, vd_end = end_state(b0, b1, b2, b3, b4, b5, T_d)
    px, py, vx, vy, ax, ay = motion
    lim_v, lim_a, lim_j = bounds
    n_pieces = cx.shape[0]
    mv = 0.0
    ma = 0.0
    mj = 0.0
    i, base, m = np.int64(0), math.nan, np.int64(0)  # no interval yet: the first tick locates it
    across = straddle_ticks0
    first = -1
    for tick in range(1, n_ticks + 1):
        t = tick * dt
        s = held_position(a0, a1, a2, a3, a4, a5, T_s, s_end, vs_end, t)
        d = held_position(b0, b1, b2, b3, b4, b5, T_d, d_end, vd_end, t)
        if not (math.isfinite(s) and math.isfinite(d)):
            first = tick
            break
        i, base, m, u = follow_interval(s, i, base, m, step, n_pieces)
        x, y = lane_point(cx, cy, i, u, d)
        # differences with the previous points (displacement, its change, the change of that)
        nvx, nvy = x - px, y - py
        nax, nay = nvx - vx, nvy - vy
        njx, njy = nax - ax, nay - ay
        v2 = nvx * nvx + nvy * nvy
        acc2 = nax * nax + nay * nay
        jerk2 = njx * njx + njy * njy
        mv = max(mv, v2)
        ma = max(ma, acc2)
        mj = max(mj, jerk2)
        # written as "not within" so that NaN fails
        if not (v2 <= lim_v and acc2 <= lim_a and jerk2 <= lim_j and d_min < d < d_max):
            first = tick
            break
        if half_width > 0.0:
            across = across + 1 if on_lane_line(d, half_width, lane_width, lanes) else 0
            if across > max_straddle_ticks:
                first = tick
                break
        px, py = x, y
        vx, vy = nvx, nvy
        ax, ay = nax, nay
    return first, mv, ma, mj


def check_candidates(candidates: CandidateSet, n_ticks: int, dt: float, history_xy: np.ndarray,
                     road: RoadPieces, limits: Limits, straddle_ticks0: int = 0) -> Verdicts:
    """Check K candidates against the per-tick limits on the map points they drive through.

    Candidate k is sampled at t = dt … n_ticks·dt exactly as :func:`sample_states` does,
    mapped to the map with the road's quintic pieces (point = r(s) + d·(t_y, −t_x), d to the
    right, as ``frame_kernel``), and appended to ``history_xy`` (3, 2), the last three committed
    points, oldest first; t = 0 is history_xy[2]. At each tick the finite differences of the
    joined points give speed |Δp|/dt, acceleration |Δ²p|/dt² and jerk |Δ³p|/dt³. A candidate
    fails at the first tick where one of them exceeds its limit, d leaves the open interval
    (d_min, d_max), or anything is not finite, and is not looked at further.

    With ``limits.half_width`` > 0 (half the car's width) a candidate also fails once the car
    has been across a lane line (|d − k·lane_width| < half_width) for more than
    ``limits.max_straddle_ticks`` ticks in a row, counting the ``straddle_ticks0`` ticks it has
    been across before t = 0.

    Returns :class:`Verdicts`; the maxima are over the ticks checked: all of them for a feasible
    candidate, up to and including the failing one otherwise (a tick that fails for a
    non-finite s or d adds nothing to them).
    """
    # numba types a plain tuple on its fast dispatch path and a named one on the slow path
    # (about 1.5 µs a group per call), so the groups cross into the kernel as plain tuples
    return Verdicts(*_check_kernel(tuple(candidates), n_ticks, dt, history_xy, tuple(road), tuple(limits),
                                   straddle_ticks0))


@njit(cache=True, error_model="numpy")
def _check_kernel(candidates, n_ticks, dt, history_xy, road, limits, straddle_ticks0):
    """:func:`check_candidates` with the groups as plain tuples (in the fields' order)."""
    cs, cd, T_s, T_d = candidates
    k_count = cs.shape[0]
    feasible = np.ones(k_count, dtype=np.bool_)
    first_violation = np.full(k_count, -1, dtype=np.int64)
    max_speed = np.zeros(k_count)
    max_accel = np.zeros(k_count)
    max_jerk = np.zeros(k_count)
    bounds = _squared_bounds(limits, dt)
    motion = _history_motion(history_xy)
    dt2 = dt * dt
    for k in range(k_count):
        first, mv, ma, mj = _first_violation(cs, cd, k, T_s[k], T_d[k], n_ticks, dt, motion, road,
                                             limits, bounds, straddle_ticks0)
        if first >= 0:
            feasible[k] = False
            first_violation[k] = first
        max_speed[k] = math.sqrt(mv) / dt
        max_accel[k] = math.sqrt(ma) / dt2
        max_jerk[k] = math.sqrt(mj) / (dt2 * dt)
    return feasible, first_violation, max_speed, max_accel, max_jerk


# --- the simulator's smoothed acceleration and jerk (numpy, for the one chosen candidate) -----

SMOOTHED_ACCEL_WINDOW = 0.2
"""s: the simulator's smoothed acceleration differentiates speeds averaged over this long."""
SMOOTHED_JERK_WINDOW = 1.0
"""s: its smoothed jerk differentiates accelerations averaged over this long."""


def smoothed_accel_jerk(xy_history_long, candidate_xy, dt: float, *, accel_window: float = SMOOTHED_ACCEL_WINDOW,
                        jerk_window: float = SMOOTHED_JERK_WINDOW) -> tuple[float, float]:
    """Largest smoothed acceleration and jerk at the candidate's ticks, joined to the history.

    ``xy_history_long`` (m, 2) are the last driven/committed map points, oldest first;
    ``candidate_xy`` (n, 2) the candidate's points at the following ticks. With the short window
    w = accel_window/dt ticks (τ = w·dt) and the long window W = jerk_window/dt ticks, at each
    tick i of the joined points P:

    * average speed over the last τ: V̄ᵢ = (path length from P_{i−w} to Pᵢ) / τ;
    * tangential acceleration: a_T,i = (V̄ᵢ − V̄_{i−w}) / τ;
    * normal acceleration v²·κ = v·ψ̇, with ψ̇ the turn of the direction of travel between
      the chords of consecutive windows: a_N,i = V̄ᵢ · ∠(P_{i−w} − P_{i−2w}, Pᵢ − P_{i−w}) / τ;
    * smoothed acceleration Aᵢ = √(a_T,i² + a_N,i²);
    * its mean over the last W ticks Āᵢ, and the smoothed jerk Jᵢ = |Āᵢ − Ā_{i−W}| / (W·dt).

    Only ticks of the candidate whose windows lie inside the joined points are measured (the
    history's own ticks are already driven and cannot be changed); a full measurement at the
    first candidate tick needs m ≥ 2·W + 2·w − 1 points of history (119 at the defaults).
    Returns 0.0 for what is not measured, and inf for non-finite points.
    """
    hist = np.asarray(xy_history_long, dtype=np.float64).reshape(-1, 2)
    cand = np.asarray(candidate_xy, dtype=np.float64).reshape(-1, 2)
    w, big_w = window_ticks(accel_window, dt), window_ticks(jerk_window, dt)
    p = np.ascontiguousarray(np.vstack([hist, cand]))
    if not np.all(np.isfinite(p)):
        return math.inf, math.inf
    return _smoothed_kernel(p, len(hist), w, big_w, dt)


def window_ticks(window: float, dt: float) -> int:
    """Ticks of an averaging window of ``window`` seconds (at least one)."""
    return max(int(round(window / dt)), 1)


@njit(cache=True, error_model="numpy")
def _smoothed_kernel(p: np.ndarray, first: int, w: int, big_w: int, dt: float) -> tuple[float, float]:
    """The formulas of :func:`smoothed_accel_jerk` on the joined points p; ticks >= first count."""
    n = p.shape[0]
    tau = w * dt
    path = np.zeros(n)  # path length from P₀ to Pᵢ
    for i in range(1, n):
        path[i] = path[i - 1] + math.hypot(p[i, 0] - p[i - 1, 0], p[i, 1] - p[i - 1, 1])
    accel = np.zeros(n)  # Aᵢ, defined from i = 2w
    for i in range(2 * w, n):
        v_now = (path[i] - path[i - w]) / tau
        v_before = (path[i - w] - path[i - 2 * w]) / tau
        bx, by = p[i - w, 0] - p[i - 2 * w, 0], p[i - w, 1] - p[i - 2 * w, 1]
        ax, ay = p[i, 0] - p[i - w, 0], p[i, 1] - p[i - w, 1]
        turn = math.atan2(bx * ay - by * ax, bx * ax + by * ay)
        accel[i] = math.hypot((v_now - v_before) / tau, v_now * turn / tau)
    worst_accel = 0.0
    for i in range(max(first, 2 * w), n):
        worst_accel = max(worst_accel, accel[i])
    csum = np.zeros(n + 1)
    for i in range(n):
        csum[i + 1] = csum[i] + accel[i]
    worst_jerk = 0.0
    start = 2 * w + 2 * big_w - 1
    for i in range(max(first, start), n):
        mean_now = (csum[i + 1] - csum[i + 1 - big_w]) / big_w       # Āᵢ over ticks i−W+1 … i
        mean_before = (csum[i + 1 - big_w] - csum[i + 1 - 2 * big_w]) / big_w
        worst_jerk = max(worst_jerk, abs(mean_now - mean_before) / (big_w * dt))
    return worst_accel, worst_jerk


# --- the first legal candidate (numba): check, sample, smoothed check, one candidate at a time ---

@njit(cache=True, error_model="numpy")
def straddle_run(run_ticks: int, kept_d: np.ndarray, lane_width: float, lanes: int, half_width: float) -> int:
    """Ticks in a row the car will have been across a lane line after driving the offsets
    ``kept_d``, having been across for ``run_ticks`` before them."""
    n = kept_d.shape[0]
    last_clear = -1
    for j in range(n):
        if not on_lane_line(kept_d[j], half_width, lane_width, lanes):
            last_clear = j
    if last_clear < 0:
        return run_ticks + n
    return n - 1 - last_clear  # the trailing run only


@njit(cache=True)
def joined_history(history_xy: np.ndarray, n_ticks: int) -> np.ndarray:
    """(m + n_ticks, 2) points: the history, then room for a candidate's points (see :func:`legal_points`)."""
    m = history_xy.shape[0]
    joined = np.empty((m + n_ticks, 2))
    copy_rows(joined, np.int64(0), history_xy)
    return joined


@njit(cache=True, error_model="numpy")
def legal_points(candidates, k: int, joined: np.ndarray, first: int, straddle_ticks0: int,
                 checks) -> tuple[bool, np.ndarray, np.ndarray]:
    """Whether candidate k of ``candidates`` (a :class:`CandidateSet` as a plain tuple) keeps
    every limit, and its points (n, 6) and map points (n, 2).

    ``joined`` is :func:`joined_history` of the ``first`` points driven and committed up to the
    start (its candidate rows are overwritten); ``checks`` a :meth:`PlanChecks.plain` group. The
    per-tick check is :func:`check_candidates`' own, the points are :func:`sample_states` and
    ``Road.to_xy`` of them, the smoothed measure :func:`smoothed_accel_jerk`'s: the same bits.
    """
    cs, cd, T_s, T_d = candidates
    n_ticks, dt, road, limits, w, big_w, accel_bound, jerk_bound = checks
    history = joined[first - 3:first]
    violation, _, _, _ = _first_violation(cs, cd, k, T_s[k], T_d[k], n_ticks, dt, _history_motion(history), road,
                                          limits, _squared_bounds(limits, dt), straddle_ticks0)
    if violation >= 0:
        return False, np.empty((0, 6)), np.empty((0, 2))
    states = sample_states(cs[k], cd[k], T_s[k], T_d[k], n_ticks, dt)
    cx, cy, step = road[0], road[1], road[2]
    xy = np.empty((n_ticks, 2))
    finite = True
    for j in range(n_ticks):
        x, y = lane_xy(cx, cy, step, states[j, 0], states[j, 3])
        xy[j, 0], xy[j, 1] = x, y
        joined[first + j, 0], joined[first + j, 1] = x, y
        finite = finite and math.isfinite(x) and math.isfinite(y)
    for j in range(first):
        finite = finite and math.isfinite(joined[j, 0]) and math.isfinite(joined[j, 1])
    if not finite:
        return False, states, xy
    accel, jerk = _smoothed_kernel(joined, first, w, big_w, dt)
    return accel < accel_bound and jerk < jerk_bound, states, xy


@njit(cache=True, error_model="numpy")
def _first_legal_kernel(candidates, order, history_xy, straddle_ticks0, checks):
    """:func:`first_legal` with the groups as plain tuples."""
    joined = joined_history(history_xy, checks[0])
    for k in order:
        ok, states, xy = legal_points(candidates, k, joined, history_xy.shape[0], straddle_ticks0, checks)
        if ok:
            return k, states, xy
    return -1, np.empty((0, 6)), np.empty((0, 2))


def first_legal(candidates: CandidateSet, order: np.ndarray, history_xy: np.ndarray, straddle_ticks0: int,
                checks: PlanChecks) -> tuple[int, np.ndarray, np.ndarray]:
    """The first candidate in ``order`` that keeps the per-tick limits (joined to the last three
    of ``history_xy`` (m, 2), the points driven and committed up to the start, oldest first,
    after ``straddle_ticks0`` ticks across a lane line) and the smoothed ones (joined to all m):
    (its index, its points (n, 6) as :func:`sample_states`, its map points (n, 2)), or
    (−1, empty, empty). Each candidate is looked at only as far as it takes to fail it."""
    return _first_legal_kernel(tuple(candidates), np.asarray(order, dtype=np.int64), history_points(history_xy),
                               int(straddle_ticks0), checks.plain())


def history_points(history_xy) -> np.ndarray:
    """``history_xy`` as the kernels take it: a C-ordered float64 (m >= 3, 2) array (ValueError if not)."""
    history = history_xy
    if not (isinstance(history, np.ndarray) and history.dtype == np.float64 and history.flags.c_contiguous):
        history = np.ascontiguousarray(history, dtype=np.float64)
    if history.ndim != 2 or history.shape[0] < 3 or history.shape[1] != 2:
        raise ValueError(f"history_xy must be an (m >= 3, 2) array of map points, got shape {history.shape}")
    return history


__all__: Sequence[str] = ("quintic", "quartic", "evaluate", "jerk_cost", "check_candidates",
                          "sample_candidate", "sample_states", "smoothed_accel_jerk", "road_pieces", "first_legal",
                          "history_points", "straddle_run", "window_ticks", "CandidateSet", "RoadPieces", "Limits",
                          "Verdicts", "PlanChecks", "SMOOTHED_ACCEL_WINDOW", "SMOOTHED_JERK_WINDOW")
