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
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple, Sequence

import numpy as np
from numba import njit
from scipy.interpolate import make_interp_spline
from scipy.spatial import cKDTree

from envs.config import ConfigError
from envs.sim.primitives import horner, locate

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

@njit(cache=True)
def frame_kernel(cx: np.ndarray, cy: np.ndarray, step: float, s: np.ndarray, d: np.ndarray,
                 x_out: np.ndarray, y_out: np.ndarray, heading_out: np.ndarray,
                 kappa_out: np.ndarray) -> None:
    """Cartesian position of (s, d) and the reference line's heading and curvature at s."""
    n = cx.shape[0]
    for k in range(s.shape[0]):
        i, t = locate(s[k], step, n)
        x, dx, ddx, _ = horner(cx, i, t)
        y, dy, ddy, _ = horner(cy, i, t)
        speed = math.sqrt(dx * dx + dy * dy)
        tx, ty = dx / speed, dy / speed
        x_out[k] = x + d[k] * ty
        y_out[k] = y - d[k] * tx
        heading_out[k] = math.atan2(dy, dx)
        kappa_out[k] = (dx * ddy - dy * ddx) / (speed * speed * speed)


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


class Road:
    """A closed-loop highway in the Frenet frame (see the module docstring for conventions)."""

    def __init__(self, waypoints_xy: np.ndarray, *, lanes: int = 3, lane_width: float = 4.0,
                 step: float = 1.0, name: str = "custom") -> None:
        pts = np.asarray(waypoints_xy, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 4:
            raise ValueError(f"waypoints must be an (N >= 4, 2) array, got shape {pts.shape}")
        if np.hypot(*(pts[-1] - pts[0])) < 1e-6:  # a closing duplicate of the first point
            pts = pts[:-1]
        chords = np.hypot(*np.diff(np.vstack([pts, pts[:1]]), axis=0).T)
        if np.any(chords < 1e-6):
            raise ValueError("waypoints contain repeated points")
        if lanes < 1 or lane_width <= 0 or step <= 0:
            raise ValueError("lanes must be >= 1, lane_width and step > 0")
        self.name = name
        self.lanes = int(lanes)
        self.lane_width = float(lane_width)
        self.width = self.lanes * self.lane_width

        # 1. A periodic quintic through the waypoints, by chord length u.
        u = np.concatenate([[0.0], np.cumsum(chords[:-1])])
        period = float(chords.sum())
        by_chord = _periodic_quintic(u, pts, period)

        # 2. Its arc length s(u), and the parameters at uniform arc length.
        u_tab, s_tab = _arc_length_table(by_chord, period, samples=max(20 * len(pts), 20000))
        total = float(s_tab[-1])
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
    def from_udacity_file(cls, path: str | Path, *, lanes: int = 3, lane_width: float = 4.0,
                          step: float = 1.0) -> "Road":
        """Load a Udacity-format map: rows ``x y s dx dy`` (see :func:`read_udacity_map`)."""
        xy, _, _ = read_udacity_map(path)
        return cls(xy, lanes=lanes, lane_width=lane_width, step=step, name=str(path))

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
        if isinstance(s, np.ndarray) and isinstance(d, np.ndarray) and s.shape == d.shape and s.ndim == 1 \
                and s.dtype == np.float64 and d.dtype == np.float64:
            out = [np.empty(s.size) for _ in range(4)]  # the common case on the hot path
            frame_kernel(self.pieces.cx, self.pieces.cy, self.step, np.ascontiguousarray(s), np.ascontiguousarray(d), *out)
            return tuple(out)
        if isinstance(s, (float, int)) and isinstance(d, (float, int)):
            out = [np.empty(1) for _ in range(4)]
            frame_kernel(self.pieces.cx, self.pieces.cy, self.step, np.array([float(s)]), np.array([float(d)]), *out)
            return tuple(float(o[0]) for o in out)
        s_arr, d_arr = np.broadcast_arrays(np.asarray(s, dtype=np.float64),
                                           np.asarray(d, dtype=np.float64))
        shape = s_arr.shape
        s_flat = np.ascontiguousarray(s_arr.ravel())
        d_flat = np.ascontiguousarray(d_arr.ravel())
        out = [np.empty(s_flat.size) for _ in range(4)]
        frame_kernel(self.pieces.cx, self.pieces.cy, self.step, s_flat, d_flat, *out)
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

    for (_, radius, turn_deg, ramp), straight in zip(curves, straights):
        kappa = 1.0 / radius
        arc = abs(radius) * math.radians(abs(turn_deg)) - ramp  # the two half-strength ramps turn ramp/R
        if arc < 0:
            raise ValueError("curve too short for its ramps")
        piece(straight, np.zeros_like)
        piece(ramp, lambda x: kappa * 0.5 * (1.0 - np.cos(math.pi * x)))
        piece(arc, lambda x: np.full_like(x, kappa))
        piece(ramp, lambda x: kappa * 0.5 * (1.0 + np.cos(math.pi * x)))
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

def read_udacity_map(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a Udacity ``highway_map.csv``-style file: rows ``x y s dx dy``, space separated.

    Returns (xy (N, 2), s (N,), normal (N, 2)). Raises ``ConfigError`` naming the file and line
    for a wrong column count, a non-numeric or non-finite field, fewer than 4 points,
    non-increasing s, a normal that is not a unit vector, or normals that point left of travel.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"map file {str(path)!r} does not exist")
    rows: list[list[float]] = []
    lines: list[int] = []
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 5:
            raise ConfigError(f"{path}:{number}: expected 5 columns 'x y s dx dy', got {len(fields)}")
        try:
            values = [float(f) for f in fields]
        except ValueError:
            raise ConfigError(f"{path}:{number}: non-numeric field in {line.strip()!r}") from None
        if not all(math.isfinite(v) for v in values):
            raise ConfigError(f"{path}:{number}: non-finite field in {line.strip()!r}")
        if rows and values[2] <= rows[-1][2]:
            raise ConfigError(f"{path}:{number}: s must increase, {values[2]} follows {rows[-1][2]}")
        if abs(math.hypot(values[3], values[4]) - 1.0) > 0.05:
            raise ConfigError(f"{path}:{number}: (dx, dy) must be a unit normal, got length "
                              f"{math.hypot(values[3], values[4]):.3f}")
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
    return xy, s, normal


def write_udacity_map(road: Road, path: str | Path, spacing: float = 38.4) -> None:
    """Write the road's reference line as a Udacity-format map (as the simulator ships, ~181 rows)."""
    n = max(int(round(road.length / spacing)), 4)
    s = np.arange(n) * road.length / n
    x, y, heading, _ = road.frame(s, np.zeros(n))
    normal = np.column_stack([np.sin(heading), -np.cos(heading)])
    rows = np.column_stack([x, y, s, normal])
    Path(path).write_text("\n".join(" ".join(f"{v:.6f}" for v in row) for row in rows) + "\n", encoding="utf-8")


__all__: Sequence[str] = ("Road", "RoadPieces", "default_waypoints", "read_udacity_map", "write_udacity_map",
                          "DEFAULT_LENGTH")
