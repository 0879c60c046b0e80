"""What a map may be: the checks a loop's waypoints and its built road pass before the env uses them.

A map is refused, with a :class:`ConfigError` naming the file and the line (or the waypoint of an
array), unless its road is one the env can simulate faithfully: the waypoints distinct, not on
one line and without cusps (:func:`check_waypoints`); the loop and its pieces of a bounded size,
checked before anything is built (``MAX_*``); the lanes never folding in a tight curve and two
parts of the loop never closer than a lane width, lanes included (:func:`check_band`).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from scipy.spatial import cKDTree

from envs.errors import ConfigError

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


def check_pieces(length: float, step: float, name: str) -> None:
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
    check_pieces(float(np.hypot(*chord.T).sum()), step, name)  # the chords: a lower bound of the length
    return pts


def _segments_cross(p1: np.ndarray, p2: np.ndarray, q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Whether segment p1p2 meets segment q1q2 (rows of (n, 2) arrays; touching counts)."""
    def side(a, b, c):
        return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])

    straddle = (side(q1, q2, p1) * side(q1, q2, p2) <= 0) & (side(p1, p2, q1) * side(p1, p2, q2) <= 0)
    boxes = ((np.minimum(p1, p2) <= np.maximum(q1, q2)) & (np.minimum(q1, q2) <= np.maximum(p1, p2))).all(axis=1)
    return straddle & boxes  # the boxes settle the collinear case


def check_band(road, waypoint_s: np.ndarray, *, lines: Sequence[int] | None = None) -> None:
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


__all__ = ["MAX_COORDINATE", "MAX_LENGTH", "MAX_MAP_BYTES", "MAX_PIECES", "MAX_TURN", "MAX_WAYPOINTS", "REPEAT",
           "check_band", "check_waypoints"]
