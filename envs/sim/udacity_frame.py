"""The Udacity simulator's own lane frame, and a reference line fitted so that our lanes read right in it.

The term-3 simulator does not judge a car's lane on a smooth curve. It measures ``d`` against
straight segments between the map's waypoints, the way the project starter's ``getFrenet`` does:

1. the waypoint nearest to the car is found;
2. if that waypoint lies behind the car (more than 90° off the car's heading), the next one is
   taken instead; the segment used runs from the waypoint before that one to it;
3. ``d`` is the distance of the car from that segment's line, positive to the right of travel,
   and ``s`` the waypoint's ``s`` plus the length of the projection on the segment.

It then flags the car "outside of lane" as soon as that ``d`` is below 0.8 m or above 11.2 m, and
when it stays inside a lane line's band (3.2-4.8 m or 7.2-8.8 m) for more than 150 ticks (3 s).
:class:`SimulatorFrame` computes that ``s``, ``d`` for arrays of points, and
:func:`lane_verdict` applies those two rules to the ``d`` of a drive.

A smooth curve through the waypoints bulges out of that polygon between them by the sagitta of
each segment (L²/8R: up to 1.4 m on the real map's long segments), so a car on our lane centre
would read up to 1.4 m off 2 / 6 / 10 there. :func:`fit_to_polygon` moves the points the
reference line is drawn through off the waypoints, along the polygon's bisectors, so that the
smooth curve crosses the polygon instead of lying on one side of it: a few rounds centre the
simulator's d about each waypoint, then a linear programme makes the largest error of any lane
centre as small as it can be (within 0.7 m of 2 / 6 / 10 on the real map). The line stays a
quintic through those points, as smooth as before. A :class:`~envs.sim.road.Road` built from a
Udacity-format map file is built this way and keeps its :class:`SimulatorFrame` as
``road.sim_frame``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy import sparse
from scipy.interpolate import make_interp_spline
from scipy.optimize import linprog
from scipy.spatial import cKDTree

OUTSIDE_LOW = 0.8
"""m: the simulator flags a car whose d is below this ..."""
OUTSIDE_HIGH = 11.2
"""m: ... or above this."""
BANDS = ((3.2, 4.8), (7.2, 8.8))
"""m: the bands about the lane lines the simulator watches."""
BAND_TICKS = 150
"""ticks: more than this many in a row inside one band is an incident (3 s at 0.02 s)."""
LANE_CENTRES = (2.0, 6.0, 10.0)
"""m: the lane centres the simulator's rubric names."""


class SimulatorFrame:
    """The simulator's piecewise-linear Frenet frame of a map's waypoints (see the module docstring).

    :param waypoints: (N, 2) m, the map's waypoints in their order, the loop closing from the
        last back to the first.
    """

    def __init__(self, waypoints: np.ndarray) -> None:
        pts = np.asarray(waypoints, dtype=np.float64)
        self.x, self.y = pts[:, 0].copy(), pts[:, 1].copy()
        chord = np.roll(pts, -1, axis=0) - pts
        self.segment = np.hypot(chord[:, 0], chord[:, 1])  # (N,) m, from waypoint i to i + 1
        self.ux, self.uy = chord[:, 0] / self.segment, chord[:, 1] / self.segment
        self.s = np.concatenate([[0.0], np.cumsum(self.segment[:-1])])  # m, each waypoint's s
        self.length = float(self.segment.sum())
        self._tree = cKDTree(pts)

    def frenet(self, x, y, heading) -> tuple[np.ndarray, np.ndarray]:
        """(s, d) of map points as the simulator reads them; ``heading`` [rad] the car's direction
        of travel at each point (it decides whether the nearest waypoint is behind)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        shape = np.broadcast(x, y).shape
        xf, yf = np.broadcast_to(x, shape).ravel(), np.broadcast_to(y, shape).ravel()
        theta = np.broadcast_to(np.asarray(heading, dtype=np.float64), shape).ravel()
        n = len(self.x)
        _, closest = self._tree.query(np.column_stack([xf, yf]))
        to_wp = np.arctan2(self.y[closest] - yf, self.x[closest] - xf)
        angle = np.abs(theta - to_wp) % (2.0 * math.pi)
        angle = np.minimum(2.0 * math.pi - angle, angle)
        following = np.where(angle > 0.5 * math.pi, (closest + 1) % n, closest)
        prev = (following - 1) % n
        px, py = xf - self.x[prev], yf - self.y[prev]
        along = px * self.ux[prev] + py * self.uy[prev]
        d = px * self.uy[prev] - py * self.ux[prev]  # right of travel is positive
        s = np.mod(self.s[prev] + np.abs(along), self.length)  # the starter's |projection|, behind or not
        return s.reshape(shape), d.reshape(shape)

    def path_frenet(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """(s, d) of the points of a drive, each heading taken from the points before and after it."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        if len(x) < 2:
            return self.frenet(x, y, np.zeros_like(x))
        xp = np.concatenate([x[:1], x, x[-1:]])
        yp = np.concatenate([y[:1], y, y[-1:]])
        heading = np.arctan2(yp[2:] - yp[:-2], xp[2:] - xp[:-2])
        return self.frenet(x, y, heading)


class LaneVerdict(NamedTuple):
    """The simulator's lane rules over one drive (its ticks in order)."""

    outside_ticks: int       # ticks with d < 0.8 or d > 11.2
    straddles: int           # runs of more than 150 ticks inside one lane line's band
    longest_band: float      # s, the longest run inside one band
    min_d: float             # m
    max_d: float             # m

    @property
    def incidents(self) -> int:
        """What the simulator would flag "Outside of Lane!": ticks outside, and long straddles."""
        return self.outside_ticks + self.straddles


def band_runs(d: np.ndarray) -> np.ndarray:
    """Lengths (ticks) of the runs of consecutive ticks inside one band (the simulator's timer
    resets whenever d leaves the band it is in)."""
    d = np.asarray(d, dtype=np.float64)
    band = np.zeros(d.shape, dtype=np.int64)
    for k, (low, high) in enumerate(BANDS, start=1):
        band[(d > low) & (d < high)] = k
    change = np.flatnonzero(np.diff(band) != 0) + 1
    starts = np.concatenate([[0], change])
    lengths = np.diff(np.concatenate([starts, [len(d)]]))
    return lengths[band[starts] > 0] if len(d) else np.empty(0, dtype=np.int64)


def lane_verdict(d: np.ndarray, dt: float = 0.02, carried: int = 0) -> LaneVerdict:
    """The simulator's lane rules applied to the d (its own frame) of consecutive ticks.
    ``carried``: ticks the car had already spent in the band d starts in (a drive judged in parts)."""
    d = np.asarray(d, dtype=np.float64)
    if not len(d):
        return LaneVerdict(0, 0, 0.0, math.nan, math.nan)
    runs = band_runs(d)
    if carried and len(runs) and in_band(float(d[0])):
        runs = runs.copy()
        runs[0] += carried
    outside = int(np.count_nonzero((d < OUTSIDE_LOW) | (d > OUTSIDE_HIGH)))
    longest = int(runs.max()) if len(runs) else 0
    return LaneVerdict(outside, int(np.count_nonzero(runs > BAND_TICKS)), longest * dt,
                       float(d.min()), float(d.max()))


def in_band(d: float) -> bool:
    """Whether d lies inside one of the bands about the lane lines."""
    return any(low < d < high for low, high in BANDS)


# --- the reference line that reads right in the simulator's frame -------------------------------

FIT_SAMPLES = 24
"""Points sampled per waypoint (from the middle of the segment before it to the middle of the one
after) to measure the frame's d of the fitted line."""
FIT_ROUNDS = 2
"""Rounds of :func:`fit_to_polygon`: each solves the linearised problem and measures again."""
FIT_STEP = 0.1
"""m: the most a point the reference line is drawn through moves in one round of the linear
programme (a trust region: larger steps make the curvature swing between waypoints)."""
BALANCE_ROUNDS = 12
"""Rounds of the first, local balancing of :func:`fit_to_polygon`."""
FIT_NEGLIGIBLE = 1e-4
"""A waypoint's weight on the curve below this is left out of the linear programme (a quintic
spline's weights decay by about 10x per waypoint)."""


def _closed_quintic(points: np.ndarray):
    """The periodic quintic through ``points`` (a loop), by chord length; (spline, knots)."""
    chords = np.hypot(*np.diff(np.vstack([points, points[:1]]), axis=0).T)
    u = np.concatenate([[0.0], np.cumsum(chords)])
    spline = make_interp_spline(u, np.vstack([points, points[:1]]), k=5, bc_type="periodic")
    return spline, u


def _lane_errors(frame: SimulatorFrame, points: np.ndarray, centres: np.ndarray, weighed: bool = True):
    """The frame's d less the nominal one, for every lane centre of the quintic through ``points``
    (m samples per centre, stacked), and the curve's weights: (errors (c·m,), weights (m, n),
    the right normal at each sample (m, 2))."""
    spline, u = _closed_quintic(points)
    n = len(points)
    t = np.arange(n)[:, None] + (np.arange(FIT_SAMPLES) + 0.5)[None, :] / FIT_SAMPLES - 0.5
    uu = np.interp(t.ravel() % n, np.arange(n + 1), u)
    xy = spline(uu)
    tangent = spline.derivative()(uu)
    heading = np.arctan2(tangent[:, 1], tangent[:, 0])
    right = np.column_stack([np.sin(heading), -np.cos(heading)])
    errors = []
    for c in centres:
        _, d = frame.frenet(xy[:, 0] + c * right[:, 0], xy[:, 1] + c * right[:, 1], heading)
        errors.append(d - c)
    if not weighed:
        return np.concatenate(errors), None, right
    weights = make_interp_spline(u, np.vstack([np.eye(n), np.eye(n)[:1]]), k=5, bc_type="periodic")(uu)
    return np.concatenate(errors), weights, right


def fit_to_polygon(waypoints: np.ndarray, centres=LANE_CENTRES, rounds: int = FIT_ROUNDS) -> np.ndarray:
    """Points (N, 2) for the reference line of a Udacity-format map: the waypoints, each moved
    along the polygon's bisector so that every lane centre (``centres``, m) of the quintic through
    them reads as close to its nominal d in the simulator's frame as it can (see the module
    docstring).

    The curve is linear in the points it is drawn through, so moving point i by δᵢ along its
    normal moves the curve at u by δᵢ·Bᵢ(u) (Bᵢ: the spline's weights); each round solves the
    linear programme "the least t with |error + Σ δᵢ Bᵢ nᵢ·n(u)| ≤ t at every sample" (scipy's
    HiGHS) and measures again on the moved curve.
    """
    pts = np.asarray(waypoints, dtype=np.float64)
    frame = SimulatorFrame(pts)
    n = len(pts)
    seg_n = np.column_stack([frame.uy, -frame.ux])  # right of travel
    normal = seg_n + np.roll(seg_n, 1, axis=0)
    normal /= np.hypot(normal[:, 0], normal[:, 1])[:, None]
    offset = np.zeros(n)
    for _ in range(BALANCE_ROUNDS):  # first: centre the frame's d about each waypoint
        errors, _, _ = _lane_errors(frame, pts + offset[:, None] * normal, np.zeros(1), weighed=False)
        errors = errors.reshape(n, FIT_SAMPLES)
        offset -= 0.5 * (errors.max(axis=1) + errors.min(axis=1))
    cost = np.zeros(n + 1)
    cost[-1] = 1.0
    weights = None
    for _ in range(rounds):  # the knots barely move: the first round's weights serve the next
        errors, w, right = _lane_errors(frame, pts + offset[:, None] * normal, np.asarray(centres, dtype=float),
                                        weighed=weights is None)
        weights = w if weights is None else weights
        pull = weights * (right @ normal.T)
        pull[np.abs(pull) < FIT_NEGLIGIBLE] = 0.0
        pull = sparse.csr_matrix(np.vstack([pull] * len(centres)))
        ones = sparse.csr_matrix(np.ones((len(errors), 1)))
        bound = sparse.vstack([sparse.hstack([pull, -ones]), sparse.hstack([-pull, -ones])]).tocsr()
        limits = [(-FIT_STEP, FIT_STEP)] * n + [(0.0, None)]
        result = linprog(cost, A_ub=bound, b_ub=np.concatenate([-errors, errors]), bounds=limits, method="highs")
        if result.status != 0:
            break
        offset = offset + result.x[:n]
    return pts + offset[:, None] * normal


__all__ = ["BANDS", "BAND_TICKS", "LANE_CENTRES", "LaneVerdict", "OUTSIDE_HIGH", "OUTSIDE_LOW", "SimulatorFrame",
           "band_runs", "fit_to_polygon", "in_band", "lane_verdict"]
