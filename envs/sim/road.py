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

A map is refused, with a :class:`ConfigError` naming the file and the line, unless its road is
one the env can simulate faithfully (:mod:`envs.sim.road_checks`; the file format:
:mod:`envs.sim.road_maps`). :func:`load_road` shares built roads, keyed on the file's resolved
path and content.

On a Udacity-format map the simulator judges lanes in its own piecewise-linear frame; the
reference line is then drawn so that the lanes read right in that frame too, and the road keeps
the frame as :attr:`Road.sim_frame` (:mod:`envs.sim.udacity_frame`).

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

from envs.errors import ConfigError
from envs.sim.lanes import lane_centre, lane_of, lanes_of
from envs.sim.default_loop import DEFAULT_LENGTH, default_waypoints
from envs.sim.primitives import horner, locate, loop_wrap
from envs.sim.road_checks import (MAX_COORDINATE, MAX_LENGTH, MAX_MAP_BYTES, MAX_PIECES, MAX_TURN, MAX_WAYPOINTS,
                                  check_band, check_pieces, check_waypoints)
from envs.sim.road_maps import map_bytes, map_text, parse_udacity, read_udacity_map, write_udacity_map
from envs.sim.udacity_frame import SimulatorFrame, fit_to_polygon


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


class RoadRecipe(NamedTuple):
    """What a :class:`Road` is built from; building it again gives the same road, bit for bit."""

    waypoints: np.ndarray  # (N, 2) m, the checked waypoints of the reference line
    lanes: int
    lane_width: float      # m
    step: float            # m, the requested piece length
    name: str
    polygon: np.ndarray | None = None  # (N, 2) m, a Udacity-format map's own waypoints (its simulator's frame)

    def key(self) -> str:
        """SHA-256 of the recipe: roads of one key are the same road."""
        digest = hashlib.sha256(np.ascontiguousarray(self.waypoints, dtype=np.float64).tobytes())
        digest.update(repr((self.waypoints.shape, self.lanes, self.lane_width, self.step, self.name)).encode())
        if self.polygon is not None:
            digest.update(np.ascontiguousarray(self.polygon, dtype=np.float64).tobytes())
        return digest.hexdigest()


class Road:
    """A closed-loop highway in the Frenet frame (see the module docstring for conventions).

    Immutable once built: ``copy.deepcopy`` gives the road itself and pickle writes its
    :attr:`recipe` (see :func:`road_from_recipe`).
    """

    def __init__(self, waypoints_xy: np.ndarray, *, lanes: int = 3, lane_width: float = 4.0,
                 step: float = 1.0, name: str = "custom", lines: Sequence[int] | None = None,
                 polygon: np.ndarray | None = None) -> None:
        """``lines``: the file line of each waypoint, named in messages (a map file's loader gives
        them). ``polygon``: the waypoints of a Udacity-format map, whose straight segments are the
        simulator's own lane frame (kept as :attr:`sim_frame`; None for other roads). Raises
        :class:`ConfigError` naming ``name`` (and the line or waypoint) for a map it refuses: see
        :func:`check_waypoints` and :func:`check_band`."""
        self.name = name
        self.sim_frame = None if polygon is None else SimulatorFrame(polygon)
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
        check_pieces(total, step, name)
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
        self.recipe = RoadRecipe(pts, self.lanes, self.lane_width, float(step), name,
                                 None if polygon is None else np.asarray(polygon, dtype=np.float64))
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
        path, data = map_bytes(path)
        return cls._from_map_bytes(path, data, lanes=lanes, lane_width=lane_width, step=step)

    @classmethod
    def _from_map_bytes(cls, path: Path, data: bytes, **size: Any) -> "Road":
        """The road of a Udacity-format map: its reference line drawn through the waypoints as
        :func:`envs.sim.udacity_frame.fit_to_polygon` moves them, so that the lane centres read
        right in the simulator's own frame, which the road keeps (:attr:`sim_frame`)."""
        xy, _, _, lines = parse_udacity(path, map_text(path, data))
        polygon = check_waypoints(xy, float(size.get("step", 1.0)), name=str(path), lines=lines)
        lanes, width = int(size.get("lanes", 3)), float(size.get("lane_width", 4.0))
        fitted = fit_to_polygon(polygon, lane_centre(np.arange(lanes, dtype=np.float64), width))
        try:
            return cls(fitted, **size, name=str(path), lines=lines, polygon=polygon)
        except ConfigError:  # name what is wrong with the map itself, when the waypoints show it
            cls(polygon, **size, name=str(path), lines=lines)
            raise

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
        """d of the centre of lane ``lane`` (0 next to the yellow line; envs.sim.lanes)."""
        centre = lane_centre(np.asarray(lane, dtype=np.float64), self.lane_width)
        return centre if isinstance(centre, np.ndarray) else np.float64(centre)

    def lane_of(self, d) -> np.ndarray:
        """Index of the lane that contains offset d (clipped to the road's lanes; envs.sim.lanes)."""
        if np.ndim(d) == 0:
            return lane_of(float(d), self.lane_width, self.lanes)
        offsets = np.asarray(d, dtype=np.float64)
        return lanes_of(offsets.ravel(), self.lane_width, self.lanes).reshape(offsets.shape)

    def lane_length(self, lane: int, samples_per_m: float = 4.0) -> float:
        """Length of a lane's centre line: ∫ |d/ds (r + d·n)| ds."""
        n = int(self.length * samples_per_m)
        s = (np.arange(n) + 0.5) * self.length / n
        return float(np.sum(1.0 + self.curvature(s) * self.lane_center(lane)) * self.length / n)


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
                    name=recipe.name, polygon=recipe.polygon)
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
        path, data = map_bytes(map_name)
        key = (str(path.resolve()), hashlib.sha256(data).hexdigest())
    key += (int(lanes), float(lane_width), float(step))
    road = _ROADS.get(key)
    if road is None:
        road = Road.default(**size) if path is None else Road._from_map_bytes(path, data, **size)
    _remember(key, road)
    return road


__all__: Sequence[str] = ("Road", "RoadPieces", "RoadRecipe", "road_from_recipe", "default_waypoints", "read_udacity_map",
                          "write_udacity_map", "load_road", "check_waypoints", "check_band", "DEFAULT_LENGTH",
                          "MAX_MAP_BYTES", "MAX_WAYPOINTS", "MAX_COORDINATE", "MAX_LENGTH", "MAX_PIECES", "MAX_TURN")
