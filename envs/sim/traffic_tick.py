"""One 0.02 s tick of all the traffic cars, in phases: the compiled kernel :func:`tick`, and the
lateral rates the others read (:func:`lateral_rates`, :func:`signalled_rates`).

A tick runs in phases, each a small compiled function: keep the drivers' 2 √(a b) and the order
sorted, look up θ and κ, fill the lane lists (or keep the last tick's, when nothing they derive
from changed - most ticks), MOBIL for the cars due, each car's leaders (found again only when the
lists changed), IDM accelerations (the gaps car by car, then the model itself in a kernel of its
own over plain arrays, which the compiler runs four cars at a time), integrate, lateral motion
(which leaves the lateral rates in the scratch), the ramps. The rules of one car are in
:mod:`envs.sim.driving_rules`, the groups in :mod:`envs.sim.traffic_state`. The world runs
:func:`tick` inside its own compiled loop.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from envs.sim.driving_rules import (
    closed_ahead,
    count_before,
    grid_segment,
    lane_change_pace,
    lane_change_rate,
    lane_gap,
    lane_leader,
    metres_ahead,
    mobil_decision,
    next_in_row,
    quintic_share,
    ramp_uniform,
)
from envs.sim.primitives import KERNEL_ONLY, Specialised, idm_accel_scaled
from envs.sim.traffic_state import NO_RUNTIME, CarState, DriverParams, LaneGeometry, ModelConstants, Scratch

# --- the phases of one tick -----------------------------------------------------------------------

@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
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


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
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


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
def _interpolate(nodes: np.ndarray, i: int, f: float) -> float:
    """The node table linearly interpolated at fraction f into grid interval i."""
    return nodes[i] + f * (nodes[i + 1] - nodes[i])


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
def _look_up_curvature(cars: CarState, geometry: LaneGeometry, scratch: Scratch) -> None:
    """θ(s) of every vehicle and κ(s) of every car, interpolated once per tick."""
    n_cars = cars.d.shape[0]
    s, theta, kappa = cars.s, scratch.theta, scratch.kappa
    theta_nodes, kappa_nodes, grid_step = geometry.theta_nodes, geometry.kappa_nodes, geometry.grid_step
    n_nodes = theta_nodes.shape[0] - 1
    for c in range(n_cars):
        i, f = grid_segment(s[c], grid_step, n_nodes)
        theta[c] = _interpolate(theta_nodes, i, f)
        kappa[c] = _interpolate(kappa_nodes, i, f)
    i, f = grid_segment(s[n_cars], grid_step, n_nodes)  # the ego: θ only
    theta[n_cars] = _interpolate(theta_nodes, i, f)


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
def _add_to_lane(c: int, k: int, lists: np.ndarray, counts: np.ndarray) -> None:
    """Vehicle c at the end of lane k's list."""
    lists[k, counts[k]] = c
    counts[k] += 1


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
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


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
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


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
def _fill_lane_lists(cars: CarState, geometry: LaneGeometry, scratch: Scratch, ego_d: float,
                     ego_goal_d: float, ego_width: float, order_moved: bool) -> bool:
    """The s-sorted occupants of every lane: a changing car is in both of its lanes, the ego in
    every lane its footprint overlaps and in the lane of its goal ``ego_goal_d`` (before the cars
    at its station or beyond). Rebuilt only when they changed (``order_moved``: the sort moved a
    car); whether they were."""
    n_cars = cars.d.shape[0]
    ego = n_cars
    order, lists, counts = scratch.order, scratch.lists, scratch.counts
    ego_at = count_before(order, n_cars, cars.s, cars.s[ego])  # the order is sorted: no per-car test
    half_reach = 0.5 * (geometry.lane_width + ego_width)
    ego_lanes = np.int64(0)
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
    _add_cars_to_lanes(np.int64(0), ego_at, cars, order, lists, counts)
    for k in range(lists.shape[0]):
        if ego_lanes >> k & 1:
            _add_to_lane(ego, k, lists, counts)
    _add_cars_to_lanes(ego_at, n_cars, cars, order, lists, counts)
    return True


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
def _next_due(next_decision: np.ndarray, i: int, n: int) -> int:
    """The first car from index i on (below n) whose decision clock has run out (n if none)."""
    while i < n and next_decision[i] > 0.0:
        i += 1
    return i


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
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
    i = _next_due(next_decision, np.int64(0), model.first_block)
    while i < model.first_block:
        next_decision[i] += model.decision_interval
        if not (cars.changing[i] or cars.cooldown_left[i] > 0.0 or cars.v[i] < model.min_speed):
            began_count += mobil_decision(i, cars, drivers, geometry, model, scratch)
        elif not (cars.changing[i] or cars.cooldown_left[i] > 0.0) and geometry.closed_lane.shape[0] > 0 \
                and model.first_block <= lane_leader(i, cars.lane[i], cars, scratch) < n_cars:
            # the head of a queue at a closure merges from a standstill
            began_count += mobil_decision(i, cars, drivers, geometry, model, scratch)
        i = _next_due(next_decision, i + 1, model.first_block)
    return began_count


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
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
            ahead = next_in_row(row, cnt, p)
            if cars.lane[c] == k:
                scratch.leader[c] = ahead
            else:
                scratch.leader_from[c] = ahead


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
def _gap_to(c: int, ahead: int, k: int, cars: CarState, geometry: LaneGeometry, theta: np.ndarray) -> tuple[float, float]:
    """Car c's gap to ``ahead`` in lane k and its closing speed (inf and 0: free road, as
    :func:`pair_accel` has it)."""
    if ahead < 0 or ahead == c:
        return np.inf, 0.0
    return lane_gap(c, ahead, geometry.centre[k], geometry.total[k], cars, theta), cars.v[c] - cars.v[ahead]


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
def _idm_rows(accel, v, desired_speed, time_headway, min_gap, max_accel, two_root_ab, gap, closing, delta,
              max_decel) -> None:
    """IDM of every car behind the gap and closing speed given, into ``accel`` (inf stays for
    a NaN, as a smallest-of over the leaders has it). Its own kernel, over plain arrays: so
    compiled, the loop runs four cars at a time (inlined into the tick, it does not)."""
    for c in range(accel.shape[0]):
        acc = idm_accel_scaled(v[c], desired_speed[c], time_headway[c], min_gap[c], max_accel[c], two_root_ab[c],
                               gap[c], closing[c], delta, max_decel)
        accel[c] = acc if acc < np.inf else np.inf


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def idm_accelerations(cars: CarState, drivers: DriverParams, geometry: LaneGeometry,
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


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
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


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
def _move_laterally(dt: float, cars: CarState, drivers: DriverParams, geometry: LaneGeometry,
                    model: ModelConstants, d_dot: np.ndarray) -> None:
    """The lane changes' quintic in d(t) at their speed-bounded pace, ending in the new lane's
    centre and a cooldown; ``d_dot`` gets the lateral rates after the move (:func:`lateral_rates`)."""
    d, lane, lane_from, lane_d = cars.d, cars.lane, cars.lane_from, geometry.centre
    for c in range(model.first_block):  # (a block never changes lanes: its rate stays 0)
        rate = 0.0
        if cars.changing[c]:
            shift, duration, pace = lane_change_pace(c, cars, drivers, geometry, model)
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
                d[c] = d0 + (lane_d[lane[c]] - d0) * quintic_share(tau)
                rate = lane_change_rate(shift, duration, pace, tau)  # the pace is the speed's: unchanged
        elif cars.cooldown_left[c] > 0.0:
            cars.cooldown_left[c] -= dt
        d_dot[c] = rate


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def park(c: int, cars: CarState, geometry: LaneGeometry) -> None:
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


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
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
            ahead = metres_ahead(geometry.on_s[j], cars.s[c], loop_length)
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


@njit(cache=True, error_model="numpy", **NO_RUNTIME, **KERNEL_ONLY)
def _ramp_events(dt: float, cars: CarState, drivers: DriverParams, geometry: LaneGeometry,
                 model: ModelConstants, scratch: Scratch) -> None:
    """The ramps after the move: a car passing an off-ramp's approach point draws whether it wants
    to leave there; one in the ramp lane at the off-ramp leaves the road (:func:`park`); each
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
            if 0.0 < metres_ahead(before, geometry.off_s[j] - geometry.off_approach[j], loop_length) <= travel:
                cars.exit_wish[c] = j if ramp_uniform(cars.ramp_seed) < geometry.off_share[j] else -1
            if 0.0 < metres_ahead(before, geometry.off_s[j], loop_length) <= travel:
                if cars.lane[c] == ramp:
                    park(c, cars, geometry)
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
    idm_accelerations(cars, drivers, geometry, model, scratch)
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
            shift, duration, pace = lane_change_pace(c, cars, drivers, geometry, model)
            out[c] = lane_change_rate(shift, duration, pace, cars.lane_change_time[c] / duration)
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
        if cars.changing[c] and closed_ahead(cars.s[c], cars.lane_from[c], geometry, model):
            _, duration, pace = lane_change_pace(c, cars, drivers, geometry, model)
            if pace < 1.0:
                left = max(duration - cars.lane_change_time[c], MIN_SIGNAL_TIME)
                out[c] = (geometry.centre[cars.lane[c]] - cars.d[c]) / left


MIN_SIGNAL_TIME = 0.5
"""s: the least time over which :func:`signalled_rates` spreads what a merge has left."""

signalled_rates_specialised = Specialised(signalled_rates)
