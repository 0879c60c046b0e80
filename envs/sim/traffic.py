"""Traffic: the other cars on the loop, driven by IDM along their lane and MOBIL across lanes.

The cars are a struct of arrays (one float64/int64/bool array per quantity, shape ``(N,)``) and
one 0.02 s tick of all of them is a single numba kernel, so a few hundred cars cost tens of
microseconds. The model:

* Longitudinal: the Intelligent Driver Model,
  ``a = a_max [1 - (v/v0)^δ - (s*/gap)^2]``, ``s* = s0 + max(0, v T + v Δv / (2 sqrt(a_max b)))``,
  with braking capped at ``idm.max_decel``. ``v`` is the car's true speed along its lane and the
  gap is measured in metres along the leader's lane (bumper to bumper), so on a curve the outer
  lane's gaps are longer than their Δs.
* Lateral: MOBIL. A car due for a decision changes to an adjacent lane when
  ``Δa_self + p (Δa_new_follower + Δa_old_follower) > threshold``, the gaps to its new leader and
  follower are positive, neither it nor its new follower must brake harder than
  ``mobil.safe_decel``, and - when the new follower is the ego - the ego, modelled as a careful
  standard IDM driver (``ego_model``), need not brake harder than ``mobil.ego_safe_decel``.
  The change is a quintic in d(t) from lane centre to lane centre (zero lateral speed and
  acceleration at both ends) over a per-car duration, stretched in time below the speed at which
  its peak lateral rate reaches ``v · tan(mobil.max_yaw_deg)``: a car that slows in mid-change
  slows its sideways motion as a steered car must, and its yaw stays bounded.
* Occupancy: a car occupies its lane, and while it changes lanes also the lane it came from; it
  is a leader / follower for cars in every lane it occupies, and it brakes for the nearer-acting
  of its leaders (the smaller IDM acceleration). The ego occupies every lane its footprint
  overlaps and is a leader / follower like any other car; the traffic never moves it.
  Decisions within a tick are sequential, so a car that starts a change is in its new lane for
  the next car's decision (two cars cannot claim one gap from both sides).

Geometry: ``s`` wraps at ``road.length``; a point at lateral offset d moving at true speed v has
``ds/dt = v / (1 + κ(s) d)``. Distances along lane k between two stations are exact integrals of
``1 + κ d_k`` from a table of the reference line's heading change θ(s) = ∫κ ds.

State: the kernel :func:`tick` reads five named groups, built once in ``Traffic.__init__`` and
public on the traffic - ``cars`` (:class:`CarState`: what changes as they drive, and their
bodies), ``drivers`` (:class:`DriverParams`), ``geometry`` (:class:`LaneGeometry`), ``model``
(:class:`ModelConstants`) and ``scratch`` (:class:`Scratch`). A tick runs in phases, each a small
inlined function: keep the drivers' 2 √(a b) and the order sorted, look up θ and κ, fill the lane
lists (or keep the last tick's, when nothing they derive from changed - most ticks), MOBIL for
the cars due, each car's leaders (found again only when the lists changed), IDM accelerations
(the gaps car by car, then the model itself in a kernel of its own over plain arrays, which the
compiler runs four cars at a time), integrate, lateral motion (which leaves the lateral rates in
the scratch). The world runs :func:`tick` inside its own compiled loop. A tick costs ~15-20 ns a
car: what is left is the divisions of the model and one pass per phase.

All randomness comes from the ``np.random.Generator`` passed in: same seed, same traffic, bit for
bit. Every number of the model lives in ``configs/traffic.yaml``.
"""

from __future__ import annotations

import copy
import math
from typing import NamedTuple

import numpy as np
from numba import njit

from envs.config import require
from envs.sim.primitives import Specialised, idm_accel, idm_accel_scaled
from envs.units import MPH


# --- the kernels' named state ---------------------------------------------------------------------
#
# The tick kernel reads five groups instead of a long positional list, each built in one place
# (Traffic.__init__). Per-vehicle arrays that the kernel also reads for the ego have N+1 entries,
# index N being the ego; the others have N.


class LaneGeometry(NamedTuple):
    """The road as the traffic sees it: lane offsets and the θ(s), κ(s) tables along the loop."""

    loop_length: float        # m, length L of the reference line; s wraps there
    lane_width: float         # m
    centre: np.ndarray        # (lanes,) m, d of each lane's centre
    total: np.ndarray         # (lanes,) m, length of each lane's centre line round the loop
    grid_step: float          # m, spacing of the node tables (the loop holds M of them exactly)
    kappa_nodes: np.ndarray   # (M+1,) 1/m, reference-line curvature at s = i·grid_step (node M = node 0)
    theta_nodes: np.ndarray   # (M+1,) rad, heading change θ(s) = ∫κ ds from s = 0 at the nodes
    closed_lane: np.ndarray   # (m,) int64, the lane of each closed stretch (a task's closures; m = 0: none) ...
    closed_start: np.ndarray  # (m,) m, ... where it starts, in [0, L) ...
    closed_length: np.ndarray  # (m,) m, ... and its length along the reference line
    ramp_lane: int            # index of the ramp lane beside the right edge (the road's lane count; -1: no
    #                           ramps); the lane after it holds the cars parked off the road
    on_s: np.ndarray          # (r,) m, where each on-ramp's acceleration lane begins ...
    on_length: np.ndarray     # (r,) m, ... its length ...
    on_speed: np.ndarray      # (r,) m/s, ... the speed at which a car enters it ...
    on_interval: np.ndarray   # (r,) s, ... and the time between two entries (inf: none)
    off_s: np.ndarray         # (q,) m, where each off-ramp leaves the road (its deceleration lane's end) ...
    off_length: np.ndarray    # (q,) m, ... the deceleration lane's length ...
    off_share: np.ndarray     # (q,) the share of the cars passing its approach point that want to leave ...
    off_approach: np.ndarray  # (q,) m, ... that point's distance before the ramp


class CarState(NamedTuple):
    """What changes as the cars drive, plus their bodies (length, width)."""

    s: np.ndarray                 # (N+1,) m, station in [0, L); [N] is the ego's, set each tick
    v: np.ndarray                 # (N+1,) m/s, true speed along the lane; [N] the ego's
    length: np.ndarray            # (N+1,) m; [N] the ego's
    d: np.ndarray                 # (N,) m, lateral offset
    a: np.ndarray                 # (N,) m/s², acceleration of the last tick
    lane: np.ndarray              # (N,) int64, the lane the car is in or heading to
    lane_from: np.ndarray         # (N,) int64, the lane it is leaving (= lane unless changing)
    changing: np.ndarray          # (N,) bool, in a lane change
    began_change: np.ndarray      # (N,) bool, began a change in the last tick
    lane_change_time: np.ndarray  # (N,) s of the nominal quintic done in the current change (its pace
    #                               falls with the speed, see _lane_change_pace)
    cooldown_left: np.ndarray     # (N,) s, until the car may change again
    next_decision: np.ndarray     # (N,) s, until the car next considers a change
    width: np.ndarray             # (N,) m
    lane_changes: np.ndarray      # (1,) int64, lane changes begun since reset
    exit_wish: np.ndarray         # (N,) int64, the off-ramp a car wants to leave by (-1: none)
    ramp_clock: np.ndarray        # (r,) s until each on-ramp lets its next car in
    ramp_seed: np.ndarray         # (1,) uint64, state of the ramps' random draws (the exit wishes)


class DriverParams(NamedTuple):
    """Each driver's IDM / MOBIL parameters, fixed at reset; [N] is the model of the ego."""

    desired_speed: np.ndarray         # (N+1,) m/s, IDM v0
    time_headway: np.ndarray          # (N+1,) s, IDM T
    min_gap: np.ndarray               # (N+1,) m, IDM s0
    max_accel: np.ndarray             # (N+1,) m/s², IDM a
    comfort_decel: np.ndarray         # (N+1,) m/s², IDM b
    politeness: np.ndarray            # (N,) MOBIL p
    lane_change_duration: np.ndarray  # (N,) s, lateral motion of a change
    lowest_lane: np.ndarray           # (N,) int64: the innermost lane the car may use (0: any; trucks keep right)
    keep_right_bias: np.ndarray       # (N,) m/s² added to the incentive of a change rightwards, taken off leftwards


class ModelConstants(NamedTuple):
    """The constants of the traffic model shared by every car (configs/traffic.yaml idm, mobil)."""

    delta: float              # IDM acceleration exponent
    max_decel: float          # m/s², physical braking cap
    threshold: float          # m/s², MOBIL incentive threshold
    safe_decel: float         # m/s², the most a new follower may be made to brake
    ego_safe_decel: float     # m/s², the same when the new follower is the ego
    decision_interval: float  # s between a car's lane-change considerations
    cooldown: float           # s after a change before the next
    min_speed: float          # m/s, slower cars start no change
    max_lateral_slope: float  # tan of the largest yaw of a change: lateral rate <= speed x this
    first_block: int          # index of the first stationary block of a closure (N: none); blocks never move
    closure_bias: float       # m/s², MOBIL's mandatory incentive to leave a lane closed within ...
    closure_lookahead: float  # m ahead


class Scratch(NamedTuple):
    """Work space of the kernel, all of it derived from the state (zeros until the first tick, so
    that two copies compare equal). Some of it is kept between ticks while what it derives from
    is unchanged: ``order`` stays sorted by s (a warm start for the insertion sort), ``lists`` /
    ``counts`` stay while the order and every lane set stay (``lane_sets``, ``lists_key``),
    ``leader`` / ``leader_from`` while the lists do, and ``two_root_ab`` while the drivers'
    a_max, b do (``root_of``). The rest is rewritten every tick before it is read."""

    order: np.ndarray   # (N,) int64, car indices by increasing s
    lists: np.ndarray   # (lanes, N+1) int64, s-sorted occupants of each lane
    counts: np.ndarray  # (lanes,) int64, occupants of each lane
    theta: np.ndarray   # (N+1,) rad, θ(s) of every vehicle this tick
    kappa: np.ndarray   # (N,) 1/m, κ(s) of every car this tick
    d_dot: np.ndarray   # (N,) m/s, lateral rates after the tick (the lateral phase writes them; see lateral_rates)
    lane_sets: np.ndarray    # (N,) int64, bit k set for each lane k a car occupied at the last fill of the lists ...
    lists_key: np.ndarray    # (3,) int64, ... and [filled yet (1), the ego's place in order, its lane set]
    two_root_ab: np.ndarray  # (N+1,) m/s², 2 √(a_max b) of each driver, for the IDM's interaction term ...
    root_of: np.ndarray      # (2, N+1) m/s², ... kept from the (a_max, b) here (renewed where they differ)
    travel: np.ndarray       # (N,) m each car moved along s in the last tick: how far the tick may have
    #                          unsorted ``order`` (the world's watch walks the order near the ego)
    leader: np.ndarray       # (N,) int64, the vehicle ahead of each car in the list of its lane (-1: alone) ...
    leader_from: np.ndarray  # (N,) int64, ... and, for a car changing lanes, in the list of the lane it leaves:
    #                          both kept while the lists are (they derive from nothing else)
    gap: np.ndarray          # (N,) m, bumper-to-bumper gap of each car to its leader this tick (inf: alone) ...
    closing: np.ndarray      # (N,) m/s, ... and the speed at which it closes in


# --- numba helpers: geometry along a lane ---------------------------------------------------------

@njit(cache=True, error_model="numpy", inline="always")
def _segment(s: float, grid_step: float, n: int) -> tuple[int, float]:
    """Grid interval [i*step, (i+1)*step) holding s in [0, L), and the fraction into it."""
    i = min(max(int(s / grid_step), 0), n - 1)
    return i, (s - i * grid_step) / grid_step


@njit(cache=True, error_model="numpy", inline="always")
def _gap(f: int, ld: int, lane_d: float, lane_total: float, cars: CarState, theta: np.ndarray) -> float:
    """Bumper-to-bumper metres along a lane from vehicle f forward to vehicle ld.

    ``theta`` holds θ(s) of every vehicle this tick, so the lane distance
    Δs + lane_d·Δθ needs no table look-up.
    """
    s = cars.s
    dist = s[ld] - s[f] + lane_d * (theta[ld] - theta[f])
    if s[ld] < s[f]:
        dist += lane_total
    return dist - 0.5 * (cars.length[f] + cars.length[ld])


@njit(cache=True, error_model="numpy", inline="always")
def _pair_accel(f: int, ld: int, lane_d: float, lane_total: float, cars: CarState, drivers: DriverParams,
                model: ModelConstants, scratch: Scratch) -> float:
    """IDM acceleration of vehicle f behind vehicle ld in one lane (ld < 0 or ld == f: free road)."""
    if ld < 0 or ld == f:
        gap = np.inf
        dv = 0.0
    else:
        gap = _gap(f, ld, lane_d, lane_total, cars, scratch.theta)
        dv = cars.v[f] - cars.v[ld]
    return idm_accel_scaled(cars.v[f], drivers.desired_speed[f], drivers.time_headway[f], drivers.min_gap[f],
                            drivers.max_accel[f], scratch.two_root_ab[f], gap, dv, model.delta, model.max_decel)


@njit(cache=True, error_model="numpy", inline="always")
def _bisect(row: np.ndarray, count: int, s: np.ndarray, x: float) -> int:
    """Number of vehicles in the s-sorted lane list ``row[:count]`` with s < x.

    Branch-free halving (the step is a select): the probes depend on the data, so a branch on
    them would mispredict about every other step.
    """
    if count == 0:
        return 0
    base, n = 0, count
    while n > 1:  # invariant: the answer lies in [base, base + n]
        half = n >> 1
        base = base + half if s[row[base + half]] < x else base
        n -= half
    return base + (s[row[base]] < x)


@njit(cache=True, error_model="numpy", inline="always")
def _find(row: np.ndarray, count: int, s: np.ndarray, who: int) -> int:
    """Position of vehicle ``who`` in the s-sorted lane list ``row[:count]`` (-1 if absent)."""
    p = _bisect(row, count, s, s[who])
    while p < count and s[row[p]] == s[who]:
        if row[p] == who:
            return p
        p += 1
    for q in range(count):  # ties resolved oddly: fall back to a scan
        if row[q] == who:
            return q
    return -1


@njit(cache=True, error_model="numpy", inline="always")
def _next_in_row(row: np.ndarray, count: int, p: int) -> int:
    """The vehicle after position p (< count) of a lane list round the loop, -1 if p is alone
    (a comparison, not ``%``: no integer division per car)."""
    if count <= 1:
        return -1
    return row[p + 1] if p + 1 < count else row[0]


@njit(cache=True, error_model="numpy", inline="always")
def _quintic(tau: float) -> float:
    """Share of the lateral move done at normalised time tau (zero speed/accel at both ends)."""
    return tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))


QUINTIC_PEAK_RATE = 1.875
"""The largest d/dtau of :func:`_quintic` (at tau = 1/2)."""


@njit(cache=True, error_model="numpy", inline="always")
def _quintic_rate(tau: float) -> float:
    """d/dtau of :func:`_quintic`."""
    u = tau * (1.0 - tau)
    return 30.0 * u * u


# --- compiled without numba's runtime -----------------------------------------------------------
#
# The kernels that run ticks are compiled without numba's runtime (``_nrt=False``): they allocate
# nothing, and with the runtime every array taken out of a named group at a use site costs a
# reference-count increment and decrement (calls, with atomic updates) - measured, about a quarter
# of a tick. Without it an allocation in such a kernel fails to compile, loudly.

@njit(cache=True, error_model="numpy", inline="always")
def _closure_gap(s: float, k: int, geometry: LaneGeometry) -> float:
    """Metres along the reference line from station s to the nearest closed stretch of lane k
    ahead (0 on one; inf: lane k has none)."""
    best = np.inf
    L = geometry.loop_length
    for j in range(geometry.closed_lane.shape[0]):
        if geometry.closed_lane[j] == k:
            ahead = geometry.closed_start[j] - s
            ahead = ahead + L if ahead < 0.0 else ahead
            if ahead > L - geometry.closed_length[j]:
                ahead = 0.0  # on it: its start is behind and its end ahead
            best = min(best, ahead)
    return best


@njit(cache=True, error_model="numpy", inline="always")
def _closed_ahead(s: float, k: int, geometry: LaneGeometry, model: ModelConstants) -> bool:
    """Whether lane k is closed within ``closure_lookahead`` ahead of station s."""
    return _closure_gap(s, k, geometry) <= model.closure_lookahead


@njit(cache=True, error_model="numpy", inline="always")
def _ahead(s: float, x: float, loop_length: float) -> float:
    """Metres along the reference line from station s forward to station x, in [0, L)."""
    ahead = x - s
    return ahead - loop_length * math.floor(ahead / loop_length)


@njit(cache=True, error_model="numpy", inline="always")
def _uniform(seed: np.ndarray) -> float:
    """A draw in [0, 1) from the ramps' generator (splitmix64 on ``seed[0]``): part of the state, so
    a copy of the traffic draws what the original draws."""
    z = seed[0] + np.uint64(0x9E3779B97F4A7C15)
    seed[0] = z
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, error_model="numpy", inline="always")
def _on_deceleration_lane(i: int, cars: CarState, geometry: LaneGeometry) -> bool:
    """Whether car i wants to leave by an off-ramp and is alongside its deceleration lane."""
    j = cars.exit_wish[i]
    return j >= 0 and _ahead(cars.s[i], geometry.off_s[j], geometry.loop_length) <= geometry.off_length[j]


@njit(cache=True, error_model="numpy", inline="always")
def _ramp_moves(i: int, cur: int, left_open: bool, right_open: bool, cars: CarState,
                geometry: LaneGeometry) -> tuple[bool, bool]:
    """Which of the adjacent lanes car i may move into where there are ramps: out of the ramp lane
    only leftwards, by the merge (a car in it that wants to leave stays); into it only a car that
    leaves by an off-ramp, alongside its deceleration lane."""
    ramp = geometry.ramp_lane
    if cur == ramp:
        return left_open and cars.exit_wish[i] < 0, False
    if cur + 1 == ramp:
        return left_open, _on_deceleration_lane(i, cars, geometry)
    return left_open, right_open


@njit(cache=True, error_model="numpy", inline="always")
def _exit_pull(i: int, cars: CarState, geometry: LaneGeometry, model: ModelConstants) -> float:
    """MOBIL's mandatory incentive [m/s²] of car i to move rightwards, towards the off-ramp it wants
    to leave by (``closure_bias`` from the ramp's approach point on; 0 without a wish)."""
    j = cars.exit_wish[i]
    if j < 0 or _ahead(cars.s[i], geometry.off_s[j], geometry.loop_length) > geometry.off_approach[j]:
        return 0.0
    return model.closure_bias


NO_RUNTIME = {"_nrt": False}
"""numba options of a kernel that allocates nothing (no reference counting, see above)."""


# --- the phases of one tick -----------------------------------------------------------------------

@njit(cache=True, error_model="numpy", inline="always")
def _keep_idm_roots(drivers: DriverParams, scratch: Scratch) -> None:
    """2 √(a_max b) of every driver, renewed only where a_max or b differ from when it was taken
    (they are fixed at reset, but writable): one square root per driver instead of per evaluation."""
    a_max, b, root = drivers.max_accel, drivers.comfort_decel, scratch.two_root_ab
    root_a_max, root_b = scratch.root_of[0], scratch.root_of[1]
    stale = False
    for c in range(root.shape[0]):  # a branch-free test first: nothing differs on almost every tick
        stale |= (a_max[c] != root_a_max[c]) | (b[c] != root_b[c])
    if not stale:
        return
    for c in range(root.shape[0]):
        if a_max[c] != root_a_max[c] or b[c] != root_b[c]:
            root[c] = 2.0 * math.sqrt(a_max[c] * b[c])
            root_a_max[c] = a_max[c]
            root_b[c] = b[c]


@njit(cache=True, error_model="numpy", inline="always")
def _keep_order_sorted(order: np.ndarray, s: np.ndarray) -> bool:
    """Insertion sort of ``order`` by s: it barely changes between ticks, so this is ~O(N).
    Whether any car moved in it."""
    moved = False
    for j in range(1, order.shape[0]):
        key = order[j]
        sk = s[key]
        if s[order[j - 1]] <= sk:
            continue  # in place already: almost every car, almost every tick
        m = j - 1
        while m >= 0 and s[order[m]] > sk:
            order[m + 1] = order[m]
            m -= 1
        order[m + 1] = key
        moved |= m != j - 1
    return moved


@njit(cache=True, error_model="numpy", inline="always")
def _interpolate(nodes: np.ndarray, i: int, f: float) -> float:
    """The node table linearly interpolated at fraction f into grid interval i."""
    return nodes[i] + f * (nodes[i + 1] - nodes[i])


@njit(cache=True, error_model="numpy", inline="always")
def _look_up_curvature(cars: CarState, geometry: LaneGeometry, scratch: Scratch) -> None:
    """θ(s) of every vehicle and κ(s) of every car, interpolated once per tick."""
    n_cars = cars.d.shape[0]
    s, theta, kappa = cars.s, scratch.theta, scratch.kappa
    theta_nodes, kappa_nodes, grid_step = geometry.theta_nodes, geometry.kappa_nodes, geometry.grid_step
    n_nodes = theta_nodes.shape[0] - 1
    for c in range(n_cars):
        i, f = _segment(s[c], grid_step, n_nodes)
        theta[c] = _interpolate(theta_nodes, i, f)
        kappa[c] = _interpolate(kappa_nodes, i, f)
    i, f = _segment(s[n_cars], grid_step, n_nodes)  # the ego: θ only
    theta[n_cars] = _interpolate(theta_nodes, i, f)


@njit(cache=True, error_model="numpy", inline="always")
def _add_to_lane(c: int, k: int, lists: np.ndarray, counts: np.ndarray) -> None:
    """Vehicle c at the end of lane k's list."""
    lists[k, counts[k]] = c
    counts[k] += 1


@njit(cache=True, error_model="numpy", inline="always")
def _add_cars_to_lanes(first: int, stop: int, cars: CarState, order: np.ndarray, lists: np.ndarray,
                       counts: np.ndarray) -> None:
    """The cars ``order[first:stop]`` at the ends of the lists of the lanes they occupy."""
    lane, lane_from, changing = cars.lane, cars.lane_from, cars.changing
    for j in range(first, stop):
        c = order[j]
        k = lane[c]
        _add_to_lane(c, k, lists, counts)
        if changing[c] and lane_from[c] != k:
            _add_to_lane(c, lane_from[c], lists, counts)


@njit(cache=True, error_model="numpy", inline="always")
def _lanes_kept(cars: CarState, scratch: Scratch, order_moved: bool, ego_at: int, ego_lanes: int) -> bool:
    """Whether the lane lists of the last tick are this tick's: nothing moved in the order, no car
    began or ended a change or was moved across lanes (its lane set is unchanged), and the ego
    keeps its place in the order and its lanes. On about nine ticks in ten this holds, and a
    rebuild would write the same lists. Records this tick's lane sets and key."""
    lane_sets, key = scratch.lane_sets, scratch.lists_key
    kept = (not order_moved) & (key[0] == 1) & (key[1] == ego_at) & (key[2] == ego_lanes)
    one = np.int64(1)
    for c in range(lane_sets.shape[0]):  # a branch-free pass
        lanes = (one << cars.lane[c]) | ((one << cars.lane_from[c]) if cars.changing[c] else 0)
        kept &= lanes == lane_sets[c]
        lane_sets[c] = lanes
    key[0], key[1], key[2] = 1, ego_at, ego_lanes
    return kept


@njit(cache=True, error_model="numpy", inline="always")
def _fill_lane_lists(cars: CarState, geometry: LaneGeometry, scratch: Scratch, ego_d: float,
                     ego_goal_d: float, ego_width: float, order_moved: bool) -> bool:
    """The s-sorted occupants of every lane: a changing car is in both of its lanes, the ego in
    every lane its footprint overlaps and in the lane of its goal ``ego_goal_d`` (before the cars
    at its station or beyond). Rebuilt only when they changed (``order_moved``: the sort moved a
    car); whether they were."""
    n_cars = cars.d.shape[0]
    ego = n_cars
    order, lists, counts = scratch.order, scratch.lists, scratch.counts
    ego_at = _bisect(order, n_cars, cars.s, cars.s[ego])  # the order is sorted: no per-car test
    half_reach = 0.5 * (geometry.lane_width + ego_width)
    ego_lanes = 0
    for k in range(lists.shape[0]):
        # the goal's lane too: a changing ego signals, so no car begins a change into the lane it
        # is heading for (else two cars from either side can merge into one gap at once)
        centre = geometry.centre[k]
        if abs(ego_d - centre) < half_reach or abs(ego_goal_d - centre) < 0.5 * geometry.lane_width:
            ego_lanes |= 1 << k
    if _lanes_kept(cars, scratch, order_moved, ego_at, ego_lanes):
        return False
    for k in range(lists.shape[0]):
        counts[k] = 0
    _add_cars_to_lanes(0, ego_at, cars, order, lists, counts)
    for k in range(lists.shape[0]):
        if ego_lanes >> k & 1:
            _add_to_lane(ego, k, lists, counts)
    _add_cars_to_lanes(ego_at, n_cars, cars, order, lists, counts)
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _lane_offer(i: int, k: int, cars: CarState, drivers: DriverParams, geometry: LaneGeometry,
                model: ModelConstants, scratch: Scratch) -> tuple[bool, float, float, int]:
    """What lane k offers car i: whether the move is safe, car i's acceleration there, its new
    follower's gain (negative: a loss), and where i would go in k's list.

    Unsafe is a gap to the new leader or follower that is not positive, or car i or its new
    follower braking harder than allowed.
    """
    ego = cars.d.shape[0]
    s, theta, lists = cars.s, scratch.theta, scratch.lists
    dk, tk = geometry.centre[k], geometry.total[k]
    cntk = scratch.counts[k]
    row = lists[k]
    m = _bisect(row, cntk, s, s[i])
    new_leader = -1
    new_follower = -1
    if cntk > 0:  # the first vehicle at or after s[i] and the last one before it, round the loop
        new_leader = row[m] if m < cntk else row[0]
        new_follower = row[m - 1] if m > 0 else row[cntk - 1]
    # safety: positive gaps, and nobody brakes harder than allowed
    if new_leader >= 0:
        if _gap(i, new_leader, dk, tk, cars, theta) <= 0.0:
            return False, 0.0, 0.0, m
    a_self_new = _pair_accel(i, new_leader, dk, tk, cars, drivers, model, scratch)
    if a_self_new < -model.safe_decel:
        return False, 0.0, 0.0, m
    gain_new_follower = 0.0
    if new_follower >= 0:
        if _gap(new_follower, i, dk, tk, cars, theta) <= 0.0:
            return False, 0.0, 0.0, m
        after = _pair_accel(new_follower, i, dk, tk, cars, drivers, model, scratch)
        limit = model.ego_safe_decel if new_follower == ego else model.safe_decel
        if after < -limit:
            return False, 0.0, 0.0, m
        before = _pair_accel(new_follower, new_leader, dk, tk, cars, drivers, model, scratch)
        gain_new_follower = after - before
    return True, a_self_new, gain_new_follower, m


@njit(cache=True, error_model="numpy", inline="always")
def _what_leaving_costs(i: int, cars: CarState, drivers: DriverParams, geometry: LaneGeometry,
                        model: ModelConstants, scratch: Scratch) -> tuple[float, float]:
    """Car i's acceleration in its own lane, and what its old follower gains when it leaves (the
    same for both target lanes)."""
    cur = cars.lane[i]
    cnt = scratch.counts[cur]
    row = scratch.lists[cur]
    p = _find(row, cnt, cars.s, i)
    old_leader = _next_in_row(row, cnt, p)
    old_follower = -1
    if cnt > 1:
        old_follower = row[p - 1] if p > 0 else row[p - 1 + cnt]
    dc, tc = geometry.centre[cur], geometry.total[cur]
    a_self_old = _pair_accel(i, old_leader, dc, tc, cars, drivers, model, scratch)
    gain_old_follower = 0.0
    if old_follower >= 0:
        before = _pair_accel(old_follower, i, dc, tc, cars, drivers, model, scratch)
        after = _pair_accel(old_follower, old_leader, dc, tc, cars, drivers, model, scratch)
        gain_old_follower = after - before
    return a_self_old, gain_old_follower


@njit(cache=True, error_model="numpy", inline="always")
def _begin_change(i: int, cur: int, k: int, pos: int, cars: CarState, scratch: Scratch) -> None:
    """Car i starts a change from lane ``cur`` to lane k; from now on it occupies both lanes
    (also for the decisions of the cars after it this tick)."""
    lists = scratch.lists
    for q in range(scratch.counts[k], pos, -1):
        lists[k, q] = lists[k, q - 1]
    lists[k, pos] = i
    scratch.counts[k] += 1
    cars.lane_from[i] = cur
    cars.lane[i] = k
    cars.changing[i] = True
    cars.lane_change_time[i] = 0.0
    cars.began_change[i] = True


@njit(cache=True, error_model="numpy", inline="always")
def _lane_leader(i: int, k: int, cars: CarState, scratch: Scratch) -> int:
    """The vehicle ahead of car i in lane k's list (i in it; -1: alone)."""
    row, cnt = scratch.lists[k], scratch.counts[k]
    return _next_in_row(row, cnt, _find(row, cnt, cars.s, i))


@njit(cache=True, error_model="numpy", inline="always")
def _mandatory(i: int, cur: int, cars: CarState, geometry: LaneGeometry, model: ModelConstants) -> float:
    """MOBIL's mandatory term of car i's move out of lane ``cur``: ``closure_bias`` when that lane
    is closed ahead (a move into a lane closed ahead is never made)."""
    return model.closure_bias if _closed_ahead(cars.s[i], cur, geometry, model) else 0.0


@njit(cache=True, error_model="numpy", inline="always")
def _mobil_decision(i: int, cars: CarState, drivers: DriverParams, geometry: LaneGeometry,
                    model: ModelConstants, scratch: Scratch) -> bool:
    """MOBIL for car i (due, free to change): begin a change to the better adjacent lane if its
    incentive ``Δa_self + p (Δa_new_follower + Δa_old_follower)`` passes the threshold; whether it
    did. The own lane's terms are worked out only when a target lane is safe (neither is in
    about 45 % of the decisions in medium traffic, 65 % in heavy)."""
    cur = cars.lane[i]
    lanes = scratch.lists.shape[0]
    left, right = cur - 1, cur + 1
    left_safe, right_safe = False, False
    left_self, left_follower, left_pos, right_self, right_follower, right_pos = 0.0, 0.0, -1, 0.0, 0.0, -1
    if drivers.lowest_lane[i] <= left < lanes:
        left_safe, left_self, left_follower, left_pos = _lane_offer(i, left, cars, drivers, geometry, model,
                                                                    scratch)
    if 0 <= right < lanes:
        right_safe, right_self, right_follower, right_pos = _lane_offer(i, right, cars, drivers, geometry,
                                                                        model, scratch)
    closures = geometry.closed_lane.shape[0] > 0  # (without, the incentives are the same bits as ever)
    if closures:  # nobody changes into a lane closed ahead
        left_open = not _closed_ahead(cars.s[i], left, geometry, model)
        right_open = not _closed_ahead(cars.s[i], right, geometry, model)
        if geometry.ramp_lane >= 0:
            left_open, right_open = _ramp_moves(i, cur, left_open, right_open, cars, geometry)
        left_safe, right_safe = left_safe and left_open, right_safe and right_open
    if not (left_safe or right_safe):
        return False
    a_self_old, gain_old_follower = _what_leaving_costs(i, cars, drivers, geometry, model, scratch)
    politeness = drivers.politeness[i]
    bias = drivers.keep_right_bias[i]  # 0 but for trucks (adding 0.0 changes no incentive, bit for bit)
    best_gain = model.threshold
    best_lane = -1
    best_pos = -1
    mandatory, pull = 0.0, 0.0
    if closures:
        mandatory = _mandatory(i, cur, cars, geometry, model)
        if geometry.ramp_lane >= 0:
            pull = _exit_pull(i, cars, geometry, model)
    if left_safe:
        gain = left_self - a_self_old + politeness * (left_follower + gain_old_follower) - bias
        if closures:
            gain += mandatory - pull
        if gain > best_gain:
            best_gain, best_lane, best_pos = gain, left, left_pos
    if right_safe:
        gain = right_self - a_self_old + politeness * (right_follower + gain_old_follower) + bias
        if closures:
            gain += mandatory + pull
        if gain > best_gain:
            best_gain, best_lane, best_pos = gain, right, right_pos
    if best_lane < 0:
        return False
    _begin_change(i, cur, best_lane, best_pos, cars, scratch)
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _next_due(next_decision: np.ndarray, i: int, n: int) -> int:
    """The first car from index i on (below n) whose decision clock has run out (n if none)."""
    while i < n and next_decision[i] > 0.0:
        i += 1
    return i


@njit(cache=True, error_model="numpy", inline="always")
def _mobil_decisions(dt: float, cars: CarState, drivers: DriverParams, geometry: LaneGeometry,
                     model: ModelConstants, scratch: Scratch) -> int:
    """MOBIL for the cars due this tick, one after another in index order; the number of changes
    begun. About N / 50 cars are due a tick: every clock runs in one branch-free pass, then a
    scan finds the due cars."""
    n_cars = cars.d.shape[0]
    next_decision = cars.next_decision
    for i in range(model.first_block):  # (the blocks after the cars never decide)
        cars.began_change[i] = False
        next_decision[i] -= dt
    began_count = 0
    i = _next_due(next_decision, 0, model.first_block)
    while i < model.first_block:
        next_decision[i] += model.decision_interval
        if not (cars.changing[i] or cars.cooldown_left[i] > 0.0 or cars.v[i] < model.min_speed):
            began_count += _mobil_decision(i, cars, drivers, geometry, model, scratch)
        elif not (cars.changing[i] or cars.cooldown_left[i] > 0.0) and geometry.closed_lane.shape[0] > 0 \
                and model.first_block <= _lane_leader(i, cars.lane[i], cars, scratch) < n_cars:
            # the head of a queue at a closure merges from a standstill
            began_count += _mobil_decision(i, cars, drivers, geometry, model, scratch)
        i = _next_due(next_decision, i + 1, model.first_block)
    return began_count


@njit(cache=True, error_model="numpy", inline="always")
def _find_leaders(cars: CarState, scratch: Scratch) -> None:
    """Each car's leader in the list of its lane and, changing lanes, of the lane it leaves
    (-1 where it is alone there): the vehicle after it round the loop."""
    ego = cars.d.shape[0]
    lists, counts = scratch.lists, scratch.counts
    for k in range(lists.shape[0]):
        cnt = counts[k]
        row = lists[k]
        for p in range(cnt):
            c = row[p]
            if c == ego:
                continue
            ahead = _next_in_row(row, cnt, p)
            if cars.lane[c] == k:
                scratch.leader[c] = ahead
            else:
                scratch.leader_from[c] = ahead


@njit(cache=True, error_model="numpy", inline="always")
def _gap_to(c: int, ahead: int, k: int, cars: CarState, geometry: LaneGeometry, theta: np.ndarray) -> tuple[float, float]:
    """Car c's gap to ``ahead`` in lane k and its closing speed (inf and 0: free road, as
    :func:`_pair_accel` has it)."""
    if ahead < 0 or ahead == c:
        return np.inf, 0.0
    return _gap(c, ahead, geometry.centre[k], geometry.total[k], cars, theta), cars.v[c] - cars.v[ahead]


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def _idm_rows(accel, v, desired_speed, time_headway, min_gap, max_accel, two_root_ab, gap, closing, delta,
              max_decel) -> None:
    """IDM of every car behind the gap and closing speed given, into ``accel`` (inf stays for
    a NaN, as a smallest-of over the leaders has it). Its own kernel, over plain arrays: so
    compiled, the loop runs four cars at a time (inlined into the tick, it does not)."""
    for c in range(accel.shape[0]):
        acc = idm_accel_scaled(v[c], desired_speed[c], time_headway[c], min_gap[c], max_accel[c], two_root_ab[c],
                               gap[c], closing[c], delta, max_decel)
        accel[c] = acc if acc < np.inf else np.inf


@njit(cache=True, error_model="numpy", inline="always")
def _idm_accelerations(cars: CarState, drivers: DriverParams, geometry: LaneGeometry,
                       model: ModelConstants, scratch: Scratch) -> None:
    """IDM for every car: the smallest acceleration over the leaders of the lanes it occupies
    (taken in the lanes' order, as a pass over the lane lists would take them)."""
    n_cars = cars.d.shape[0]
    theta, gap, closing = scratch.theta, scratch.gap, scratch.closing
    for c in range(model.first_block):  # (the blocks' accelerations are set to 0 below)
        gap[c], closing[c] = _gap_to(c, scratch.leader[c], cars.lane[c], cars, geometry, theta)
    _idm_rows(cars.a, cars.v, drivers.desired_speed, drivers.time_headway, drivers.min_gap, drivers.max_accel,
              scratch.two_root_ab, gap, closing, model.delta, model.max_decel)
    for c in range(model.first_block, n_cars):
        cars.a[c] = 0.0  # a closure's blocks stand still
    if geometry.ramp_lane >= 0:
        parked = geometry.ramp_lane + 1
        for c in range(model.first_block):
            if cars.lane[c] == parked:
                cars.a[c] = 0.0  # off the road, waiting for an on-ramp
    for c in range(n_cars):  # a car changing lanes also brakes for its leader in the lane it leaves
        if cars.changing[c] and cars.lane_from[c] != cars.lane[c]:
            k = cars.lane_from[c]
            if model.first_block <= scratch.leader_from[c] < n_cars:
                continue  # leaving a closed lane, it steers round the taper's blocks
            gap_from, closing_from = _gap_to(c, scratch.leader_from[c], k, cars, geometry, theta)
            acc_from = idm_accel_scaled(cars.v[c], drivers.desired_speed[c], drivers.time_headway[c],
                                        drivers.min_gap[c], drivers.max_accel[c], scratch.two_root_ab[c], gap_from,
                                        closing_from, model.delta, model.max_decel)
            acc = cars.a[c]
            if k < cars.lane[c]:  # the lower lane first: the same bits as the smallest-of in lane order
                acc, acc_from = (acc_from if acc_from < np.inf else np.inf), acc
            if acc_from < acc:
                acc = acc_from
            cars.a[c] = acc


@njit(cache=True, error_model="numpy", inline="always")
def _integrate(dt: float, cars: CarState, geometry: LaneGeometry, scratch: Scratch, moving: int) -> None:
    """Speed (never backwards) and station along each car's offset line, ds = dσ / (1 + κd); each
    car's move along s into ``scratch.travel``."""
    s, v, d = cars.s, cars.v, cars.d
    loop_length = geometry.loop_length
    for c in range(moving):  # (the blocks after them stand still: their travel stays 0)
        a = cars.a[c]
        vc = v[c]
        v_new = vc + a * dt
        if v_new < 0.0:
            dist = vc * vc / (-2.0 * a)  # stops within the tick
            v_new = 0.0
        else:
            dist = 0.5 * (vc + v_new) * dt
        travel = dist / (1.0 + scratch.kappa[c] * d[c])
        scratch.travel[c] = travel  # (a store, not a running max: the loop stays vectorised)
        sc = s[c] + travel
        if sc >= loop_length:
            sc -= loop_length
        s[c] = sc
        v[c] = v_new


@njit(cache=True, error_model="numpy", inline="always")
def _lane_change_pace(c: int, cars: CarState, drivers: DriverParams, geometry: LaneGeometry,
                      model: ModelConstants) -> tuple[float, float, float]:
    """Lateral shift [m] and duration [s] of car ``c``'s change, and the pace (nominal seconds
    per second) at which it runs through its quintic.

    Full pace while the quintic's peak rate stays under ``v · max_lateral_slope``; slower cars
    stretch the whole quintic in time in proportion to their speed. A steered car's yaw
    ``atan(ḋ / v)`` so stays bounded: a car that brakes in mid-change slows its sideways motion
    too (a stopped one stops moving sideways) instead of swinging broadside. The pace follows the
    speed, not the phase of the change, so d(t) stays as smooth as the speed.
    """
    duration = drivers.lane_change_duration[c]
    shift = geometry.centre[cars.lane[c]] - geometry.centre[cars.lane_from[c]]
    peak = QUINTIC_PEAK_RATE * abs(shift) / duration
    return shift, duration, min(1.0, model.max_lateral_slope * cars.v[c] / peak)


@njit(cache=True, error_model="numpy", inline="always")
def _lane_change_rate(shift: float, duration: float, pace: float, tau: float) -> float:
    """Lateral rate [m/s] at normalised time tau of a change (see :func:`_lane_change_pace`)."""
    return shift * _quintic_rate(tau) / duration * pace


@njit(cache=True, error_model="numpy", inline="always")
def _move_laterally(dt: float, cars: CarState, drivers: DriverParams, geometry: LaneGeometry,
                    model: ModelConstants, d_dot: np.ndarray) -> None:
    """The lane changes' quintic in d(t) at their speed-bounded pace, ending in the new lane's
    centre and a cooldown; ``d_dot`` gets the lateral rates after the move (:func:`lateral_rates`)."""
    d, lane, lane_from, lane_d = cars.d, cars.lane, cars.lane_from, geometry.centre
    for c in range(model.first_block):  # (a block never changes lanes: its rate stays 0)
        rate = 0.0
        if cars.changing[c]:
            shift, duration, pace = _lane_change_pace(c, cars, drivers, geometry, model)
            cars.lane_change_time[c] += dt * pace
            tau = cars.lane_change_time[c] / duration
            if tau >= 1.0:
                d[c] = lane_d[lane[c]]
                cars.changing[c] = False
                lane_from[c] = lane[c]
                cars.lane_change_time[c] = 0.0
                cars.cooldown_left[c] = model.cooldown
            else:
                d0 = lane_d[lane_from[c]]
                d[c] = d0 + (lane_d[lane[c]] - d0) * _quintic(tau)
                rate = _lane_change_rate(shift, duration, pace, tau)  # the pace is the speed's: unchanged
        elif cars.cooldown_left[c] > 0.0:
            cars.cooldown_left[c] -= dt
        d_dot[c] = rate


@njit(cache=True, error_model="numpy", inline="always")
def _park(c: int, cars: CarState, geometry: LaneGeometry) -> None:
    """Car c leaves the road by an off-ramp: it waits, stopped, in the parking lane beside the ramp
    lane (nobody's leader or follower on the road) until an on-ramp lets it in."""
    parked = geometry.ramp_lane + 1
    cars.lane[c] = cars.lane_from[c] = parked
    cars.d[c] = geometry.centre[parked]
    cars.v[c] = cars.a[c] = 0.0
    cars.changing[c] = False
    cars.lane_change_time[c] = cars.cooldown_left[c] = 0.0
    cars.next_decision[c] = np.inf
    cars.exit_wish[c] = -1


@njit(cache=True, error_model="numpy", inline="always")
def _let_in(j: int, cars: CarState, drivers: DriverParams, geometry: LaneGeometry, model: ModelConstants) -> bool:
    """On-ramp j lets a parked car (the lowest index) into the start of its acceleration lane at the
    ramp's speed, if the ramp lane is free there; whether it did."""
    ramp, loop_length = geometry.ramp_lane, geometry.loop_length
    entry = -1
    for c in range(model.first_block):
        k = cars.lane[c]
        if k == ramp + 1:
            if entry < 0:
                entry = c
        elif k == ramp or cars.lane_from[c] == ramp:
            ahead = _ahead(geometry.on_s[j], cars.s[c], loop_length)
            if ahead < RAMP_ENTRY_CLEAR[1] or ahead > loop_length - RAMP_ENTRY_CLEAR[0]:
                return False
    if entry < 0:
        return False
    cars.s[entry] = geometry.on_s[j]
    cars.d[entry] = geometry.centre[ramp]
    cars.lane[entry] = cars.lane_from[entry] = ramp
    cars.v[entry] = min(geometry.on_speed[j], drivers.desired_speed[entry])
    cars.next_decision[entry] = model.decision_interval
    return True


RAMP_ENTRY_CLEAR = (10.0, 30.0)
"""m behind and ahead of an on-ramp's start that must be free of cars in the ramp lane to let one in."""


@njit(cache=True, error_model="numpy", inline="always")
def _ramp_events(dt: float, cars: CarState, drivers: DriverParams, geometry: LaneGeometry,
                 model: ModelConstants, scratch: Scratch) -> None:
    """The ramps after the move: a car passing an off-ramp's approach point draws whether it wants
    to leave there; one in the ramp lane at the off-ramp leaves the road (:func:`_park`); each
    on-ramp's clock lets a car in every ``on_interval`` seconds (one waits for room, and for a
    parked car). Cars jump here only in the ramp and parking lanes, beside the road: the order
    is sorted again at the next tick, before anyone looks."""
    ramp, loop_length = geometry.ramp_lane, geometry.loop_length
    for c in range(model.first_block):
        travel = scratch.travel[c]
        if cars.lane[c] == ramp + 1 or travel <= 0.0:
            continue
        before = cars.s[c] - travel
        for j in range(geometry.off_s.shape[0]):
            if 0.0 < _ahead(before, geometry.off_s[j] - geometry.off_approach[j], loop_length) <= travel:
                cars.exit_wish[c] = j if _uniform(cars.ramp_seed) < geometry.off_share[j] else -1
            if 0.0 < _ahead(before, geometry.off_s[j], loop_length) <= travel:
                if cars.lane[c] == ramp:
                    _park(c, cars, geometry)
                    break
                if cars.exit_wish[c] == j:
                    cars.exit_wish[c] = -1  # missed its ramp: drives on
    for j in range(geometry.on_s.shape[0]):
        cars.ramp_clock[j] -= dt
        if cars.ramp_clock[j] <= 0.0 and _let_in(j, cars, drivers, geometry, model):
            cars.ramp_clock[j] = max(cars.ramp_clock[j], 0.0) + geometry.on_interval[j]


# --- the tick kernel ------------------------------------------------------------------------------

@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def tick(dt: float, ego_s: float, ego_d: float, ego_goal_d: float, ego_v: float, ego_length: float,
         ego_width: float, cars: CarState, drivers: DriverParams, geometry: LaneGeometry,
         model: ModelConstants, scratch: Scratch) -> int:
    """Advance every traffic car by dt around the ego; return the number of lane changes begun
    (also added to ``cars.lane_changes``).

    The ego, at station ``ego_s`` (wrapped here) and offset ``ego_d``, takes slot N of the
    vehicle arrays and is a leader / follower in every lane its footprint overlaps and in the lane
    of ``ego_goal_d`` (where its plan ends); it is not moved. Decisions within the tick are
    sequential, so a car that begins a change is in its new lane for the next car's decision.
    """
    ego = cars.d.shape[0]
    cars.s[ego] = ego_s % geometry.loop_length
    cars.v[ego] = ego_v
    cars.length[ego] = ego_length
    _keep_idm_roots(drivers, scratch)
    order_moved = _keep_order_sorted(scratch.order, cars.s)
    _look_up_curvature(cars, geometry, scratch)
    rebuilt = _fill_lane_lists(cars, geometry, scratch, ego_d, ego_goal_d, ego_width, order_moved)
    began = _mobil_decisions(dt, cars, drivers, geometry, model, scratch)
    if rebuilt or began > 0:  # the lists changed: so did the leaders
        _find_leaders(cars, scratch)
    _idm_accelerations(cars, drivers, geometry, model, scratch)
    _integrate(dt, cars, geometry, scratch, model.first_block)  # with d from before this tick's lateral move
    _move_laterally(dt, cars, drivers, geometry, model, scratch.d_dot)
    if geometry.ramp_lane >= 0:
        _ramp_events(dt, cars, drivers, geometry, model, scratch)
    cars.lane_changes[0] += began
    return began


tick_specialised = Specialised(tick)
""":func:`tick` without numba's per-call type resolution of the groups (see ``Specialised``)."""


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def lateral_rates(cars: CarState, drivers: DriverParams, geometry: LaneGeometry, model: ModelConstants,
                  out: np.ndarray) -> None:
    """dd/dt of every car into ``out`` (N,) [m/s]: zero unless it is changing lanes (the rate at
    which the next tick moves it)."""
    for c in range(out.shape[0]):
        if cars.changing[c]:
            shift, duration, pace = _lane_change_pace(c, cars, drivers, geometry, model)
            out[c] = _lane_change_rate(shift, duration, pace, cars.lane_change_time[c] / duration)
        else:
            out[c] = 0.0


lateral_rates_specialised = Specialised(lateral_rates)
""":func:`lateral_rates` without numba's per-call type resolution of the groups."""


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def signalled_rates(cars: CarState, drivers: DriverParams, geometry: LaneGeometry, model: ModelConstants,
                    out: np.ndarray) -> None:
    """:func:`lateral_rates` as the other drivers read them: a car merging out of a lane closed
    ahead slower than its full pace (from a queue at the taper, where its speed holds its
    sideways motion back) shows its intent, like an indicator: the mean rate that would take it
    to its target lane in the nominal time its change has left. A planner predicting it at this
    rate expects it in the target lane in time. The same rates as :func:`lateral_rates` without
    closures."""
    lateral_rates(cars, drivers, geometry, model, out)
    if geometry.closed_lane.shape[0] == 0:
        return
    for c in range(out.shape[0]):
        if cars.changing[c] and _closed_ahead(cars.s[c], cars.lane_from[c], geometry, model):
            _, duration, pace = _lane_change_pace(c, cars, drivers, geometry, model)
            if pace < 1.0:
                left = max(duration - cars.lane_change_time[c], MIN_SIGNAL_TIME)
                out[c] = (geometry.centre[cars.lane[c]] - cars.d[c]) / left


MIN_SIGNAL_TIME = 0.5
"""s: the least time over which :func:`signalled_rates` spreads what a merge has left."""

signalled_rates_specialised = Specialised(signalled_rates)


# --- the traffic ----------------------------------------------------------------------------------

def _straddle_fraction(car_width: float, lane_shift: float) -> float:
    """Share of a lane change's duration during which the footprint crosses the lane line.

    The line lies halfway; the footprint touches it while the progress along the quintic is
    within car_width / (2 lane_shift) of one half. Solved by bisection (the quintic is monotone).
    """
    target = max(0.0, 0.5 - 0.5 * car_width / lane_shift)
    lo, hi = 0.0, 0.5
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if mid ** 3 * (10.0 + mid * (-15.0 + 6.0 * mid)) < target:
            lo = mid
        else:
            hi = mid
    return 1.0 - 2.0 * lo  # symmetric about tau = 1/2


@njit(cache=True, error_model="numpy")
def _start_speeds(gap: np.ndarray, leader: np.ndarray, ego_speed: float, v0: np.ndarray,
                  headway: np.ndarray, s0: np.ndarray, a_max: np.ndarray, b_comf: np.ndarray,
                  delta: float, max_decel: float, start_decel: float) -> np.ndarray:
    """Reset speeds of one lane's cars: as fast as possible, but at most the IDM equilibrium.

    Car j (gap ``gap[j]`` behind car ``leader[j]``, or behind the ego at ``ego_speed`` when
    ``leader[j] < 0``) gets the largest speed at which (a) its IDM acceleration behind an equally
    fast leader is >= 0, i.e. at most the equilibrium speed of its gap, and (b) behind its actual
    leader it brakes no harder than ``start_decel``. Both are monotone in the speed, so each is a
    bisection; slowing a leader can slow its follower, so sweeps repeat from the front car back
    until nothing changes.
    """
    n = gap.shape[0]
    v = np.empty(n)
    for j in range(n):  # (a): equilibrium speed, the lower end of the bracket
        lo, hi = 0.0, v0[j]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if idm_accel(mid, v0[j], headway[j], s0[j], a_max[j], b_comf[j], gap[j], 0.0, delta,
                         max_decel) > 0.0:
                lo = mid
            else:
                hi = mid
        v[j] = lo
    for _ in range(n + 2):  # (b), Gauss-Seidel from the front back; two sweeps usually settle it
        changed = False
        for j in range(n - 1, -1, -1):
            v_lead = ego_speed if leader[j] < 0 else v[leader[j]]
            if idm_accel(v[j], v0[j], headway[j], s0[j], a_max[j], b_comf[j], gap[j], v[j] - v_lead,
                         delta, max_decel) >= -start_decel:
                continue
            lo, hi = 0.0, v[j]
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if idm_accel(mid, v0[j], headway[j], s0[j], a_max[j], b_comf[j], gap[j], mid - v_lead,
                             delta, max_decel) >= -start_decel:
                    lo = mid
                else:
                    hi = mid
            v[j] = lo
            changed = True
        if not changed:
            break
    return v


_NONE = np.zeros(0)
_NO_LANES = np.zeros(0, dtype=np.int64)


class Closures(NamedTuple):
    """What a task (``envs.task``) changes of the road as the traffic sees it: closed stretches of
    lanes and the stationary blocks that close them, and the ramps. With ramps the traffic has
    two lanes beyond the right edge: the ramp lane (closed but along the ramps' acceleration and
    deceleration lanes, its closed stretches given here too) and the parking lane, where the cars
    that left by an off-ramp wait for an on-ramp."""

    lane: np.ndarray          # (m,) int64, the lane of each closed stretch
    start: np.ndarray         # (m,) m, its start in [0, L)
    length: np.ndarray        # (m,) m along the reference line
    block_s: np.ndarray       # (b,) m, the centre of each block
    block_lane: np.ndarray    # (b,) int64
    block_length: np.ndarray  # (b,) m
    block_width: np.ndarray   # (b,) m
    on_s: np.ndarray = _NONE           # (r,) m, each on-ramp's start (LaneGeometry has the meanings)
    on_length: np.ndarray = _NONE      # (r,) m
    on_speed: np.ndarray = _NONE       # (r,) m/s
    on_interval: np.ndarray = _NONE    # (r,) s
    on_queue: np.ndarray = _NO_LANES   # (r,) int64, the cars of N that wait for it at reset
    off_s: np.ndarray = _NONE          # (q,) m
    off_length: np.ndarray = _NONE     # (q,) m
    off_share: np.ndarray = _NONE      # (q,)
    off_approach: np.ndarray = _NONE   # (q,) m

    @property
    def has_ramps(self) -> bool:
        return bool(self.on_s.size or self.off_s.size)


NO_CLOSURES = Closures(_NO_LANES, _NONE, _NONE, _NONE, _NO_LANES, _NONE, _NONE)


def _lane_geometry(road, lanes: int, lane_width: float, closures: Closures = NO_CLOSURES) -> LaneGeometry:
    """Curvature and heading change θ = ∫κ ds at the grid nodes, node M closing the loop; the
    closed stretches."""
    loop_length = float(road.length)
    kappa = np.asarray(road.kappa_grid, dtype=np.float64)
    m = kappa.shape[0]
    grid_step = loop_length / m  # the grid covers the loop exactly
    require(abs(grid_step - float(road.grid_step)) <= 1e-6 * grid_step, "road.grid_step",
            f"kappa_grid of {m} samples at {road.grid_step} m does not cover {loop_length} m")
    kappa_nodes = np.append(kappa, kappa[0])
    theta_nodes = np.concatenate([[0.0], np.cumsum(0.5 * (kappa_nodes[1:] + kappa_nodes[:-1]) * grid_step)])
    ramps = closures.has_ramps
    centres = (np.arange(lanes + 2 * ramps) + 0.5) * lane_width  # the ramp and parking lanes beyond the edge
    require(bool(np.all(1.0 + np.outer(centres, kappa) > 0.0)), "road",
            "a lane centre lies beyond a centre of curvature (1 + kappa*d <= 0)")

    def floats(values) -> np.ndarray:
        return np.asarray(values, dtype=np.float64)

    return LaneGeometry(loop_length=loop_length, lane_width=lane_width, centre=centres,
                        total=loop_length + centres * theta_nodes[-1], grid_step=grid_step,
                        kappa_nodes=kappa_nodes, theta_nodes=theta_nodes,
                        closed_lane=np.asarray(closures.lane, dtype=np.int64),
                        closed_start=floats(closures.start), closed_length=floats(closures.length),
                        ramp_lane=lanes if ramps else -1, on_s=floats(closures.on_s),
                        on_length=floats(closures.on_length), on_speed=floats(closures.on_speed),
                        on_interval=floats(closures.on_interval), off_s=floats(closures.off_s),
                        off_length=floats(closures.off_length), off_share=floats(closures.off_share),
                        off_approach=floats(closures.off_approach))


def _state_view(group: str, field: str, doc: str, ego_slot: bool = False) -> property:
    """A read-only attribute for one array of a kernel group: the array itself, or for arrays with
    the ego's slot the view of the first N entries. Built on every read, so a copy (deepcopy,
    pickle) of the traffic reads the copy's own group."""
    if ego_slot:
        def get(self) -> np.ndarray:
            return getattr(getattr(self, group), field)[:-1]
    else:
        def get(self) -> np.ndarray:
            return getattr(getattr(self, group), field)
    return property(get, doc=doc)


class Traffic:
    """The other cars: arrays of shape (N,) moved one tick at a time by :meth:`step`.

    The state lives in the kernel's named groups, built here once and public for callers that
    run :func:`tick` inside their own compiled loop (the world): ``cars`` (:class:`CarState`),
    ``drivers`` (:class:`DriverParams`), ``geometry`` (:class:`LaneGeometry`), ``model``
    (:class:`ModelConstants`) and ``scratch`` (:class:`Scratch`). Every array is stored once, so
    ``copy.deepcopy`` and pickle give a traffic that drives on exactly like the original.

    Read-only attributes, each an array of a group (write into them, do not rebind them; float64
    unless noted): ``s`` station [m, in [0, L)], ``d`` lateral offset [m], ``v`` true speed along
    the lane [m/s], ``a`` last acceleration [m/s²], ``lane`` (int64: the lane it is in or heading
    to), ``lane_from`` (int64: the lane it is leaving; equals ``lane`` unless changing),
    ``changing`` (bool), ``began_change`` (bool: began a change during the last step),
    ``length``, ``width`` [m], the driver ``desired_speed`` [m/s], ``time_headway`` [s],
    ``min_gap`` [m], ``max_accel``, ``comfort_decel`` [m/s²], ``politeness``, ``assertive``
    (bool), ``truck`` (bool: long and slow, kept to the right lanes), and the lane-change state ``lane_change_time`` (nominal seconds done) / ``lane_change_duration``
    [s], ``cooldown_left`` [s] and ``next_decision`` [s until the car next considers a change];
    ``lane_centres`` [m] of the lanes.
    """

    s = _state_view("cars", "s", "m, station of each car in [0, L)", ego_slot=True)
    v = _state_view("cars", "v", "m/s, true speed along the lane", ego_slot=True)
    length = _state_view("cars", "length", "m", ego_slot=True)
    d = _state_view("cars", "d", "m, lateral offset")
    a = _state_view("cars", "a", "m/s², acceleration of the last tick")
    lane = _state_view("cars", "lane", "int64, the lane each car is in or heading to")
    lane_from = _state_view("cars", "lane_from", "int64, the lane it is leaving (= lane unless changing)")
    changing = _state_view("cars", "changing", "bool, in a lane change")
    began_change = _state_view("cars", "began_change", "bool, began a change during the last step")
    lane_change_time = _state_view("cars", "lane_change_time", "s of the nominal quintic done in the current change")
    cooldown_left = _state_view("cars", "cooldown_left", "s until the car may change again")
    next_decision = _state_view("cars", "next_decision", "s until the car next considers a change")
    width = _state_view("cars", "width", "m")
    desired_speed = _state_view("drivers", "desired_speed", "m/s, IDM v0", ego_slot=True)
    time_headway = _state_view("drivers", "time_headway", "s, IDM T", ego_slot=True)
    min_gap = _state_view("drivers", "min_gap", "m, IDM s0", ego_slot=True)
    max_accel = _state_view("drivers", "max_accel", "m/s², IDM a", ego_slot=True)
    comfort_decel = _state_view("drivers", "comfort_decel", "m/s², IDM b", ego_slot=True)
    politeness = _state_view("drivers", "politeness", "MOBIL p")
    lane_change_duration = _state_view("drivers", "lane_change_duration", "s, lateral motion of a change")
    lane_centres = _state_view("geometry", "centre", "m, d of each lane's centre")

    def __init__(self, road, config: dict, rng: np.random.Generator, ego_s: float, ego_lane: int,
                 clear_behind: float = 120.0, clear_ahead: float = 30.0, ego_speed: float = 0.0,
                 closures: Closures | None = None):
        self.road = road
        self.config = config
        self.loop_length = float(road.length)
        self.lanes = int(road.lanes)
        self.lane_width = float(road.lane_width)
        n = int(config["vehicles_count"])
        drv, mob, idm = config["drivers"], config["mobil"], config["idm"]
        require(0 <= ego_lane < self.lanes, "ego_lane", f"must be in [0, {self.lanes}), got {ego_lane!r}")
        require(self.lanes <= 62, "road.lanes", f"the traffic keeps lane sets as bits of an int64: at most 62 lanes, "
                f"got {self.lanes}")
        require(clear_behind >= 0 and clear_ahead >= 0, "clear_zone",
                f"must be >= 0, got behind={clear_behind!r}, ahead={clear_ahead!r}")
        require(drv["width"][1] < self.lane_width, "traffic.drivers.width",
                f"must stay below the lane width {self.lane_width}, got {drv['width']!r}")
        straddle = mob["duration"][1] * _straddle_fraction(drv["width"][1], self.lane_width)
        require(straddle <= mob["max_straddle_time"], "traffic.mobil.duration",
                f"a {mob['duration'][1]} s change keeps a {drv['width'][1]} m car across the line "
                f"{straddle:.2f} s, above mobil.max_straddle_time")

        closures = NO_CLOSURES if closures is None else closures
        self.geometry = _lane_geometry(road, self.lanes, self.lane_width, closures)
        self.model = ModelConstants(
            delta=float(idm["delta"]), max_decel=float(idm["max_decel"]), threshold=float(mob["threshold"]),
            safe_decel=float(mob["safe_decel"]), ego_safe_decel=float(mob["ego_safe_decel"]),
            decision_interval=float(mob["decision_interval"]), cooldown=float(mob["cooldown"]),
            min_speed=float(mob["min_speed"]), max_lateral_slope=float(np.tan(np.radians(mob["max_yaw_deg"]))),
            first_block=n, closure_bias=float(config["closure"]["bias"]),
            closure_lookahead=float(config["closure"]["lookahead"]))
        zones, room = self._lane_rooms(int(ego_lane), float(clear_behind), float(clear_ahead))
        lane_of_car = np.repeat(np.arange(self.lanes), _cars_per_lane(n, room))  # placement fills lanes in order
        self.assertive, self.truck, self.drivers, length, width = _draw_drivers(config, rng, n, lane_of_car,
                                                                                self.lanes)
        self.cars = CarState(
            s=np.zeros(n + 1), v=np.zeros(n + 1), length=length, d=np.empty(n), a=np.zeros(n),
            lane=np.empty(n, dtype=np.int64), lane_from=np.empty(n, dtype=np.int64),
            changing=np.zeros(n, dtype=bool), began_change=np.zeros(n, dtype=bool),
            lane_change_time=np.zeros(n), cooldown_left=np.zeros(n),
            next_decision=rng.uniform(0.0, mob["decision_interval"], n),  # staggered decisions
            width=width, lane_changes=np.zeros(1, dtype=np.int64), exit_wish=np.full(n, -1, dtype=np.int64),
            ramp_clock=np.zeros(closures.on_s.size), ramp_seed=np.zeros(1, dtype=np.uint64))
        self._place(rng, float(ego_s) % self.loop_length, int(ego_lane), float(clear_behind),
                    float(clear_ahead), float(ego_speed))
        if closures.has_ramps:
            self._open_ramps(closures, rng)
        if closures.block_s.size:
            self._close_lanes(closures)
            n = self.count
        kernel_lanes = self.geometry.centre.size
        self.scratch = Scratch(order=np.argsort(self.s, kind="stable").astype(np.int64),
                               lists=np.zeros((kernel_lanes, n + 1), dtype=np.int64),
                               counts=np.zeros(kernel_lanes, dtype=np.int64),
                               theta=np.zeros(n + 1), kappa=np.zeros(n), d_dot=np.zeros(n),
                               lane_sets=np.zeros(n, dtype=np.int64), lists_key=np.zeros(3, dtype=np.int64),
                               two_root_ab=np.zeros(n + 1), root_of=np.zeros((2, n + 1)),
                               travel=np.zeros(n), leader=np.full(n, -1, dtype=np.int64),
                               leader_from=np.full(n, -1, dtype=np.int64), gap=np.zeros(n), closing=np.zeros(n))

    # -- set-up ------------------------------------------------------------------------------------

    def _place(self, rng: np.random.Generator, ego_s: float, ego_lane: int, clear_behind: float,
               clear_ahead: float, ego_speed: float) -> None:
        """Spread the cars over all lanes round the loop, jittered, leaving the ego's zone free.

        Works in metres along each lane: the room outside the ego's zone (``clear_behind`` /
        ``clear_ahead`` in its lane, ``placement.adjacent_clear`` either side in the others) is
        shared out in proportion to lane length; in each lane the spare room beyond the cars and
        the least gaps is split into jittered shares. Each car starts at the IDM equilibrium speed
        it can keep behind the next car (or the ego, assumed at ``ego_speed``) braking no harder
        than ``placement.start_decel``, and at most the IDM equilibrium speed of its gap.
        """
        n = self.count
        place, idm = self.config["placement"], self.config["idm"]
        min_gap, jitter = place["min_gap"], place["jitter"]
        lane_total, theta_nodes = self.geometry.total, self.geometry.theta_nodes
        zones, room = self._lane_rooms(ego_lane, clear_behind, clear_ahead)
        per_lane = _cars_per_lane(n, room)

        first = 0
        for k in range(self.lanes):
            members = np.arange(first, first + per_lane[k])
            first += per_lane[k]
            self.lane[members] = k
            if members.size == 0:
                continue
            lengths = self.length[members]
            spare = room[k] - lengths.sum() - (members.size - 1) * min_gap
            require(spare >= 0.0, "vehicles_count",
                    f"{n} cars do not fit round the loop outside the ego's clear zone")
            weights = rng.uniform(1.0 - jitter, 1.0 + jitter, members.size + 1)
            shares = spare * weights / weights.sum()
            gaps_between = min_gap + shares[1:-1]
            rear = shares[0] + np.concatenate([[0.0], np.cumsum(lengths[:-1] + gaps_between)])
            centre = rear + 0.5 * lengths
            # from metres past the zone's front edge to stations on the reference line
            lane_d = self.lane_centres[k]
            nodes_s = np.arange(theta_nodes.size) * self.geometry.grid_step
            nodes_pos = nodes_s + lane_d * theta_nodes
            ego_pos = float(np.interp(ego_s, nodes_s, nodes_pos))
            pos = np.mod(ego_pos + zones[k, 1] + centre, lane_total[k])
            self.s[members] = np.mod(np.interp(pos, nodes_pos, nodes_s), self.loop_length)
            # gap to the next car; the last one's leader is the ego (its lane) or the first car
            gap = np.empty(members.size)
            gap[:-1] = gaps_between
            if k == ego_lane:
                gap[-1] = shares[-1] + zones[k, 0]
            else:
                gap[-1] = shares[-1] + zones[k].sum() + shares[0]
            leader = np.arange(1, members.size + 1)
            leader[-1] = -1 if k == ego_lane else 0
            self.v[members] = _start_speeds(gap, leader, ego_speed, self.desired_speed[members],
                                            self.time_headway[members], self.min_gap[members],
                                            self.max_accel[members], self.comfort_decel[members],
                                            idm["delta"], idm["max_decel"], place["start_decel"])
        self.lane_from[:] = self.lane
        self.d[:] = self.lane_centres[self.lane]

    def _open_ramps(self, closures: Closures, rng: np.random.Generator) -> None:
        """The ramps' state at reset: each on-ramp's clock drawn over its interval, the generator of
        the exit wishes seeded, and ``on_queue`` cars of the edge lane (spread along it) parked."""
        cars = self.cars
        cars.ramp_clock[:] = rng.uniform(0.0, 1.0, closures.on_s.size) * np.where(
            np.isfinite(closures.on_interval), closures.on_interval, 0.0)
        cars.ramp_seed[0] = np.uint64(rng.integers(0, 2 ** 63))
        queue = int(np.sum(closures.on_queue))
        edge = np.flatnonzero(self.lane == self.lanes - 1)
        require(queue <= edge.size, "task.on_ramps.queue",
                f"{queue} cars to wait at the on-ramps, but only {edge.size} start in the edge lane")
        for c in edge[np.round(np.linspace(0, edge.size - 1, queue)).astype(np.int64)] if queue else ():
            _park(int(c), cars, self.geometry)

    def _close_lanes(self, closures: Closures) -> None:
        """Add a closure's blocks as the last cars, stationary: the cars placed on a closed stretch
        (or right behind it) are taken off, and the cars behind one in its lane start no faster
        than they can stop before it at their comfortable braking."""
        geometry = self.geometry
        s, lane, length = self.s, self.lane, self.length
        to_start = np.full(s.shape, np.inf)
        for k, start, span in zip(closures.lane, closures.start, closures.length, strict=True):
            ahead = np.mod(start - s, self.loop_length)
            on = ahead > self.loop_length - span - 0.5 * length  # on the stretch (or touching its end)
            ahead = np.where(on, 0.0, ahead)
            to_start = np.where(lane == k, np.minimum(to_start, ahead), to_start)
        room = to_start - 0.5 * length - self.config["placement"]["min_gap"]
        keep = room > 0.0
        v_cap = np.sqrt(2.0 * self.comfort_decel * np.maximum(room - self.min_gap, 0.0))
        self.v[:] = np.where(np.isfinite(to_start), np.minimum(self.v, v_cap), self.v)
        b = closures.block_s.size
        cars, drivers = self.cars, self.drivers

        def joined(values: np.ndarray, block_values, ego_slot: bool = False) -> np.ndarray:
            body = values[:-1] if ego_slot else values
            parts = [body[keep], np.broadcast_to(block_values, (b,)).astype(values.dtype)]
            return np.concatenate(parts + ([values[-1:]] if ego_slot else []))

        block_d = geometry.centre[closures.block_lane]
        self.cars = CarState(
            s=joined(cars.s, closures.block_s, True), v=joined(cars.v, 0.0, True),
            length=joined(cars.length, closures.block_length, True), d=joined(cars.d, block_d),
            a=joined(cars.a, 0.0), lane=joined(cars.lane, closures.block_lane),
            lane_from=joined(cars.lane_from, closures.block_lane), changing=joined(cars.changing, False),
            began_change=joined(cars.began_change, False), lane_change_time=joined(cars.lane_change_time, 0.0),
            cooldown_left=joined(cars.cooldown_left, 0.0), next_decision=joined(cars.next_decision, np.inf),
            width=joined(cars.width, closures.block_width), lane_changes=cars.lane_changes,
            exit_wish=joined(cars.exit_wish, -1), ramp_clock=cars.ramp_clock, ramp_seed=cars.ramp_seed)
        self.drivers = DriverParams(
            desired_speed=joined(drivers.desired_speed, 1.0, True), time_headway=joined(drivers.time_headway, 1.0, True),
            min_gap=joined(drivers.min_gap, 1.0, True), max_accel=joined(drivers.max_accel, 1.0, True),
            comfort_decel=joined(drivers.comfort_decel, 1.0, True), politeness=joined(drivers.politeness, 0.0),
            lane_change_duration=joined(drivers.lane_change_duration, 3.0),
            lowest_lane=joined(drivers.lowest_lane, 0), keep_right_bias=joined(drivers.keep_right_bias, 0.0))
        self.assertive, self.truck = joined(self.assertive, False), joined(self.truck, False)
        self.model = self.model._replace(first_block=int(keep.sum()))

    @property
    def first_block(self) -> int:
        """Index of the first of the closures' blocks (the count N when there are none)."""
        return int(self.model.first_block)

    @property
    def parked(self) -> np.ndarray:
        """(N,) bool: the cars off the road, waiting for an on-ramp (none without ramps)."""
        ramp = self.geometry.ramp_lane
        return self.cars.lane == ramp + 1 if ramp >= 0 else np.zeros(self.count, dtype=bool)

    @property
    def is_block(self) -> np.ndarray:
        """(N,) bool: which entries are a closure's stationary blocks rather than cars."""
        return np.arange(self.count) >= self.model.first_block

    def _lane_rooms(self, ego_lane: int, clear_behind: float, clear_ahead: float) -> tuple[np.ndarray, np.ndarray]:
        """Each lane's zone kept free around the ego (behind, ahead) [m] and the room left round
        the loop outside it [m]."""
        adjacent = self.config["placement"]["adjacent_clear"]
        zones = np.array([(clear_behind, clear_ahead) if k == ego_lane else (adjacent, adjacent)
                          for k in range(self.lanes)])
        room = self.geometry.total[:self.lanes] - zones.sum(axis=1)
        require(bool(np.all(room > 0.0)), "clear_zone", "the ego's clear zone is longer than the loop")
        return zones, room

    # -- stepping ----------------------------------------------------------------------------------

    def step(self, dt: float, ego_s: float, ego_d: float, ego_v: float, ego_length: float,
             ego_width: float, ego_goal_d: float | None = None) -> None:
        """Advance the traffic by ``dt`` seconds around an ego at (s, d) moving at ``ego_v``.

        The ego is a leader / follower in every lane its footprint overlaps and in the lane of
        ``ego_goal_d`` (the end of its plan; its own lane when None); it is not moved.
        """
        if not dt > 0.0:
            raise ValueError(f"dt: must be > 0, got {dt!r}")
        goal_d = ego_d if ego_goal_d is None else ego_goal_d
        tick_specialised(float(dt), float(ego_s), float(ego_d), float(goal_d), float(ego_v), float(ego_length),
                         float(ego_width), self.cars, self.drivers, self.geometry, self.model, self.scratch)

    # -- read-outs ---------------------------------------------------------------------------------

    @property
    def count(self) -> int:
        """Number of traffic cars N."""
        return int(self.cars.d.shape[0])

    @property
    def lane_change_count(self) -> int:
        """Lane changes begun since reset."""
        return int(self.cars.lane_changes[0])

    def arrays(self) -> tuple[np.ndarray, ...]:
        """(s, d, v, lane, length, width) of the N cars, the arrays the properties give, built
        once for the groups the traffic holds (the planner reads them twice a decision)."""
        views = self.__dict__.get("_views")
        if views is None or views[0] is not self.cars:
            cars = self.cars
            views = self._views = (cars, (cars.s[:-1], cars.d, cars.v[:-1], cars.lane, cars.length[:-1], cars.width))
        return views[1]

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("_views", None)  # views of this traffic's arrays: a copy makes its own
        return state

    def __deepcopy__(self, memo: dict) -> Traffic:
        # the state is two tuples of arrays: copied array by array, about three times faster than
        # deepcopy's generic walk (the lookahead search snapshots the env thousands of times a lap)
        twin = object.__new__(type(self))
        memo[id(self)] = twin
        state = self.__getstate__()
        for key in ("cars", "scratch"):
            arrays = state.pop(key)
            twin.__dict__[key] = type(arrays)(*(a.copy() for a in arrays))
        twin.__dict__.update(copy.deepcopy(state, memo))
        return twin

    def d_dot(self) -> np.ndarray:
        """Lateral velocity dd/dt [m/s] of every car (positive towards larger d, i.e. rightwards)."""
        out = np.empty(self.count)
        lateral_rates_specialised(self.cars, self.drivers, self.geometry, self.model, out)
        return out

    def signalled_d_dot(self) -> np.ndarray:
        """:meth:`d_dot` as the other drivers read it (:func:`signalled_rates`: a merge out of a
        closed lane shows its intent); equal to it without closures."""
        out = np.empty(self.count)
        signalled_rates_specialised(self.cars, self.drivers, self.geometry, self.model, out)
        return out

    def heading_offset(self) -> np.ndarray:
        """Yaw of each car relative to the road tangent at its (s, d) [rad], counter-clockwise positive.

        ``atan(dd/dσ)`` with σ the distance along the car's offset line, negated because d grows to
        the right: a car moving rightwards points clockwise of the tangent. The map yaw is
        ``road.heading(s) + heading_offset()``. A stopped car mid-change points sideways.
        """
        return -np.arctan2(self.d_dot(), self.v)

    def lane_distance(self, lane, s_from, s_to) -> np.ndarray:
        """Metres along lane ``lane``'s centre from station ``s_from`` forward to ``s_to`` (wraps)."""
        geometry = self.geometry
        lane_d = geometry.centre[np.asarray(lane)]
        nodes_s = np.arange(geometry.theta_nodes.size) * geometry.grid_step
        s_from = np.mod(np.asarray(s_from, dtype=np.float64), self.loop_length)
        s_to = np.mod(np.asarray(s_to, dtype=np.float64), self.loop_length)
        pos_from = s_from + lane_d * np.interp(s_from, nodes_s, geometry.theta_nodes)
        pos_to = s_to + lane_d * np.interp(s_to, nodes_s, geometry.theta_nodes)
        return pos_to - pos_from + np.where(s_to < s_from, geometry.total[np.asarray(lane)], 0.0)


def _cars_per_lane(n: int, room: np.ndarray) -> np.ndarray:
    """Cars per lane in proportion to each lane's room (largest remainder; no randomness)."""
    share = n * room / room.sum()
    per_lane = np.floor(share).astype(np.int64)
    rest = n - int(per_lane.sum())
    per_lane[np.argsort(-(share - per_lane), kind="stable")[:rest]] += 1
    return per_lane


def _draw_drivers(config: dict, rng: np.random.Generator, n: int, lane_of_car: np.ndarray,
                  lanes: int) -> tuple[np.ndarray, np.ndarray, DriverParams, np.ndarray, np.ndarray]:
    """The drivers and bodies of n cars, in a fixed sequence of draws (a seed gives the same cars
    bit for bit): (assertive (N,) bool, truck (N,) bool, the driver parameters with the ego model
    in slot N, length (N+1,) and width (N,) [m]).

    Trucks (``drivers.trucks_share`` of all cars) are drawn among the cars that start in the
    ``drivers.trucks.lanes`` rightmost lanes (``lane_of_car``), after every other draw and only
    when the share is above 0, so a config without trucks draws exactly the cars it always did."""
    drv, mob, ego_model = config["drivers"], config["mobil"], config["ego_model"]

    def draw(pair) -> np.ndarray:
        return rng.uniform(pair[0], pair[1], n)

    def with_ego(values: np.ndarray, ego_value: float) -> np.ndarray:
        return np.append(values, ego_value)

    assertive = rng.random(n) < drv["assertive_share"]
    desired_speed = draw(drv["desired_speed_mph"]) * MPH
    time_headway = np.where(assertive, draw(drv["assertive"]["time_headway"]), draw(drv["time_headway"]))
    politeness = np.where(assertive, draw(drv["assertive"]["politeness"]), draw(drv["politeness"]))
    min_gap = draw(drv["min_gap"])
    max_accel = draw(drv["max_accel"])
    comfort_decel = draw(drv["comfort_decel"])
    length = draw(drv["length"])
    width = draw(drv["width"])
    lane_change_duration = draw(mob["duration"])
    truck = np.zeros(n, dtype=bool)
    lowest_lane, keep_right_bias = np.zeros(n, dtype=np.int64), np.zeros(n)
    trucks = drv["trucks"]
    if drv["trucks_share"] > 0.0:
        first_truck_lane = max(lanes - int(trucks["lanes"]), 0)
        may_be_truck = lane_of_car >= first_truck_lane
        share = min(drv["trucks_share"] * n / max(int(may_be_truck.sum()), 1), 1.0)
        truck = may_be_truck & (rng.random(n) < share)
        assertive &= ~truck
        desired_speed = np.where(truck, draw(trucks["desired_speed_mph"]) * MPH, desired_speed)
        length = np.where(truck, draw(trucks["length"]), length)
        max_accel = np.where(truck, draw(trucks["max_accel"]), max_accel)
        time_headway = np.where(truck, draw(trucks["time_headway"]), time_headway)
        lowest_lane = np.where(truck, first_truck_lane, 0).astype(np.int64)
        keep_right_bias = np.where(truck, float(trucks["keep_right_bias"]), 0.0)
    drivers = DriverParams(
        desired_speed=with_ego(desired_speed, ego_model["desired_speed_mph"] * MPH),
        time_headway=with_ego(time_headway, ego_model["time_headway"]),
        min_gap=with_ego(min_gap, ego_model["min_gap"]),
        max_accel=with_ego(max_accel, ego_model["max_accel"]),
        comfort_decel=with_ego(comfort_decel, ego_model["comfort_decel"]),
        politeness=politeness, lane_change_duration=lane_change_duration, lowest_lane=lowest_lane,
        keep_right_bias=keep_right_bias)
    return assertive, truck, drivers, with_ego(length, 0.0), width  # the ego's length slot is set every tick
