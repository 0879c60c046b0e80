"""The lanes of the road across it: which lane a lateral offset d is in, where a lane's centre
lies, and where the lines between lanes are.

The Udacity convention: lane 0 is next to the yellow line, lane k spans
``[k·lane_width, (k+1)·lane_width)`` of d (d grows to the right of travel), its centre is at
``(k + 0.5)·lane_width`` and the line between lanes k−1 and k at ``k·lane_width``. Each is one
compiled function, callable from Python and from the other kernels, so every layer computes
the same bits.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def lane_of(d: float, lane_width: float, lanes: int) -> int:
    """The lane holding lateral offset d [m], clipped to the road's lanes 0 … lanes − 1."""
    return min(max(int(d // lane_width), 0), lanes - 1)


@njit(cache=True, error_model="numpy")
def lanes_of(d: np.ndarray, lane_width: float, lanes: int) -> np.ndarray:
    """:func:`lane_of` of each offset of a flat array ``d`` [m]."""
    out = np.empty(d.size, dtype=np.int64)
    for i in range(d.size):
        out[i] = lane_of(d[i], lane_width, lanes)
    return out


@njit(cache=True, error_model="numpy")
def lane_centre(lane, lane_width: float):
    """d [m] of the centre of ``lane`` (an int, or an int array for several lanes)."""
    return (lane + 0.5) * lane_width


@njit(cache=True, error_model="numpy")
def lane_line(k: int, lane_width: float) -> float:
    """d [m] of the line between lanes k − 1 and k."""
    return k * lane_width


@njit(cache=True, error_model="numpy")
def lane_lines(lane_width: float, lanes: int) -> np.ndarray:
    """d [m] of the lines between the road's lanes, (lanes − 1,)."""
    lines = np.empty(max(lanes - 1, 0))
    for k in range(1, lanes):
        lines[k - 1] = lane_line(k, lane_width)
    return lines


@njit(cache=True, error_model="numpy")
def on_lane_line(d: float, half_width: float, lane_width: float, lanes: int) -> bool:
    """Whether a car of half width ``half_width`` [m] at offset d is across a line between lanes."""
    for k in range(1, lanes):
        if abs(d - lane_line(k, lane_width)) < half_width:
            return True
    return False
