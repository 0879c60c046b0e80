"""The Udacity-format maps the project ships in ``configs/maps/``, and how each is made.

``configs/maps/bends.txt`` (the ``bends`` scenario's map) is :func:`write_bends_map`'s output;
``tests/test_scenarios.py`` checks that the shipped file is what the function writes today.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from envs.sim.road import Road, write_udacity_map

BENDS_MAP = "maps/bends.txt"
"""A Udacity-format map shipped for the suite (relative to ``configs/``), written by
:func:`write_bends_map`: a counter-clockwise loop of about 6.98 km with long left-hand bends and
three right-hand ones down to 160 m radius, 182 rows (the simulator's ``highway_map.csv`` has 181)."""


def bends_waypoints(points: int = 600) -> np.ndarray:
    """The bends loop: the polar curve r(θ) = 1000 m · (1 + 0.3 cos 2θ + 0.1 sin 3θ + 0.03 cos(5θ + 0.7)),
    ``points`` waypoints (N, 2) [m], counter-clockwise like the Udacity track."""
    theta = np.arange(points) * 2.0 * math.pi / points
    r = 1000.0 * (1.0 + 0.3 * np.cos(2 * theta) + 0.1 * np.sin(3 * theta) + 0.03 * np.cos(5 * theta + 0.7))
    return np.column_stack([r * np.cos(theta), r * np.sin(theta)])


def write_bends_map(path: str | Path) -> None:
    """Write the bends loop as a Udacity-format file (rows ``x y s dx dy``, 38.4 m apart)."""
    write_udacity_map(Road(bends_waypoints(), name="bends"), path)
