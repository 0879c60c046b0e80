"""Shared numeric primitives: one home for each piece of maths that several layers use.

* Polynomials of degree five in Horner form, with the end state *held* past their duration T
  (constant velocity, zero acceleration): the road's pieces, the JMT candidates, the safety
  filter's prediction of the ego.
* The oriented-rectangle overlap test that defines a collision (separating axes).
* The Intelligent Driver Model's acceleration (also given the driver's 2 √(a b), for kernels that keep it).
* Time to collision and inter-vehicular time of a rear car behind a front car.
* :class:`Specialised`: calling a kernel that takes named groups of arrays without paying numba's
  per-call type resolution for them.

All compiled with numba, each once, as a function of its own: the kernels call them and LLVM
inlines them into the hot loops (numba's own IR-level inlining, ``inline="always"``, gave the
same bits at many times the compile time). The arithmetic is written once so that every
user computes the same bits.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numba
import numpy as np
from numba import njit

KERNEL_ONLY = {"no_cpython_wrapper": True}
"""numba options of a function that only other compiled functions call: no CPython wrapper is
compiled for it (boxing its arrays and named groups of arrays costs a cold start up to ~0.2 s a
function). It cannot be called from Python, which would crash the interpreter, so its
docstring's kernels are its only callers: ``tests/test_kernel_layout.py`` checks that nothing
outside compiled code refers to one."""


# --- piecewise polynomials -------------------------------------------------------------------


@njit(cache=True)
def loop_wrap(s: float, loop_length: float) -> float:
    """s folded onto [0, L), bit for bit as numpy's (Python's) modulo folds it, but without its
    division for s within a loop of [0, L) either way: there the modulo is the exact s, s − L
    (Sterbenz: exact) or the rounded s + L that the modulo itself returns."""
    if 0.0 < s < loop_length:
        return s
    if loop_length <= s < 2.0 * loop_length:
        return s - loop_length
    if -loop_length < s < 0.0:
        return s + loop_length
    return s % loop_length  # far off, zero (+0.0 for −0.0, as the modulo gives), or not finite


@njit(cache=True)
def locate(s: float, step: float, n: int) -> tuple[int, float]:
    """Index of the piece of length ``step`` holding s (wrapped onto the loop of ``n`` pieces)
    and the offset into it."""
    length = step * n
    s = loop_wrap(s, length)  # the modulo's bits, without its division for s already on the loop
    i = int(s / step)
    if i >= n:  # s just below the period can round up
        i = n - 1
    return i, s - i * step


@njit(cache=True)
def horner(c: np.ndarray, i: int, t: float) -> tuple[float, float, float, float]:
    """Value and first three derivatives of the quintic ``c[i, 0] + c[i, 1] t + ... + c[i, 5] t⁵``."""
    c0, c1, c2, c3, c4, c5 = c[i, 0], c[i, 1], c[i, 2], c[i, 3], c[i, 4], c[i, 5]
    p = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
    dp = c1 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5)))
    ddp = 2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5))
    dddp = 6.0 * c3 + t * (24.0 * c4 + t * 60.0 * c5)
    return p, dp, ddp, dddp


@njit(cache=True)
def end_state(c0: float, c1: float, c2: float, c3: float, c4: float, c5: float,
              T: float) -> tuple[float, float]:
    """Position and velocity of the polynomial at its end time T."""
    p = c0 + T * (c1 + T * (c2 + T * (c3 + T * (c4 + T * c5))))
    v = c1 + T * (2.0 * c2 + T * (3.0 * c3 + T * (4.0 * c4 + T * 5.0 * c5)))
    return p, v


@njit(cache=True)
def held_position(c0: float, c1: float, c2: float, c3: float, c4: float, c5: float,
                  T: float, p_end: float, v_end: float, t: float) -> float:
    """Position at t: the polynomial up to T, coasting at the end velocity after it
    (``p_end, v_end`` from :func:`end_state`)."""
    if t <= T:
        return c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
    return p_end + v_end * (t - T)


@njit(cache=True)
def held_rates(c0: float, c1: float, c2: float, c3: float, c4: float, c5: float, T: float,
               t: float) -> tuple[float, float]:
    """Velocity and acceleration at t, holding the end velocity (and zero acceleration) past T."""
    if t > T:
        t = T
        return c1 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5))), 0.0
    return (c1 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5))),
            2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5)))


@njit(cache=True)
def held_position_velocity(c: np.ndarray, T: float, t: float) -> tuple[float, float]:
    """Position and velocity of the coefficient row ``c`` (6,) at t, the end state held past T."""
    tt = t if t < T else T
    p = c[0] + tt * (c[1] + tt * (c[2] + tt * (c[3] + tt * (c[4] + tt * c[5]))))
    v = c[1] + tt * (2.0 * c[2] + tt * (3.0 * c[3] + tt * (4.0 * c[4] + tt * 5.0 * c[5])))
    if t > T:
        p += v * (t - T)
    return p, v


@njit(cache=True)
def copy_rows(dst: np.ndarray, at: int, src: np.ndarray) -> None:
    """``dst[at:at + len(src)] = src`` for 2-D arrays of one width, element by element: numba's
    slice assignment compiles the error message of its shape check (string formatting), seconds
    of a cold start for what a loop does."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[at + i, j] = src[i, j]


# --- oriented rectangles -----------------------------------------------------------------------


@njit(cache=True)
def footprint_extents(length: float, width: float, along_speed: float, lateral_rate: float) -> tuple[float, float]:
    """Half extents along and across the road of a car's box, yawed to its direction of motion
    (``atan2(lateral_rate, along_speed)`` from the road tangent): the box of the road-aligned
    bounding rectangle. A car moving sideways reaches a lane with its front corner before its
    centre does."""
    speed = math.sqrt(along_speed * along_speed + lateral_rate * lateral_rate)
    if speed == 0.0:
        return 0.5 * length, 0.5 * width
    cos, sin = abs(along_speed) / speed, abs(lateral_rate) / speed
    return 0.5 * (length * cos + width * sin), 0.5 * (length * sin + width * cos)


@njit(cache=True)
def boxes_overlap(x1: float, y1: float, yaw1: float, l1: float, w1: float,
                  x2: float, y2: float, yaw2: float, l2: float, w2: float, margin: float) -> bool:
    """Whether two oriented rectangles (centre, yaw, length, width), each grown by ``margin`` on
    every side, overlap: the separating-axis test on the four edge normals."""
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


# --- car following -------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def idm_accel(v: float, desired_speed: float, headway: float, min_gap: float, max_accel: float,
              comfort_decel: float, gap: float, dv: float, delta: float, max_decel: float) -> float:
    """IDM acceleration [m/s²] of a car at speed v behind a leader ``gap`` metres ahead.

    ``a = a_max [1 − (v/v0)^δ − (s*/gap)²]``, ``s* = s0 + max(0, v T + v Δv / (2 √(a_max b)))``.
    ``dv`` is the approach rate v − v_leader; ``gap = inf`` means a free road. A gap <= 0
    (overlap) asks for the full braking cap. The result is never below ``−max_decel``.
    """
    return idm_accel_scaled(v, desired_speed, headway, min_gap, max_accel, 2.0 * math.sqrt(max_accel * comfort_decel),
                            gap, dv, delta, max_decel)


@njit(cache=True, error_model="numpy")
def idm_accel_scaled(v: float, desired_speed: float, headway: float, min_gap: float, max_accel: float,
                     two_root_ab: float, gap: float, dv: float, delta: float, max_decel: float) -> float:
    """:func:`idm_accel` given ``two_root_ab`` = 2 √(a_max b) of the driver instead of b (the same
    bits): a kernel that evaluates a driver many times a tick keeps the square root."""
    if gap <= 0.0:
        return -max_decel
    interaction = v * headway + v * dv / two_root_ab
    s_star = min_gap + (interaction if interaction > 0.0 else 0.0)
    ratio = s_star / gap
    x = v / desired_speed
    if delta == 4.0:  # the usual exponent: two multiplications instead of pow
        x2 = x * x
        free = x2 * x2
    else:
        free = x ** delta
    acc = max_accel * (1.0 - free - ratio * ratio)
    return acc if acc > -max_decel else -max_decel


# --- conflict measures -----------------------------------------------------------------------------

CLOSING_EPS = 1e-6
"""m/s: below this closing speed (or rear speed) TTC (or TIV) is undefined."""


def ttc(gap: float, v_rear: float, v_front: float) -> float | None:
    """Time to collision [s] of a rear car closing on a front car ``gap`` m ahead (bumper to
    bumper; an overlap counts as 0), or None when it is not closing in."""
    closing = v_rear - v_front
    if closing <= CLOSING_EPS:
        return None
    return max(gap, 0.0) / closing


def tiv(gap: float, v_rear: float) -> float | None:
    """Inter-vehicular time [s], the rear car's time headway, or None when it stands still."""
    if v_rear <= CLOSING_EPS:
        return None
    return max(gap, 0.0) / v_rear


# --- calling kernels that take named groups ------------------------------------------------------


class Specialised:
    """A numba kernel called straight through the one compiled specialisation its callers need.

    numba's dispatcher resolves the type of every argument on every call. Arrays and numbers take
    a fast path, but a named tuple falls back to Python at ~2 µs each, so a tick kernel taking ten
    named groups of arrays would spend longer in the call than in the tick. The groups are built
    in one place each (``Traffic.__init__``, ``World.__init__``, ``World.commit``) with fixed
    dtypes, dimensions and C layout, and copies (``copy.deepcopy``, pickle) keep those, so their
    types never change: the specialisation is resolved once per process, on the first call
    (compiled, or loaded from numba's on-disk cache), and called directly from then on.

    The price is that nothing checks the types of later calls: pass only groups built by the
    module that owns them. :meth:`matches` tells whether arguments have the resolved types.
    """

    def __init__(self, kernel: Any) -> None:
        self.kernel = kernel
        self.signature: tuple | None = None
        self._call: Callable | None = None

    def __call__(self, *args: Any) -> Any:
        call = self._call
        if call is None:
            self.signature = tuple(numba.typeof(a) for a in args)
            call = self._call = self.kernel.compile(self.signature)
        return call(*args)

    def matches(self, *args: Any) -> bool:
        """Whether ``args`` have the numba types of the resolved specialisation (before the
        first call: of none)."""
        return self.signature == tuple(numba.typeof(a) for a in args)
