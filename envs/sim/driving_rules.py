"""The traffic's driving rules, car by car: IDM behind a leader along a lane and MOBIL's choice
of a lane, with the geometry they measure in (gaps along a lane, the lane lists' look-ups, the
closures and ramps ahead) and the quintic of a lane change.

Each rule is a small compiled function of one car over the named groups of
:mod:`envs.sim.traffic_state`; :mod:`envs.sim.traffic_tick` runs them for every car in the phases
of a tick. The model itself is described in :mod:`envs.sim.traffic`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from envs.sim.primitives import idm_accel_scaled
from envs.sim.traffic_state import NO_RUNTIME, CarState, DriverParams, LaneGeometry, ModelConstants, Scratch

# --- numba helpers: geometry along a lane ---------------------------------------------------------

@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def grid_segment(s: float, grid_step: float, n: int) -> tuple[int, float]:
    """Grid interval [i*step, (i+1)*step) holding s in [0, L), and the fraction into it."""
    i = min(max(int(s / grid_step), 0), n - 1)
    return i, (s - i * grid_step) / grid_step


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def lane_gap(f: int, ld: int, lane_d: float, lane_total: float, cars: CarState, theta: np.ndarray) -> float:
    """Bumper-to-bumper metres along a lane from vehicle f forward to vehicle ld.

    ``theta`` holds θ(s) of every vehicle this tick, so the lane distance
    Δs + lane_d·Δθ needs no table look-up.
    """
    s = cars.s
    dist = s[ld] - s[f] + lane_d * (theta[ld] - theta[f])
    if s[ld] < s[f]:
        dist += lane_total
    return dist - 0.5 * (cars.length[f] + cars.length[ld])


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def pair_accel(f: int, ld: int, lane_d: float, lane_total: float, cars: CarState, drivers: DriverParams,
                model: ModelConstants, scratch: Scratch) -> float:
    """IDM acceleration of vehicle f behind vehicle ld in one lane (ld < 0 or ld == f: free road)."""
    if ld < 0 or ld == f:
        gap = np.inf
        dv = 0.0
    else:
        gap = lane_gap(f, ld, lane_d, lane_total, cars, scratch.theta)
        dv = cars.v[f] - cars.v[ld]
    return idm_accel_scaled(cars.v[f], drivers.desired_speed[f], drivers.time_headway[f], drivers.min_gap[f],
                            drivers.max_accel[f], scratch.two_root_ab[f], gap, dv, model.delta, model.max_decel)


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def count_before(row: np.ndarray, count: int, s: np.ndarray, x: float) -> int:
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


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def find_in_row(row: np.ndarray, count: int, s: np.ndarray, who: int) -> int:
    """Position of vehicle ``who`` in the s-sorted lane list ``row[:count]`` (-1 if absent)."""
    p = count_before(row, count, s, s[who])
    while p < count and s[row[p]] == s[who]:
        if row[p] == who:
            return p
        p += 1
    for q in range(count):  # ties resolved oddly: fall back to a scan
        if row[q] == who:
            return q
    return -1


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def next_in_row(row: np.ndarray, count: int, p: int) -> int:
    """The vehicle after position p (< count) of a lane list round the loop, -1 if p is alone
    (a comparison, not ``%``: no integer division per car)."""
    if count <= 1:
        return -1
    return row[p + 1] if p + 1 < count else row[0]


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def quintic_share(tau: float) -> float:
    """Share of the lateral move done at normalised time tau (zero speed/accel at both ends)."""
    return tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))


QUINTIC_PEAK_RATE = 1.875
"""The largest d/dtau of :func:`quintic_share` (at tau = 1/2)."""


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def quintic_share_rate(tau: float) -> float:
    """d/dtau of :func:`quintic_share`."""
    u = tau * (1.0 - tau)
    return 30.0 * u * u


# --- closures and ramps ahead ---------------------------------------------------------------------

@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def closure_gap(s: float, k: int, geometry: LaneGeometry) -> float:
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


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def closed_ahead(s: float, k: int, geometry: LaneGeometry, model: ModelConstants) -> bool:
    """Whether lane k is closed within ``closure_lookahead`` ahead of station s."""
    return closure_gap(s, k, geometry) <= model.closure_lookahead


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def metres_ahead(s: float, x: float, loop_length: float) -> float:
    """Metres along the reference line from station s forward to station x, in [0, L)."""
    ahead = x - s
    return ahead - loop_length * math.floor(ahead / loop_length)


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def ramp_uniform(seed: np.ndarray) -> float:
    """A draw in [0, 1) from the ramps' generator (splitmix64 on ``seed[0]``): part of the state, so
    a copy of the traffic draws what the original draws."""
    z = seed[0] + np.uint64(0x9E3779B97F4A7C15)
    seed[0] = z
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def on_deceleration_lane(i: int, cars: CarState, geometry: LaneGeometry) -> bool:
    """Whether car i wants to leave by an off-ramp and is alongside its deceleration lane."""
    j = cars.exit_wish[i]
    return j >= 0 and metres_ahead(cars.s[i], geometry.off_s[j], geometry.loop_length) <= geometry.off_length[j]


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def ramp_moves(i: int, cur: int, left_open: bool, right_open: bool, cars: CarState,
                geometry: LaneGeometry) -> tuple[bool, bool]:
    """Which of the adjacent lanes car i may move into where there are ramps: out of the ramp lane
    only leftwards, by the merge (a car in it that wants to leave stays); into it only a car that
    leaves by an off-ramp, alongside its deceleration lane."""
    ramp = geometry.ramp_lane
    if cur == ramp:
        return left_open and cars.exit_wish[i] < 0, False
    if cur + 1 == ramp:
        return left_open, on_deceleration_lane(i, cars, geometry)
    return left_open, right_open


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def exit_pull(i: int, cars: CarState, geometry: LaneGeometry, model: ModelConstants) -> float:
    """MOBIL's mandatory incentive [m/s²] of car i to move rightwards, towards the off-ramp it wants
    to leave by (``closure_bias`` from the ramp's approach point on; 0 without a wish)."""
    j = cars.exit_wish[i]
    if j < 0 or metres_ahead(cars.s[i], geometry.off_s[j], geometry.loop_length) > geometry.off_approach[j]:
        return 0.0
    return model.closure_bias


# --- MOBIL ----------------------------------------------------------------------------------------

@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def lane_offer(i: int, k: int, cars: CarState, drivers: DriverParams, geometry: LaneGeometry,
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
    m = count_before(row, cntk, s, s[i])
    new_leader = -1
    new_follower = -1
    if cntk > 0:  # the first vehicle at or after s[i] and the last one before it, round the loop
        new_leader = row[m] if m < cntk else row[0]
        new_follower = row[m - 1] if m > 0 else row[cntk - 1]
    # safety: positive gaps, and nobody brakes harder than allowed
    if new_leader >= 0:
        if lane_gap(i, new_leader, dk, tk, cars, theta) <= 0.0:
            return False, 0.0, 0.0, m
    a_self_new = pair_accel(i, new_leader, dk, tk, cars, drivers, model, scratch)
    if a_self_new < -model.safe_decel:
        return False, 0.0, 0.0, m
    gain_new_follower = 0.0
    if new_follower >= 0:
        if lane_gap(new_follower, i, dk, tk, cars, theta) <= 0.0:
            return False, 0.0, 0.0, m
        after = pair_accel(new_follower, i, dk, tk, cars, drivers, model, scratch)
        limit = model.ego_safe_decel if new_follower == ego else model.safe_decel
        if after < -limit:
            return False, 0.0, 0.0, m
        before = pair_accel(new_follower, new_leader, dk, tk, cars, drivers, model, scratch)
        gain_new_follower = after - before
    return True, a_self_new, gain_new_follower, m


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def what_leaving_costs(i: int, cars: CarState, drivers: DriverParams, geometry: LaneGeometry,
                        model: ModelConstants, scratch: Scratch) -> tuple[float, float]:
    """Car i's acceleration in its own lane, and what its old follower gains when it leaves (the
    same for both target lanes)."""
    cur = cars.lane[i]
    cnt = scratch.counts[cur]
    row = scratch.lists[cur]
    p = find_in_row(row, cnt, cars.s, i)
    old_leader = next_in_row(row, cnt, p)
    old_follower = -1
    if cnt > 1:
        old_follower = row[p - 1] if p > 0 else row[p - 1 + cnt]
    dc, tc = geometry.centre[cur], geometry.total[cur]
    a_self_old = pair_accel(i, old_leader, dc, tc, cars, drivers, model, scratch)
    gain_old_follower = 0.0
    if old_follower >= 0:
        before = pair_accel(old_follower, i, dc, tc, cars, drivers, model, scratch)
        after = pair_accel(old_follower, old_leader, dc, tc, cars, drivers, model, scratch)
        gain_old_follower = after - before
    return a_self_old, gain_old_follower


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def begin_change(i: int, cur: int, k: int, pos: int, cars: CarState, scratch: Scratch) -> None:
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


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def lane_leader(i: int, k: int, cars: CarState, scratch: Scratch) -> int:
    """The vehicle ahead of car i in lane k's list (i in it; -1: alone)."""
    row, cnt = scratch.lists[k], scratch.counts[k]
    return next_in_row(row, cnt, find_in_row(row, cnt, cars.s, i))


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def mandatory_incentive(i: int, cur: int, cars: CarState, geometry: LaneGeometry, model: ModelConstants) -> float:
    """MOBIL's mandatory term of car i's move out of lane ``cur``: ``closure_bias`` when that lane
    is closed ahead (a move into a lane closed ahead is never made)."""
    return model.closure_bias if closed_ahead(cars.s[i], cur, geometry, model) else 0.0


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def mobil_decision(i: int, cars: CarState, drivers: DriverParams, geometry: LaneGeometry,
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
        left_safe, left_self, left_follower, left_pos = lane_offer(i, left, cars, drivers, geometry, model,
                                                                    scratch)
    if 0 <= right < lanes:
        right_safe, right_self, right_follower, right_pos = lane_offer(i, right, cars, drivers, geometry,
                                                                        model, scratch)
    closures = geometry.closed_lane.shape[0] > 0  # (without, the incentives are the same bits as ever)
    if closures:  # nobody changes into a lane closed ahead
        left_open = not closed_ahead(cars.s[i], left, geometry, model)
        right_open = not closed_ahead(cars.s[i], right, geometry, model)
        if geometry.ramp_lane >= 0:
            left_open, right_open = ramp_moves(i, cur, left_open, right_open, cars, geometry)
        left_safe, right_safe = left_safe and left_open, right_safe and right_open
    if not (left_safe or right_safe):
        return False
    a_self_old, gain_old_follower = what_leaving_costs(i, cars, drivers, geometry, model, scratch)
    politeness = drivers.politeness[i]
    bias = drivers.keep_right_bias[i]  # 0 but for trucks (adding 0.0 changes no incentive, bit for bit)
    best_gain = model.threshold
    best_lane = -1
    best_pos = -1
    mandatory, pull = 0.0, 0.0
    if closures:
        mandatory = mandatory_incentive(i, cur, cars, geometry, model)
        if geometry.ramp_lane >= 0:
            pull = exit_pull(i, cars, geometry, model)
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
    begin_change(i, cur, best_lane, best_pos, cars, scratch)
    return True


# --- the lateral motion of a change ---------------------------------------------------------------

@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def lane_change_pace(c: int, cars: CarState, drivers: DriverParams, geometry: LaneGeometry,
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


@njit(cache=True, error_model="numpy", **NO_RUNTIME)
def lane_change_rate(shift: float, duration: float, pace: float, tau: float) -> float:
    """Lateral rate [m/s] at normalised time tau of a change (see :func:`lane_change_pace`)."""
    return shift * quintic_share_rate(tau) / duration * pace
