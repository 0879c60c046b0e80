"""The project's own generated motorway loop: curves as on motorways, closing on itself."""

from __future__ import annotations

import math

import numpy as np

DEFAULT_LENGTH = 6946.0  # m, the Udacity track's loop length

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


__all__ = ["DEFAULT_LENGTH", "default_waypoints"]
