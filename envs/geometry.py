"""Oriented car rectangles: the overlap test that defines a collision.

A collision is any overlap of two oriented rectangles (centre, yaw, length, width). The test is
the separating-axis theorem on the four edge normals; numba-compiled because the world runs it
every tick against the cars near the ego, and the safety filter against predicted traffic.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _overlap(x1: float, y1: float, yaw1: float, l1: float, w1: float,
             x2: float, y2: float, yaw2: float, l2: float, w2: float, margin: float) -> bool:
    """Whether two rectangles, each grown by ``margin`` on every side, overlap."""
    dx, dy = x2 - x1, y2 - y1
    hl1, hw1 = 0.5 * l1 + margin, 0.5 * w1 + margin
    hl2, hw2 = 0.5 * l2 + margin, 0.5 * w2 + margin
    # quick reject: farther apart than the circumscribed circles
    r = math.sqrt(hl1 * hl1 + hw1 * hw1) + math.sqrt(hl2 * hl2 + hw2 * hw2)
    if dx * dx + dy * dy > r * r:
        return False
    c1, s1 = math.cos(yaw1), math.sin(yaw1)
    c2, s2 = math.cos(yaw2), math.sin(yaw2)
    axes = ((c1, s1), (-s1, c1), (c2, s2), (-s2, c2))
    for ax, ay in axes:
        # half-extent of each box projected on the axis
        e1 = hl1 * abs(c1 * ax + s1 * ay) + hw1 * abs(-s1 * ax + c1 * ay)
        e2 = hl2 * abs(c2 * ax + s2 * ay) + hw2 * abs(-s2 * ax + c2 * ay)
        if abs(dx * ax + dy * ay) > e1 + e2:
            return False
    return True


@njit(cache=True)
def boxes_overlap(x: float, y: float, yaw: float, length: float, width: float,
                  xs: np.ndarray, ys: np.ndarray, yaws: np.ndarray, lengths: np.ndarray,
                  widths: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Overlap of one rectangle with each of many: bool array of shape (N,)."""
    out = np.zeros(xs.shape[0], dtype=np.bool_)
    for k in range(xs.shape[0]):
        out[k] = _overlap(x, y, yaw, length, width, xs[k], ys[k], yaws[k], lengths[k], widths[k], margin)
    return out


@njit(cache=True)
def any_pair_overlaps(xs: np.ndarray, ys: np.ndarray, yaws: np.ndarray, lengths: np.ndarray,
                      widths: np.ndarray, order: np.ndarray, window: int) -> int:
    """Count overlapping pairs among many rectangles, comparing each with its ``window``
    successors in ``order`` (cars sorted by s): a collision needs them to be near in s."""
    n = order.shape[0]
    count = 0
    for a in range(n):
        i = order[a]
        for b in range(1, min(window, n - 1) + 1):
            j = order[(a + b) % n]
            if _overlap(xs[i], ys[i], yaws[i], lengths[i], widths[i],
                        xs[j], ys[j], yaws[j], lengths[j], widths[j], 0.0):
                count += 1
    return count
