"""The road: the Frenet frame of a closed-loop, multi-lane highway.

The loop is given by waypoints of its reference line (the yellow line, d = 0): either the
project's own generated motorway loop or a Udacity-format map file. Through them runs a periodic
*quintic* spline (C⁴: a cubic one gives jerk spikes at every knot once a lane offset amplifies
its curvature jumps), re-parameterised by arc length s. Lanes lie to the right of travel: lane k
has its centre at d = (k + ½)·lane_width, d grows to the right, s wraps at the loop length.

Conventions: heading is the direction of travel in the map frame; curvature κ is signed, positive
in a left-hand curve. The right normal is n = (sin ψ, −cos ψ), so a lane at offset d is
(1 + κ·d) times as long as the reference line, and a car with ṡ along it moves at ṡ·(1 + κ·d).

The reference line is stored as one quintic polynomial per uniform interval of ``step`` metres,
so evaluation is an index and a Horner sum: vectorised and numba-compiled, because the world
and the executor query it every tick.

A map is refused, with a :class:`ConfigError` naming the file and the line (or the waypoint of an
array), unless its road is one the env can simulate faithfully: the waypoints distinct, not on
one line and without cusps (:func:`check_waypoints`); the loop and its pieces of a bounded size,
checked before anything is built (``MAX_*``); the lanes never folding in a tight curve and two
parts of the loop never closer than a lane width, lanes included (:func:`check_band`), because
the env tells cars apart by s and would miss two cars side by side at a crossing. Maps are
UTF-8 text (a byte-order mark allowed); :func:`load_road` shares built roads, keyed on the
file's resolved path and content.

A road is never modified once built, so copies share it: ``copy.deepcopy`` returns the road
itself, and pickle writes its :class:`RoadRecipe` (the checked waypoints and sizes, ~20 kB), not
its tables (~1.5 MB); unpickling finds the live road of that recipe, or rebuilds it
(:func:`road_from_recipe`).
"""

from __future__ import annotations

import hashlib
import math
import os
import warnings
import weakref
from numbers import Integral, Real
from pathlib import Path
from typing import Any, NamedTuple, Sequence

import numpy as np
from numba import njit
from scipy.interpolate import make_interp_spline
from scipy.spatial import cKDTree

from envs.config import ConfigError
from envs.sim.primitives import horner, locate, loop_wrap

DEFAULT_LENGTH = 6946.0  # m, the Udacity track's loop length


class RoadPieces(NamedTuple):
    """The reference line as compiled kernels read it: one quintic per interval of ``step`` metres.

    Row i of ``cx`` / ``cy`` holds the Taylor coefficients of x(s) / y(s) about s = i·step
    (evaluate with :func:`envs.sim.primitives.locate` and :func:`envs.sim.primitives.horner`).
    """

    cx: np.ndarray   # (n, 6) m, coefficients of x in powers of (s - i·step)
    cy: np.ndarray   # (n, 6) m, the same for y
    step: float      # m, interval length (length / n)
    length: float    # m, loop length L = n·step


# --- numba kernels: evaluation of the per-interval quintic polynomials ----------------------

@njit(cache=True, inline="always")
def loop_ds(s_to: float, s_from: float, loop_length: float) -> float:
    """:meth:`Road.ds` of two stations, for compiled callers: (s_to − s_from + L/2) mod L − L/2."""
    half_loop = 0.5 * loop_length
    return loop_wrap(s_to - s_from + half_loop, loop_length) - half_loop


@njit(cache=True)
def wrap_kernel(s: np.ndarray, loop_length: float) -> np.ndarray:
    """:func:`loop_wrap` of every s (n,)."""
    out = np.empty(s.shape[0])
    for k in range(s.shape[0]):
        out[k] = loop_wrap(s[k], loop_length)
    return out


@njit(cache=True, inline="always")
def reference_point(cx: np.ndarray, cy: np.ndarray, step: float,
                    s: float) -> tuple[float, float, float, float, float, float]:
    """The reference line at s: x, y and their first and second derivatives along s."""
    i, t = locate(s, step, cx.shape[0])
    x, dx, ddx, _ = horner(cx, i, t)
    y, dy, ddy, _ = horner(cy, i, t)
    return x, y, dx, dy, ddx, ddy


@njit(cache=True, inline="always")
def offset_point(x: float, y: float, dx: float, dy: float, d: float) -> tuple[float, float]:
    """The map point d metres to the right of the reference line's point (x, y), tangent (dx, dy)."""
    speed = math.sqrt(dx * dx + dy * dy)
    tx, ty = dx / speed, dy / speed
    return x + d * ty, y - d * tx


@njit(cache=True, inline="always")
def signed_curvature(dx: float, dy: float, ddx: float, ddy: float) -> float:
    """κ of a curve from its first and second derivatives, positive when it turns left."""
    speed = math.sqrt(dx * dx + dy * dy)
    return (dx * ddy - dy * ddx) / (speed * speed * speed)


@njit(cache=True, inline="always")
def lane_xy(cx: np.ndarray, cy: np.ndarray, step: float, s: float, d: float) -> tuple[float, float]:
    """Map point of (s, d): what :meth:`Road.to_xy` gives, for compiled callers."""
    x, y, dx, dy, _, _ = reference_point(cx, cy, step, s)
    return offset_point(x, y, dx, dy, d)


@njit(cache=True, inline="always")
def curvature_at(cx: np.ndarray, cy: np.ndarray, step: float, s: float) -> float:
    """κ of the reference line at s: what :meth:`Road.curvature` gives, for compiled callers."""
    _, _, dx, dy, ddx, ddy = reference_point(cx, cy, step, s)
    return signed_curvature(dx, dy, ddx, ddy)


@njit(cache=True)
def frame_at(cx: np.ndarray, cy: np.ndarray, step: float, s: float,
             d: float) -> tuple[float, float, float, float]:
    """:func:`frame_kernel` of one point (the scalar query, without building arrays)."""
    x, y, dx, dy, ddx, ddy = reference_point(cx, cy, step, s)
    px, py = offset_point(x, y, dx, dy, d)
    return px, py, math.atan2(dy, dx), signed_curvature(dx, dy, ddx, ddy)


@njit(cache=True)
def frame_kernel(cx: np.ndarray, cy: np.ndarray, step: float, s: np.ndarray, d: np.ndarray,
                 x_out: np.ndarray, y_out: np.ndarray, heading_out: np.ndarray,
                 kappa_out: np.ndarray) -> None:
    """Cartesian position of (s, d) and the reference line's heading and curvature at s."""
    for k in range(s.shape[0]):
        x, y, dx, dy, ddx, ddy = reference_point(cx, cy, step, s[k])
        x_out[k], y_out[k] = offset_point(x, y, dx, dy, d[k])
        heading_out[k] = math.atan2(dy, dx)
        kappa_out[k] = signed_curvature(dx, dy, ddx, ddy)


@njit(cache=True)
def project_kernel(cx: np.ndarray, cy: np.ndarray, step: float, x: np.ndarray, y: np.ndarray,
                   s_guess: np.ndarray, s_out: np.ndarray, d_out: np.ndarray) -> None:
    """Foot point of (x, y) on the reference line by Newton's method from ``s_guess``.

    Solves g(s) = (p − r(s))·r'(s) = 0; g'(s) = −|r'|² + (p − r)·r''.
    """
    n = cx.shape[0]
    length = step * n
    for k in range(x.shape[0]):
        s = s_guess[k]
        for _ in range(8):
            i, t = locate(s, step, n)
            rx, dx, ddx, _ = horner(cx, i, t)
            ry, dy, ddy, _ = horner(cy, i, t)
            ex, ey = x[k] - rx, y[k] - ry
            g = ex * dx + ey * dy
            dg = -(dx * dx + dy * dy) + ex * ddx + ey * ddy
            delta = g / dg
            # a step longer than an interval means the guess was poor: damp it
            if delta > step:
                delta = step
            elif delta < -step:
                delta = -step
            s -= delta
            if abs(delta) < 1e-10:
                break
        s = s % length
        i, t = locate(s, step, n)
        rx, dx, _, _ = horner(cx, i, t)
        ry, dy, _, _ = horner(cy, i, t)
        speed = math.sqrt(dx * dx + dy * dy)
        s_out[k] = s
        d_out[k] = ((x[k] - rx) * dy - (y[k] - ry) * dx) / speed


# --- building the reference line --------------------------------------------------------------

def _periodic_quintic(u: np.ndarray, values: np.ndarray, period: float):
    """Periodic quintic interpolating spline through ``values`` at parameters ``u`` (open loop)."""
    u_closed = np.append(u, period)
    v_closed = np.vstack([values, values[:1]])
    return make_interp_spline(u_closed, v_closed, k=5, bc_type="periodic")


def _arc_length_table(spline, period: float, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative arc length at ``samples`` + 1 uniform parameters (Gauss–Legendre per cell)."""
    u = np.linspace(0.0, period, samples + 1)
    nodes, weights = np.polynomial.legendre.leggauss(6)
    half = 0.5 * (u[1:] - u[:-1])
    mid = 0.5 * (u[1:] + u[:-1])
    uq = mid[:, None] + half[:, None] * nodes[None, :]
    speed = np.linalg.norm(spline.derivative()(uq.ravel()), axis=1).reshape(uq.shape)
    cell = half * (speed * weights[None, :]).sum(axis=1)
    return u, np.concatenate([[0.0], np.cumsum(cell)])


# --- what a map may be ---------------------------------------------------------------------------

MAX_MAP_BYTES = 16 * 1024 * 1024
"""bytes: the largest map file read (the Udacity map has 181 rows, 8 kB; 100,000 rows fit in 7 MB)."""
MAX_WAYPOINTS = 100_000
"""The most waypoints a loop may have (the arc-length table grows with them: about 3 s to build)."""
MAX_COORDINATE = 1.0e7
"""m: the largest |x| or |y| of a waypoint (UTM coordinates stay below it; beyond, a float64
position loses the sub-micrometre resolution the per-tick jerk needs)."""
MAX_LENGTH = 100_000.0
"""m: the longest loop (the road keeps a projection sample every 0.5 m and a piece every step)."""
MAX_PIECES = 1_000_000
"""The most quintic pieces of the reference line, length / step (about 4 s to build)."""
MAX_TURN = 150.0
"""deg: the largest change of direction at one waypoint; more is a cusp, the loop doubling back."""
REPEAT = 1e-6
"""m: waypoints closer than this are one point repeated."""


def _place(name: str, lines: Sequence[int] | None, k: int) -> str:
    """Where waypoint ``k`` is, for a message: ``map.txt:12`` (its line) or ``NAME: waypoint 12``."""
    return f"{name}:{lines[k]}" if lines is not None else f"{name}: waypoint {k}"


def _point(lines: Sequence[int] | None, k: int) -> str:
    """Waypoint ``k`` inside a message about its map: ``line 12`` or ``waypoint 12``."""
    return f"line {lines[k]}" if lines is not None else f"waypoint {k}"


def _check_pieces(length: float, step: float, name: str) -> None:
    """Refuse a loop too long to build, or too finely cut, before the work (a 1e8 m loop takes hours)."""
    if length > MAX_LENGTH:
        raise ConfigError(f"{name}: the loop is {length:.6g} m long; at most {MAX_LENGTH:.0f} m is allowed "
                          "(are the coordinates in metres?)")
    if length / step > MAX_PIECES:
        raise ConfigError(f"{name}: a {length:.0f} m loop cut every {step:g} m is {length / step:.3g} pieces; "
                          f"at most {MAX_PIECES} are allowed: use a longer road.reference_step "
                          f"(>= {length / MAX_PIECES:.3g} m)")


def check_waypoints(waypoints_xy: Any, step: float = 1.0, *, name: str = "custom",
                    lines: Sequence[int] | None = None) -> np.ndarray:
    """The waypoints of a loop as an (N, 2) float array, a closing repeat of the first dropped.

    Raises :class:`ConfigError` naming ``name`` and the waypoint (its file line when ``lines``
    is given) for: fewer than 4 or more than ``MAX_WAYPOINTS`` points, a coordinate that is
    not finite or beyond ``MAX_COORDINATE``, a point repeated (next to itself or anywhere
    else), all points on one line, a turn sharper than ``MAX_TURN`` at one point (a cusp), or a
    loop longer than ``MAX_LENGTH`` or of more than ``MAX_PIECES`` pieces of ``step`` metres.
    """
    try:
        pts = np.array(waypoints_xy, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as err:
        raise ConfigError(f"{name}: waypoints must be an (N, 2) array of numbers ({err})") from None
    if pts.ndim != 2 or pts.shape[1] != 2 or not 4 <= len(pts) <= MAX_WAYPOINTS:
        raise ConfigError(f"{name}: waypoints must be an (N, 2) array with 4 <= N <= {MAX_WAYPOINTS}, "
                          f"got shape {pts.shape}")
    bad = ~(np.isfinite(pts).all(axis=1) & (np.abs(pts) <= MAX_COORDINATE).all(axis=1))
    if bad.any():
        k = int(np.argmax(bad))
        raise ConfigError(f"{_place(name, lines, k)}: coordinates must be finite and within "
                          f"±{MAX_COORDINATE:.0e} m, got ({float(pts[k, 0])!r}, {float(pts[k, 1])!r})")
    if np.hypot(*(pts[-1] - pts[0])) < REPEAT:  # a closing duplicate of the first point
        pts = pts[:-1]
        lines = None if lines is None else list(lines)[:-1]
    if len(pts) < 4:
        raise ConfigError(f"{name}: a loop needs at least 4 distinct waypoints, got {len(pts)}")
    pairs = cKDTree(pts).query_pairs(REPEAT, output_type="ndarray")
    if len(pairs):
        j, k = sorted(int(i) for i in pairs[0])
        raise ConfigError(f"{_place(name, lines, k)}: repeats {_point(lines, j)} "
                          f"({float(pts[k, 0]):g}, {float(pts[k, 1]):g}); every waypoint must be a new point of the loop")
    centred = pts - pts.mean(axis=0)
    spread = np.linalg.svd(centred, compute_uv=False)
    if spread[1] <= 1e-9 * spread[0]:
        raise ConfigError(f"{name}: all {len(pts)} waypoints lie on one line; a loop must enclose an area "
                          "(an out-and-back line has a cusp at each end)")
    chord = np.roll(pts, -1, axis=0) - pts
    before = np.roll(chord, 1, axis=0)
    turn = np.degrees(np.abs(np.arctan2(before[:, 0] * chord[:, 1] - before[:, 1] * chord[:, 0],
                                        (before * chord).sum(axis=1))))
    if turn.max() > MAX_TURN:
        k = int(np.argmax(turn))
        raise ConfigError(f"{_place(name, lines, k)}: the loop turns by {turn[k]:.0f} degrees at this waypoint "
                          f"(a cusp: it doubles back); at most {MAX_TURN:.0f} degrees are allowed")
    _check_pieces(float(np.hypot(*chord.T).sum()), step, name)  # the chords: a lower bound of the length
    return pts


def _segments_cross(p1: np.ndarray, p2: np.ndarray, q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Whether segment p1p2 meets segment q1q2 (rows of (n, 2) arrays; touching counts)."""
    def side(a, b, c):
        return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])

    straddle = (side(q1, q2, p1) * side(q1, q2, p2) <= 0) & (side(p1, p2, q1) * side(p1, p2, q2) <= 0)
    boxes = ((np.minimum(p1, p2) <= np.maximum(q1, q2)) & (np.minimum(q1, q2) <= np.maximum(p1, p2))).all(axis=1)
    return straddle & boxes  # the boxes settle the collinear case


def check_band(road: "Road", waypoint_s: np.ndarray, *, lines: Sequence[int] | None = None) -> None:
    """Refuse a road whose lanes overlap themselves: two parts of the loop must stay a lane width
    apart, lanes included (else the env, which tells cars apart by s, misses cars that are metres
    apart in x-y across a crossing, and an outside judge counts them as collisions).

    The road is the band d ∈ [−c, W + c] (W: its width, c = lane_width / 2: a car's reach past an
    edge, and half of the clearance). Its Frenet map must not fold, 1 + κ·d > 0 across the band
    (every right-hand curve wider than W + c in radius, every left-hand one than c), and its two
    edges, sampled every 0.5 m of s, must neither cross themselves nor each other. An immersed
    annulus whose boundary is two disjoint simple curves is embedded (its degree is 1 between
    them and 0 elsewhere), so those three checks say that no two parts of the band overlap.
    ``waypoint_s``: the s of each waypoint, to name the one near a problem (by its file line when
    ``lines`` is given).
    """
    clear = 0.5 * road.lane_width
    s = np.arange(0.0, road.length, 0.5)
    kappa = road.curvature(s)
    wp = np.asarray(waypoint_s)

    def near(at: float) -> str:
        return f"{_point(lines, int(np.argmin(np.abs(road.ds(wp, at)))))} (s = {at:.1f} m)"

    inner, outer = -clear, road.width + clear
    fold = np.maximum(kappa * -inner, -kappa * outer)  # ≥ 1 where 1 + κ·d ≤ 0 somewhere in the band
    if fold.max() >= 1.0:
        k = int(np.argmax(fold))
        if kappa[k] < 0:
            why = (f"tighter than the road's width plus half a lane ({outer:g} m): its lanes would fold over "
                   "each other on the inside of the curve")
        else:
            why = f"tighter than half a lane ({-inner:g} m), the clearance left of the reference line"
        raise ConfigError(f"{road.name}: near {near(float(s[k]))} the road turns {'right' if kappa[k] < 0 else 'left'} with a "
                          f"radius of {1.0 / abs(kappa[k]):.3g} m, {why}")
    n = s.size
    edges = [np.column_stack(road.to_xy(s, np.full(n, d))) for d in (inner, outer)]
    starts = np.vstack(edges)
    ends = np.vstack([np.roll(e, -1, axis=0) for e in edges])
    lengths = np.hypot(*(ends - starts).T)
    pairs = cKDTree(0.5 * (starts + ends)).query_pairs(float(lengths.max()), output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    gap = np.abs(i - j)
    neighbours = (i // n == j // n) & ((gap <= 1) | (gap >= n - 1))
    i, j = i[~neighbours], j[~neighbours]
    hit = _segments_cross(starts[i], ends[i], starts[j], ends[j])
    if hit.any():
        a, b = sorted((float(s[i[hit][0] % n]), float(s[j[hit][0] % n])))
        raise ConfigError(f"{road.name}: the road overlaps itself: its lanes near {near(a)} and near {near(b)} "
                          f"come within a lane width ({2 * clear:g} m) of each other; parts of the loop must "
                          "stay that far apart, lanes included")


class RoadRecipe(NamedTuple):
    """What a :class:`Road` is built from; building it again gives the same road, bit for bit."""

    waypoints: np.ndarray  # (N, 2) m, the checked waypoints of the reference line
    lanes: int
    lane_width: float      # m
    step: float            # m, the requested piece length
    name: str

    def key(self) -> str:
        """SHA-256 of the recipe: roads of one key are the same road."""
        digest = hashlib.sha256(np.ascontiguousarray(self.waypoints, dtype=np.float64).tobytes())
        digest.update(repr((self.waypoints.shape, self.lanes, self.lane_width, self.step, self.name)).encode())
        return digest.hexdigest()


class Road:
    """A closed-loop highway in the Frenet frame (see the module docstring for conventions).

    Immutable once built: ``copy.deepcopy`` gives the road itself and pickle writes its
    :attr:`recipe` (see :func:`road_from_recipe`).
    """

    def __init__(self, waypoints_xy: np.ndarray, *, lanes: int = 3, lane_width: float = 4.0,
                 step: float = 1.0, name: str = "custom", lines: Sequence[int] | None = None) -> None:
        """``lines``: the file line of each waypoint, named in messages (a map file's loader gives
        them). Raises :class:`ConfigError` naming ``name`` (and the line or waypoint) for a map
        it refuses: see :func:`check_waypoints` and :func:`check_band`."""
        self.name = name
        if isinstance(lanes, (bool, np.bool_)) or not isinstance(lanes, Integral) or lanes < 1:
            raise ConfigError(f"{name}: lanes must be an integer >= 1, got {lanes!r}")
        if not all(isinstance(v, Real) and math.isfinite(v) and v > 0 for v in (lane_width, step)):
            raise ConfigError(f"{name}: lane_width and step must be finite numbers > 0, got {lane_width!r} and {step!r}")
        pts = check_waypoints(waypoints_xy, step, name=name, lines=lines)
        chords = np.hypot(*np.diff(np.vstack([pts, pts[:1]]), axis=0).T)
        self.lanes = int(lanes)
        self.lane_width = float(lane_width)
        self.width = self.lanes * self.lane_width

        # 1. A periodic quintic through the waypoints, by chord length u.
        u = np.concatenate([[0.0], np.cumsum(chords[:-1])])
        period = float(chords.sum())
        try:
            by_chord = _periodic_quintic(u, pts, period)
        except (ValueError, np.linalg.LinAlgError) as err:
            raise ConfigError(f"{name}: no smooth loop fits these waypoints ({err})") from None

        # 2. Its arc length s(u), and the parameters at uniform arc length.
        u_tab, s_tab = _arc_length_table(by_chord, period, samples=max(20 * len(pts), 20000))
        total = float(s_tab[-1])
        _check_pieces(total, step, name)
        n = max(int(round(total / step)), 8)
        self.step = total / n
        s_grid = np.arange(n) * self.step
        u_grid = np.interp(s_grid, s_tab, u_tab)
        deriv = by_chord.derivative()
        for _ in range(3):  # Newton polish of u(s): ds/du = |r'(u)|
            s_at = np.interp(u_grid, u_tab, s_tab) + self._arc_correction(deriv, u_tab, s_tab, u_grid)
            u_grid -= (s_at - s_grid) / np.linalg.norm(deriv(u_grid), axis=1)

        # 3. A periodic quintic through those points, by arc length, as per-interval Taylor coefficients.
        by_arc = _periodic_quintic(s_grid, by_chord(u_grid), total)
        mid = s_grid + 0.5 * self.step  # the 5th derivative is constant inside an interval
        derivs = [by_arc(s_grid, nu=k) for k in range(5)] + [by_arc(mid, nu=5)]
        factorial = [1.0, 1.0, 2.0, 6.0, 24.0, 120.0]
        coef = np.stack([derivs[k] / factorial[k] for k in range(6)], axis=-1)  # (n, 2, 6)
        self.pieces = RoadPieces(cx=np.ascontiguousarray(coef[:, 0, :]), cy=np.ascontiguousarray(coef[:, 1, :]),
                                 step=float(self.step), length=total)
        self.length = total

        # Lookup tables other layers use: curvature on the grid, and a tree for projection.
        _, _, _, self.kappa_grid = self.frame(s_grid, np.zeros(n))
        self.grid_step = self.step
        self._tree_s = np.arange(0.0, total, 0.5)
        tx, ty, _, tree_kappa = self.frame(self._tree_s, np.zeros_like(self._tree_s))
        self._tree = cKDTree(np.column_stack([tx, ty]))
        # 1/m, the largest |κ| of the reference line, sampled every 0.5 m and at the grid nodes
        self.max_curvature = float(max(np.max(np.abs(self.kappa_grid)), np.max(np.abs(tree_kappa))))
        check_band(self, np.interp(u, u_tab, s_tab), lines=None if lines is None else list(lines)[:len(pts)])
        self.recipe = RoadRecipe(pts, self.lanes, self.lane_width, float(step), name)
        self.recipe_key = self.recipe.key()
        self.pieces_digest = _pieces_digest(self.pieces)
        _LIVE_ROADS.setdefault(self.recipe_key, self)

    # --- copies share the road ------------------------------------------------------------------

    def __deepcopy__(self, memo: dict) -> "Road":
        return self

    def __copy__(self) -> "Road":
        return self

    def __reduce__(self):
        return road_from_recipe, (self.recipe, self.pieces_digest)

    @property
    def _cx(self) -> np.ndarray:
        """``pieces.cx``; kept for ``envs/planning/jmt.py`` until it reads :attr:`pieces`."""
        return self.pieces.cx

    @property
    def _cy(self) -> np.ndarray:
        """``pieces.cy`` (see :attr:`_cx`)."""
        return self.pieces.cy

    @staticmethod
    def _arc_correction(deriv, u_tab, s_tab, u):
        """Arc length from the nearest table node below u to u (Simpson on |r'|)."""
        j = np.clip(np.searchsorted(u_tab, u, side="right") - 1, 0, len(u_tab) - 2)
        u0 = u_tab[j]
        du = u - u0
        f0 = np.linalg.norm(deriv(u0), axis=1)
        f1 = np.linalg.norm(deriv(u0 + 0.5 * du), axis=1)
        f2 = np.linalg.norm(deriv(u), axis=1)
        return s_tab[j] + du / 6.0 * (f0 + 4.0 * f1 + f2) - np.interp(u, u_tab, s_tab)

    # --- constructors -------------------------------------------------------------------------

    @classmethod
    def default(cls, *, lanes: int = 3, lane_width: float = 4.0, step: float = 1.0) -> "Road":
        """The project's own motorway loop (6946 m)."""
        return cls(default_waypoints(), lanes=lanes, lane_width=lane_width, step=step, name="default")

    @classmethod
    def from_udacity_file(cls, path: str | os.PathLike, *, lanes: int = 3, lane_width: float = 4.0,
                          step: float = 1.0) -> "Road":
        """Load a Udacity-format map: rows ``x y s dx dy`` (see :func:`read_udacity_map`)."""
        path, data = _map_bytes(path)
        return cls._from_map_bytes(path, data, lanes=lanes, lane_width=lane_width, step=step)

    @classmethod
    def _from_map_bytes(cls, path: Path, data: bytes, **size: Any) -> "Road":
        xy, _, _, lines = _parse_udacity(path, _map_text(path, data))
        return cls(xy, **size, name=str(path), lines=lines)

    @classmethod
    def from_config(cls, config: dict) -> "Road":
        """The road of an env config: ``map`` and the ``road`` block."""
        road_cfg = config["road"]
        kwargs = dict(lanes=road_cfg["lanes"], lane_width=road_cfg["lane_width"],
                      step=road_cfg["reference_step"])
        if config["map"] == "default":
            return cls.default(**kwargs)
        return cls.from_udacity_file(config["map"], **kwargs)

    # --- queries (vectorised; scalars in, arrays out) ------------------------------------------

    def frame(self, s, d) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, heading of the reference line, curvature of the reference line) at (s, d)."""
        cx, cy, step = self.pieces.cx, self.pieces.cy, self.step
        if isinstance(s, np.ndarray) and s.ndim == 1 and s.dtype == np.float64:
            if isinstance(d, (float, int)):  # the hot paths: curvature along s, one offset
                d = np.full(s.size, float(d))
            if isinstance(d, np.ndarray) and d.shape == s.shape and d.dtype == np.float64:
                out = [np.empty(s.size) for _ in range(4)]
                frame_kernel(cx, cy, step, np.ascontiguousarray(s), np.ascontiguousarray(d), *out)
                return tuple(out)
        if isinstance(s, (float, int)) and isinstance(d, (float, int)):
            return frame_at(cx, cy, step, float(s), float(d))
        s_arr, d_arr = np.broadcast_arrays(np.asarray(s, dtype=np.float64),
                                           np.asarray(d, dtype=np.float64))
        shape = s_arr.shape
        s_flat = np.ascontiguousarray(s_arr.ravel())
        d_flat = np.ascontiguousarray(d_arr.ravel())
        out = [np.empty(s_flat.size) for _ in range(4)]
        frame_kernel(cx, cy, step, s_flat, d_flat, *out)
        return tuple(o.reshape(shape) for o in out)

    def to_xy(self, s, d) -> tuple[np.ndarray, np.ndarray]:
        """Map coordinates of Frenet points."""
        x, y, _, _ = self.frame(s, d)
        return x, y

    def heading(self, s) -> np.ndarray:
        """Direction of travel of the reference line at s [rad]."""
        return self.frame(s, 0.0)[2]

    def curvature(self, s) -> np.ndarray:
        """Signed curvature of the reference line at s [1/m], positive in left-hand curves."""
        return self.frame(s, 0.0)[3]

    def to_frenet(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Frenet coordinates (s, d) of map points: nearest sample, then Newton's method."""
        x_arr, y_arr = np.broadcast_arrays(np.asarray(x, dtype=np.float64),
                                           np.asarray(y, dtype=np.float64))
        shape = x_arr.shape
        xf = np.ascontiguousarray(x_arr.ravel())
        yf = np.ascontiguousarray(y_arr.ravel())
        _, nearest = self._tree.query(np.column_stack([xf, yf]))
        s_out, d_out = np.empty(xf.size), np.empty(xf.size)
        project_kernel(self.pieces.cx, self.pieces.cy, self.step, xf, yf, self._tree_s[nearest], s_out, d_out)
        return s_out.reshape(shape), d_out.reshape(shape)

    def wrap(self, s):
        """s folded onto [0, length)."""
        if isinstance(s, np.ndarray) and s.ndim == 1 and s.dtype == np.float64:
            return wrap_kernel(s, self.length)  # the same bits, a few times faster
        return np.mod(s, self.length)

    def ds(self, s_to, s_from):
        """Signed shortest distance along the loop from s_from to s_to, in (−L/2, L/2]."""
        return np.mod(np.asarray(s_to) - np.asarray(s_from) + 0.5 * self.length, self.length) - 0.5 * self.length

    def lane_center(self, lane) -> np.ndarray:
        """d of the centre of lane ``lane`` (0 next to the yellow line)."""
        return (np.asarray(lane, dtype=np.float64) + 0.5) * self.lane_width

    def lane_of(self, d) -> np.ndarray:
        """Index of the lane that contains offset d (clipped to the road's lanes)."""
        if isinstance(d, float):
            return min(max(int(d // self.lane_width), 0), self.lanes - 1)
        return np.clip(np.floor(np.asarray(d) / self.lane_width), 0, self.lanes - 1).astype(np.int64)

    def lane_length(self, lane: int, samples_per_m: float = 4.0) -> float:
        """Length of a lane's centre line: ∫ |d/ds (r + d·n)| ds."""
        n = int(self.length * samples_per_m)
        s = (np.arange(n) + 0.5) * self.length / n
        return float(np.sum(1.0 + self.curvature(s) * self.lane_center(lane)) * self.length / n)


# --- the generated default loop -------------------------------------------------------------

# Curves of the default loop: (straight before it [m], radius [m] (negative: right-hand),
# heading change [deg], length of each curvature ramp [m]). Radii as on motorways (500-1500 m)
# with some tight interchange-like curves (150-250 m: 3+ m/s² in the outer lane at 50 mph).
# The headings add up to one counter-clockwise turn, like the Udacity track.
_DEFAULT_CURVES: tuple[tuple[float, float, float, float], ...] = (
    (260.0, 900.0, 40.0, 100.0),
    (220.0, 170.0, 75.0, 80.0),
    (180.0, -700.0, -25.0, 100.0),
    (240.0, 1200.0, 50.0, 120.0),
    (150.0, 130.0, 80.0, 80.0),
    (200.0, 500.0, 60.0, 100.0),
    (160.0, -400.0, -30.0, 80.0),
    (260.0, 240.0, 70.0, 80.0),
    (300.0, 600.0, 40.0, 100.0),
)


def _curvature_profile(curves, straights, ds: float) -> tuple[np.ndarray, np.ndarray]:
    """Curvature samples about ``ds`` apart: straights, cosine ramps, arcs, cosine ramps.

    Returns (curvature, step) per sample; each piece gets its own step so that its length is
    exact (rounding a piece to whole samples would leave the loop open by centimetres).
    """
    kappas, steps = [], []

    def piece(length: float, shape) -> None:
        n = max(int(round(length / ds)), 1)
        x = (np.arange(n) + 0.5) / n
        kappas.append(shape(x))
        steps.append(np.full(n, length / n))

    for (_, radius, turn_deg, ramp), straight in zip(curves, straights, strict=True):
        kappa = 1.0 / radius
        arc = abs(radius) * math.radians(abs(turn_deg)) - ramp  # the two half-strength ramps turn ramp/R
        if arc < 0:
            raise ValueError("curve too short for its ramps")
        piece(straight, np.zeros_like)
        piece(ramp, lambda x, kappa=kappa: kappa * 0.5 * (1.0 - np.cos(math.pi * x)))
        piece(arc, lambda x, kappa=kappa: np.full_like(x, kappa))
        piece(ramp, lambda x, kappa=kappa: kappa * 0.5 * (1.0 + np.cos(math.pi * x)))
    return np.concatenate(kappas), np.concatenate(steps)


def _integrate(kappa: np.ndarray, step: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Arc length and position by integrating curvature samples (midpoint rule, from the origin)."""
    heading = np.concatenate([[0.0], np.cumsum(kappa * step)])
    mid = 0.5 * (heading[1:] + heading[:-1])
    x = np.concatenate([[0.0], np.cumsum(np.cos(mid) * step)])
    y = np.concatenate([[0.0], np.cumsum(np.sin(mid) * step)])
    return np.concatenate([[0.0], np.cumsum(step)]), x, y


def default_waypoints(length: float = DEFAULT_LENGTH, spacing: float = 5.0) -> np.ndarray:
    """Waypoints of the default loop, ``spacing`` metres apart, closing on themselves.

    Two straights are lengthened so that the loop closes exactly (their contribution to the end
    point is linear in their lengths), then the whole loop is scaled to ``length``.
    """
    ds = 0.05
    straights = np.array([c[0] for c in _DEFAULT_CURVES])
    s_fine, x, y = _integrate(*_curvature_profile(_DEFAULT_CURVES, straights, ds))
    # heading at the start of each straight: the turns of the curves before it
    straight_heading = np.cumsum([0.0] + [math.radians(c[2]) for c in _DEFAULT_CURVES[:-1]])
    gap = -np.array([x[-1], y[-1]])
    best = None
    for a in range(len(straights)):  # the pair of straights that closes the loop adding least road
        for b in range(a + 1, len(straights)):
            basis = np.array([[math.cos(straight_heading[a]), math.cos(straight_heading[b])],
                              [math.sin(straight_heading[a]), math.sin(straight_heading[b])]])
            if abs(np.linalg.det(basis)) < 0.3:
                continue
            extra = np.linalg.solve(basis, gap)
            if np.all(extra >= 0) and (best is None or extra.sum() < best[2].sum()):
                best = (a, b, extra)
    if best is None:
        raise RuntimeError("default loop design cannot be closed by lengthening two straights")
    straights[best[0]] += best[2][0]
    straights[best[1]] += best[2][1]
    s_fine, x, y = _integrate(*_curvature_profile(_DEFAULT_CURVES, straights, ds))
    total = s_fine[-1]
    scale = length / total
    # a whole number of equal chords, so no short closing segment puts a wiggle in the spline
    n = int(round(total / spacing * scale))
    s_way = np.arange(n) * total / n
    return np.column_stack([np.interp(s_way, s_fine, x), np.interp(s_way, s_fine, y)]) * scale


# --- the Udacity map format -----------------------------------------------------------------

def _map_bytes(path: str | os.PathLike) -> tuple[Path, bytes]:
    """The bytes of a map file; ConfigError naming it when it is missing, a folder, unreadable or too large."""
    try:
        path = Path(os.fspath(path))
    except TypeError:
        raise ConfigError(f"map: must be a file path (str or pathlib.Path), got {path!r}") from None
    if not path.exists():
        raise ConfigError(f"map file {str(path)!r} does not exist")
    if not path.is_file():
        raise ConfigError(f"map file {str(path)!r} is not a file (a folder?)")
    try:
        size = path.stat().st_size
        if size > MAX_MAP_BYTES:
            raise ConfigError(f"map file {str(path)!r} is {size / 2**20:.1f} MiB; at most "
                              f"{MAX_MAP_BYTES // 2**20} MiB ({MAX_WAYPOINTS} waypoints) are read")
        return path, path.read_bytes()
    except OSError as err:
        raise ConfigError(f"map file {str(path)!r} cannot be read ({err.strerror or err})") from None


def _map_text(path: Path, data: bytes) -> str:
    """The map's text (UTF-8, a byte-order mark allowed); ConfigError naming the file and line otherwise."""
    if b"\0" in data:
        line = data[:data.index(b"\0")].count(b"\n") + 1
        raise ConfigError(f"{path}:{line}: a binary file (a NUL byte), not a text map of rows 'x y s dx dy'")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = data[:err.start].count(b"\n") + 1
        raise ConfigError(f"{path}:{line}: not UTF-8 text (byte 0x{data[err.start]:02x} at offset {err.start}); "
                          "a map is a text file of rows 'x y s dx dy'") from None


def _parse_udacity(path: Path, text: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[int]]:
    """The rows of a Udacity-format map: (xy, s, normal, the line of each row); see :func:`read_udacity_map`."""
    rows: list[list[float]] = []
    lines: list[int] = []
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 5:
            raise ConfigError(f"{path}:{number}: expected 5 columns 'x y s dx dy', got {len(fields)}")
        try:
            values = [float(f) for f in fields]
        except ValueError:
            raise ConfigError(f"{path}:{number}: non-numeric field in {line.strip()[:80]!r}") from None
        if not all(math.isfinite(v) for v in values):
            raise ConfigError(f"{path}:{number}: non-finite field in {line.strip()!r}")
        if max(abs(values[0]), abs(values[1])) > MAX_COORDINATE:
            raise ConfigError(f"{path}:{number}: x and y must be within ±{MAX_COORDINATE:.0e} m, got "
                              f"({values[0]!r}, {values[1]!r})")
        if rows and values[2] <= rows[-1][2]:
            raise ConfigError(f"{path}:{number}: s must increase, {values[2]} follows {rows[-1][2]}")
        if abs(math.hypot(values[3], values[4]) - 1.0) > 0.05:
            raise ConfigError(f"{path}:{number}: (dx, dy) must be a unit normal, got length "
                              f"{math.hypot(values[3], values[4]):.3f}")
        if len(rows) == MAX_WAYPOINTS:
            raise ConfigError(f"{path}:{number}: more than {MAX_WAYPOINTS} waypoints")
        rows.append(values)
        lines.append(number)
    if len(rows) < 4:
        raise ConfigError(f"{path}: a map needs at least 4 waypoints, found {len(rows)}")
    data = np.array(rows)
    xy, s, normal = data[:, :2], data[:, 2], data[:, 3:5]
    tangent = np.roll(xy, -1, axis=0) - np.roll(xy, 1, axis=0)
    # right of travel: tangent × normal < 0 (z component)
    cross = tangent[:, 0] * normal[:, 1] - tangent[:, 1] * normal[:, 0]
    if np.mean(cross < 0) < 0.5:
        raise ConfigError(f"{path}: the normals (dx, dy) point to the left of travel; the Udacity "
                          "format wants them to the right (d grows to the right)")
    return xy, s, normal, lines


def read_udacity_map(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a Udacity ``highway_map.csv``-style file: rows ``x y s dx dy``, space separated.

    ``path``: a ``str`` or ``pathlib.Path``; the text is UTF-8 (a byte-order mark is allowed).
    Returns (xy (N, 2), s (N,), normal (N, 2)). Raises ``ConfigError`` naming the file (and the
    line, where there is one) for a file that is missing, a folder, unreadable, larger than
    ``MAX_MAP_BYTES``, binary or not UTF-8; a wrong column count, a non-numeric or non-finite
    field, a coordinate beyond ``MAX_COORDINATE``, fewer than 4 or more than ``MAX_WAYPOINTS``
    points, non-increasing s, a normal that is not a unit vector, or normals that point left of
    travel. The loop's geometry is checked when a :class:`Road` is built from it.
    """
    path, data = _map_bytes(path)
    xy, s, normal, _ = _parse_udacity(path, _map_text(path, data))
    return xy, s, normal


ROAD_CACHE_SIZE = 8
"""Roads :func:`load_road` keeps (a few MB each for a 7 km loop)."""
_ROADS: dict[tuple, "Road"] = {}
_LIVE_ROADS: "weakref.WeakValueDictionary[str, Road]" = weakref.WeakValueDictionary()
"""Every road still in use, by :meth:`RoadRecipe.key`: what unpickling looks up first."""


def _remember(key: tuple, road: Road) -> None:
    """Keep ``road`` in the cache as the most recently used, dropping the oldest beyond its size."""
    _ROADS.pop(key, None)
    _ROADS[key] = road
    while len(_ROADS) > ROAD_CACHE_SIZE:
        _ROADS.pop(next(iter(_ROADS)))


def _pieces_digest(pieces: RoadPieces) -> str:
    return hashlib.sha256(pieces.cx.tobytes() + pieces.cy.tobytes()).hexdigest()


def road_from_recipe(recipe: RoadRecipe, pieces_digest: str | None = None) -> Road:
    """The road of ``recipe``: the live one if there is one (so unpickled envs share their road
    with each other and with the envs of this process), else built (about a second) and cached.

    ``pieces_digest`` (what pickle writes next to the recipe) is the SHA-256 of the original's
    quintic pieces; a road built here that differs (another numpy or scipy gives other
    roundings) draws a ``RuntimeWarning``, because a copy on it no longer runs bit for bit like
    the original.
    """
    key = recipe.key()
    road = _LIVE_ROADS.get(key)
    if road is None:
        road = Road(recipe.waypoints, lanes=recipe.lanes, lane_width=recipe.lane_width, step=recipe.step,
                    name=recipe.name)
        _remember(("recipe", key), road)
    if pieces_digest is not None and road.pieces_digest != pieces_digest:
        warnings.warn(f"{recipe.name}: the road rebuilt from its recipe differs in its last bits from the one "
                      "that was pickled (other numpy/scipy versions?); the copy will not run bit for bit like "
                      "the original", RuntimeWarning, stacklevel=2)
    return road


def load_road(map_name: str | os.PathLike, lanes: int = 3, lane_width: float = 4.0, step: float = 1.0) -> Road:
    """The road of ``map_name`` (``"default"`` or a Udacity-format file), shared between envs.

    A road costs about a second to build and is never modified, so the last ``ROAD_CACHE_SIZE``
    are kept, keyed on the file's resolved path *and* the SHA-256 of its bytes (read on every
    call): a rewritten file, or the same relative path after a ``chdir``, builds a new road.
    """
    size = {"lanes": lanes, "lane_width": lane_width, "step": step}
    if isinstance(map_name, str) and map_name == "default":
        path, data, key = None, b"", ("default", "")
    else:
        path, data = _map_bytes(map_name)
        key = (str(path.resolve()), hashlib.sha256(data).hexdigest())
    key += (int(lanes), float(lane_width), float(step))
    road = _ROADS.get(key)
    if road is None:
        road = Road.default(**size) if path is None else Road._from_map_bytes(path, data, **size)
    _remember(key, road)
    return road


def write_udacity_map(road: Road, path: str | Path, spacing: float = 38.4) -> None:
    """Write the road's reference line as a Udacity-format map (as the simulator ships, ~181 rows)."""
    n = max(int(round(road.length / spacing)), 4)
    s = np.arange(n) * road.length / n
    x, y, heading, _ = road.frame(s, np.zeros(n))
    normal = np.column_stack([np.sin(heading), -np.cos(heading)])
    rows = np.column_stack([x, y, s, normal])
    Path(path).write_text("\n".join(" ".join(f"{v:.6f}" for v in row) for row in rows) + "\n", encoding="utf-8")


__all__: Sequence[str] = ("Road", "RoadPieces", "RoadRecipe", "road_from_recipe", "default_waypoints", "read_udacity_map", "write_udacity_map",
                          "load_road", "check_waypoints", "check_band", "DEFAULT_LENGTH", "MAX_MAP_BYTES",
                          "MAX_WAYPOINTS", "MAX_COORDINATE", "MAX_LENGTH", "MAX_PIECES", "MAX_TURN")
