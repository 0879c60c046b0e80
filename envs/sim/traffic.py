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
  acceleration at both ends) over a per-car duration.
* Occupancy: a car occupies its lane, and while it changes lanes also the lane it came from; it
  is a leader / follower for cars in every lane it occupies, and it brakes for the nearer-acting
  of its leaders (the smaller IDM acceleration). The ego occupies every lane its footprint
  overlaps and is a leader / follower like any other car; the traffic never moves it.
  Decisions within a tick are sequential, so a car that starts a change is in its new lane for
  the next car's decision (two cars cannot claim one gap from both sides).

Geometry: ``s`` wraps at ``road.length``; a point at lateral offset d moving at true speed v has
``ds/dt = v / (1 + κ(s) d)``. Distances along lane k between two stations are exact integrals of
``1 + κ d_k`` from a table of the reference line's heading change θ(s) = ∫κ ds.

All randomness comes from the ``np.random.Generator`` passed in: same seed, same traffic, bit for
bit. Every number of the model lives in ``configs/traffic.yaml``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from envs.config import require
from envs.sim.primitives import idm_accel
from envs.sim.traffic_config import resolve_traffic_config  # noqa: F401  (re-exported)
from envs.units import MPH


# Indices into the packed vector of model constants handed to the kernel.
_P_DELTA = 0
_P_MAX_DECEL = 1
_P_THRESHOLD = 2
_P_SAFE_DECEL = 3
_P_EGO_SAFE_DECEL = 4
_P_DECISION_INTERVAL = 5
_P_COOLDOWN = 6
_P_MIN_SPEED = 7
_N_PARAMS = 8


# --- numba helpers: geometry along a lane ---------------------------------------------------------

@njit(cache=True, error_model="numpy", inline="always")
def _segment(s: float, grid_step: float, n: int) -> tuple[int, float]:
    """Grid interval [i*step, (i+1)*step) holding s in [0, L), and the fraction into it."""
    i = int(s / grid_step)
    if i >= n:
        i = n - 1
    elif i < 0:
        i = 0
    return i, (s - i * grid_step) / grid_step


@njit(cache=True, error_model="numpy", inline="always")
def _gap(f: int, ld: int, lane_d: float, lane_total: float, s: np.ndarray, theta: np.ndarray,
         length: np.ndarray) -> float:
    """Bumper-to-bumper metres along a lane from vehicle f forward to vehicle ld.

    ``theta`` holds θ(s) of every vehicle this tick, so the lane distance
    Δs + lane_d·Δθ needs no table look-up.
    """
    dist = s[ld] - s[f] + lane_d * (theta[ld] - theta[f])
    if s[ld] < s[f]:
        dist += lane_total
    return dist - 0.5 * (length[f] + length[ld])


@njit(cache=True, error_model="numpy", inline="always")
def _pair_accel(f: int, ld: int, lane_d: float, lane_total: float, s: np.ndarray, theta: np.ndarray,
                v: np.ndarray, length: np.ndarray, v0: np.ndarray, headway: np.ndarray, s0: np.ndarray,
                a_max: np.ndarray, b_comf: np.ndarray, delta: float, max_decel: float) -> float:
    """IDM acceleration of vehicle f behind vehicle ld in one lane (ld < 0 or ld == f: free road)."""
    if ld < 0 or ld == f:
        gap = np.inf
        dv = 0.0
    else:
        gap = _gap(f, ld, lane_d, lane_total, s, theta, length)
        dv = v[f] - v[ld]
    return idm_accel(v[f], v0[f], headway[f], s0[f], a_max[f], b_comf[f], gap, dv, delta, max_decel)


@njit(cache=True, error_model="numpy", inline="always")
def _bisect(row: np.ndarray, count: int, s: np.ndarray, x: float) -> int:
    """Number of vehicles in the s-sorted lane list ``row[:count]`` with s < x."""
    lo, hi = 0, count
    while lo < hi:
        mid = (lo + hi) >> 1
        if s[row[mid]] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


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
def _quintic(tau: float) -> float:
    """Share of the lateral move done at normalised time tau (zero speed/accel at both ends)."""
    return tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))


@njit(cache=True, error_model="numpy", inline="always")
def _quintic_rate(tau: float) -> float:
    """d/dtau of :func:`_quintic`."""
    u = tau * (1.0 - tau)
    return 30.0 * u * u


# --- the tick kernel ------------------------------------------------------------------------------

@njit(cache=True, error_model="numpy")
def _tick(dt: float, loop_length: float, lane_width: float, lane_d: np.ndarray, lane_total: np.ndarray,
          kappa_nodes: np.ndarray, theta_nodes: np.ndarray, grid_step: float, params: np.ndarray,
          s: np.ndarray, v: np.ndarray, length: np.ndarray, v0: np.ndarray, headway: np.ndarray,
          s0: np.ndarray, a_max: np.ndarray, b_comf: np.ndarray,
          d: np.ndarray, accel: np.ndarray, lane: np.ndarray, lane_from: np.ndarray,
          changing: np.ndarray, lc_time: np.ndarray, lc_duration: np.ndarray,
          cooldown_left: np.ndarray, next_decision: np.ndarray, politeness: np.ndarray,
          began: np.ndarray, ego_d: float, ego_width: float,
          order: np.ndarray, lists: np.ndarray, counts: np.ndarray) -> int:
    """Advance every traffic car by dt; return the number of lane changes begun.

    Vehicle arrays ``s, v, length, v0, headway, s0, a_max, b_comf`` have N+1 entries: index N is
    the ego (its s, v, length are set by the caller; its model is ``ego_model``). The others have
    N. ``order`` (N,) is kept sorted by s between ticks; ``lists`` (lanes, N+1) and ``counts``
    (lanes,) are scratch space for the s-sorted occupants of each lane.
    """
    n_cars = d.shape[0]
    ego = n_cars
    lanes = lists.shape[0]
    delta = params[_P_DELTA]
    max_decel = params[_P_MAX_DECEL]

    # 1. keep `order` sorted by s; it barely changes between ticks, so insertion sort is ~O(N)
    for j in range(1, n_cars):
        key = order[j]
        sk = s[key]
        m = j - 1
        while m >= 0 and s[order[m]] > sk:
            order[m + 1] = order[m]
            m -= 1
        order[m + 1] = key

    # θ(s) and κ(s) of every vehicle, looked up once per tick
    theta = np.empty(n_cars + 1)
    kappa = np.empty(n_cars)
    n_nodes = theta_nodes.shape[0] - 1
    for c in range(n_cars + 1):
        i, f = _segment(s[c], grid_step, n_nodes)
        theta[c] = theta_nodes[i] + f * (theta_nodes[i + 1] - theta_nodes[i])
        if c < n_cars:
            kappa[c] = kappa_nodes[i] + f * (kappa_nodes[i + 1] - kappa_nodes[i])

    # 2. per-lane occupant lists in s order: a changing car is in both lanes, the ego in every
    #    lane its footprint overlaps
    for k in range(lanes):
        counts[k] = 0
    ego_s = s[ego]
    half_reach = 0.5 * (lane_width + ego_width)
    ego_placed = False
    for j in range(n_cars + 1):
        c = order[j] if j < n_cars else ego
        if not ego_placed and (c == ego or s[c] >= ego_s):
            ego_placed = True
            for k in range(lanes):
                if abs(ego_d - lane_d[k]) < half_reach:
                    lists[k, counts[k]] = ego
                    counts[k] += 1
        if c == ego:
            break
        k = lane[c]
        lists[k, counts[k]] = c
        counts[k] += 1
        if changing[c] and lane_from[c] != k:
            k = lane_from[c]
            lists[k, counts[k]] = c
            counts[k] += 1

    # 3. MOBIL for the cars due this tick, one after another
    threshold = params[_P_THRESHOLD]
    safe_decel = params[_P_SAFE_DECEL]
    ego_safe_decel = params[_P_EGO_SAFE_DECEL]
    interval = params[_P_DECISION_INTERVAL]
    min_speed = params[_P_MIN_SPEED]
    began_count = 0
    for i in range(n_cars):
        began[i] = False
        next_decision[i] -= dt
        if next_decision[i] > 0.0:
            continue
        next_decision[i] += interval
        if changing[i] or cooldown_left[i] > 0.0 or v[i] < min_speed:
            continue
        cur = lane[i]
        cnt = counts[cur]
        p = _find(lists[cur], cnt, s, i)
        old_leader = -1
        old_follower = -1
        if cnt > 1:
            old_leader = lists[cur, (p + 1) % cnt]
            old_follower = lists[cur, (p - 1 + cnt) % cnt]
        dc, tc = lane_d[cur], lane_total[cur]
        a_self_old = _pair_accel(i, old_leader, dc, tc, s, theta, v, length, v0, headway, s0, a_max,
                                 b_comf, delta, max_decel)
        # what the old follower gains when i leaves (the same for both target lanes)
        gain_old_follower = 0.0
        if old_follower >= 0:
            before = _pair_accel(old_follower, i, dc, tc, s, theta, v, length, v0, headway, s0,
                                 a_max, b_comf, delta, max_decel)
            after = _pair_accel(old_follower, old_leader, dc, tc, s, theta, v, length, v0, headway,
                                s0, a_max, b_comf, delta, max_decel)
            gain_old_follower = after - before

        best_gain = threshold
        best_lane = -1
        best_pos = -1
        for side in range(2):
            k = cur - 1 if side == 0 else cur + 1
            if k < 0 or k >= lanes:
                continue
            dk, tk = lane_d[k], lane_total[k]
            cntk = counts[k]
            m = _bisect(lists[k], cntk, s, s[i])
            new_leader = -1
            new_follower = -1
            if cntk > 0:
                new_leader = lists[k, m % cntk]
                new_follower = lists[k, (m - 1 + cntk) % cntk]
            # safety: positive gaps, and nobody brakes harder than allowed
            if new_leader >= 0:
                if _gap(i, new_leader, dk, tk, s, theta, length) <= 0.0:
                    continue
            a_self_new = _pair_accel(i, new_leader, dk, tk, s, theta, v, length, v0, headway, s0, a_max,
                                     b_comf, delta, max_decel)
            if a_self_new < -safe_decel:
                continue
            gain_new_follower = 0.0
            if new_follower >= 0:
                if _gap(new_follower, i, dk, tk, s, theta, length) <= 0.0:
                    continue
                after = _pair_accel(new_follower, i, dk, tk, s, theta, v, length, v0, headway, s0,
                                    a_max, b_comf, delta, max_decel)
                limit = ego_safe_decel if new_follower == ego else safe_decel
                if after < -limit:
                    continue
                before = _pair_accel(new_follower, new_leader, dk, tk, s, theta, v, length, v0, headway,
                                     s0, a_max, b_comf, delta, max_decel)
                gain_new_follower = after - before
            # incentive
            gain = a_self_new - a_self_old + politeness[i] * (gain_new_follower + gain_old_follower)
            if gain > best_gain:
                best_gain = gain
                best_lane = k
                best_pos = m

        if best_lane >= 0:
            # begin the change; from now on i occupies both lanes (also for later decisions)
            k = best_lane
            for q in range(counts[k], best_pos, -1):
                lists[k, q] = lists[k, q - 1]
            lists[k, best_pos] = i
            counts[k] += 1
            lane_from[i] = cur
            lane[i] = k
            changing[i] = True
            lc_time[i] = 0.0
            began[i] = True
            began_count += 1

    # 4. IDM for every car: the smallest acceleration over the leaders of the lanes it occupies
    for i in range(n_cars):
        accel[i] = np.inf
    for k in range(lanes):
        cnt = counts[k]
        dk, tk = lane_d[k], lane_total[k]
        for p in range(cnt):
            c = lists[k, p]
            if c == ego:
                continue
            leader = lists[k, (p + 1) % cnt] if cnt > 1 else -1
            acc = _pair_accel(c, leader, dk, tk, s, theta, v, length, v0, headway, s0, a_max,
                              b_comf, delta, max_decel)
            if acc < accel[c]:
                accel[c] = acc

    # 5. integrate: speed (never backwards), station along the car's offset, lateral quintic
    cooldown = params[_P_COOLDOWN]
    for c in range(n_cars):
        a = accel[c]
        vc = v[c]
        v_new = vc + a * dt
        if v_new < 0.0:
            dist = vc * vc / (-2.0 * a)  # stops within the tick
            v_new = 0.0
        else:
            dist = 0.5 * (vc + v_new) * dt
        sc = s[c] + dist / (1.0 + kappa[c] * d[c])
        if sc >= loop_length:
            sc -= loop_length
        s[c] = sc
        v[c] = v_new
        if changing[c]:
            lc_time[c] += dt
            tau = lc_time[c] / lc_duration[c]
            if tau >= 1.0:
                d[c] = lane_d[lane[c]]
                changing[c] = False
                lane_from[c] = lane[c]
                lc_time[c] = 0.0
                cooldown_left[c] = cooldown
            else:
                d0 = lane_d[lane_from[c]]
                d[c] = d0 + (lane_d[lane[c]] - d0) * _quintic(tau)
        elif cooldown_left[c] > 0.0:
            cooldown_left[c] -= dt
    return began_count


@njit(cache=True, error_model="numpy")
def _lateral_rate(d_dot: np.ndarray, changing: np.ndarray, lane: np.ndarray, lane_from: np.ndarray,
                  lc_time: np.ndarray, lc_duration: np.ndarray, lane_d: np.ndarray) -> None:
    """dd/dt of every car (zero unless it is changing lanes)."""
    for c in range(d_dot.shape[0]):
        if changing[c]:
            tau = lc_time[c] / lc_duration[c]
            d_dot[c] = (lane_d[lane[c]] - lane_d[lane_from[c]]) * _quintic_rate(tau) / lc_duration[c]
        else:
            d_dot[c] = 0.0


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


class Traffic:
    """The other cars: arrays of shape (N,) moved one tick at a time by :meth:`step`.

    Public arrays (float64 unless noted; views, do not rebind them):
    ``s`` station [m, in [0, L)], ``d`` lateral offset [m], ``v`` true speed along the lane [m/s],
    ``a`` last acceleration [m/s²], ``lane`` (int64: the lane it is in or heading to),
    ``lane_from`` (int64: the lane it is leaving; equals ``lane`` unless changing), ``changing``
    (bool), ``began_change`` (bool: began a change during the last step), ``length``, ``width``
    [m], the driver ``desired_speed`` [m/s], ``time_headway`` [s], ``min_gap`` [m], ``max_accel``,
    ``comfort_decel`` [m/s²], ``politeness``, ``assertive`` (bool), and the lane-change state
    ``lane_change_time`` (elapsed) / ``lane_change_duration`` [s], ``cooldown_left`` [s] and
    ``next_decision`` [s until the car next considers a change].
    """

    def __init__(self, road, config: dict, rng: np.random.Generator, ego_s: float, ego_lane: int,
                 clear_behind: float = 120.0, clear_ahead: float = 30.0, ego_speed: float = 0.0):
        self.road = road
        self.config = config
        self.loop_length = float(road.length)
        self.lanes = int(road.lanes)
        self.lane_width = float(road.lane_width)
        n = int(config["vehicles_count"])
        drv, mob, idm, ego_model = config["drivers"], config["mobil"], config["idm"], config["ego_model"]
        require(0 <= ego_lane < self.lanes, "ego_lane", f"must be in [0, {self.lanes}), got {ego_lane!r}")
        require(clear_behind >= 0 and clear_ahead >= 0, "clear_zone",
                f"must be >= 0, got behind={clear_behind!r}, ahead={clear_ahead!r}")
        require(drv["width"][1] < self.lane_width, "traffic.drivers.width",
                f"must stay below the lane width {self.lane_width}, got {drv['width']!r}")
        straddle = mob["duration"][1] * _straddle_fraction(drv["width"][1], self.lane_width)
        require(straddle <= mob["max_straddle_time"], "traffic.mobil.duration",
                f"a {mob['duration'][1]} s change keeps a {drv['width'][1]} m car across the line "
                f"{straddle:.2f} s, above mobil.max_straddle_time")

        self._build_tables()
        self.lane_centres = (np.arange(self.lanes) + 0.5) * self.lane_width
        self._params = np.zeros(_N_PARAMS)
        self._params[_P_DELTA] = idm["delta"]
        self._params[_P_MAX_DECEL] = idm["max_decel"]
        self._params[_P_THRESHOLD] = mob["threshold"]
        self._params[_P_SAFE_DECEL] = mob["safe_decel"]
        self._params[_P_EGO_SAFE_DECEL] = mob["ego_safe_decel"]
        self._params[_P_DECISION_INTERVAL] = mob["decision_interval"]
        self._params[_P_COOLDOWN] = mob["cooldown"]
        self._params[_P_MIN_SPEED] = mob["min_speed"]

        # Arrays the kernel reads for the ego too get one extra slot (index n = the ego); the
        # public names are views of the first n.
        def ext(value: float) -> np.ndarray:
            out = np.empty(n + 1)
            out[n] = value
            return out
        self._s, self._v, self._length = ext(0.0), ext(0.0), ext(0.0)
        self._v0 = ext(ego_model["desired_speed_mph"] * MPH)
        self._headway = ext(ego_model["time_headway"])
        self._s0 = ext(ego_model["min_gap"])
        self._a_max = ext(ego_model["max_accel"])
        self._b_comf = ext(ego_model["comfort_decel"])
        self.s, self.v, self.length = self._s[:n], self._v[:n], self._length[:n]
        self.desired_speed, self.time_headway, self.min_gap = self._v0[:n], self._headway[:n], self._s0[:n]
        self.max_accel, self.comfort_decel = self._a_max[:n], self._b_comf[:n]

        # Drivers (a fixed sequence of draws, so a seed gives the same cars bit for bit).
        def draw(pair) -> np.ndarray:
            return rng.uniform(pair[0], pair[1], n)
        self.assertive = rng.random(n) < drv["assertive_share"]
        self.desired_speed[:] = draw(drv["desired_speed_mph"]) * MPH
        self.time_headway[:] = np.where(self.assertive, draw(drv["assertive"]["time_headway"]),
                                        draw(drv["time_headway"]))
        self.politeness = np.where(self.assertive, draw(drv["assertive"]["politeness"]),
                                   draw(drv["politeness"]))
        self.min_gap[:] = draw(drv["min_gap"])
        self.max_accel[:] = draw(drv["max_accel"])
        self.comfort_decel[:] = draw(drv["comfort_decel"])
        self.length[:] = draw(drv["length"])
        self.width = draw(drv["width"])
        self.lane_change_duration = draw(mob["duration"])
        self.next_decision = rng.uniform(0.0, mob["decision_interval"], n)  # staggered decisions

        self.d = np.empty(n)
        self.a = np.zeros(n)
        self.lane = np.empty(n, dtype=np.int64)
        self.lane_from = np.empty(n, dtype=np.int64)
        self.changing = np.zeros(n, dtype=bool)
        self.began_change = np.zeros(n, dtype=bool)
        self.lane_change_time = np.zeros(n)
        self.cooldown_left = np.zeros(n)
        self._lane_changes = 0
        self._place(rng, float(ego_s) % self.loop_length, int(ego_lane), float(clear_behind),
                    float(clear_ahead), float(ego_speed))

        self._order = np.argsort(self.s, kind="stable").astype(np.int64)
        self._lists = np.empty((self.lanes, n + 1), dtype=np.int64)
        self._counts = np.zeros(self.lanes, dtype=np.int64)
        self._d_dot = np.zeros(n)

    # -- set-up ------------------------------------------------------------------------------------

    def _build_tables(self) -> None:
        """Curvature and heading-change θ = ∫κ ds at the grid nodes, node n closing the loop."""
        kappa = np.asarray(self.road.kappa_grid, dtype=np.float64)
        m = kappa.shape[0]
        self._grid_step = self.loop_length / m  # the grid covers the loop exactly
        require(abs(self._grid_step - float(self.road.grid_step)) <= 1e-6 * self._grid_step, "road.grid_step",
                f"kappa_grid of {m} samples at {self.road.grid_step} m does not cover {self.loop_length} m")
        self._kappa_nodes = np.append(kappa, kappa[0])
        self._theta_nodes = np.concatenate(
            [[0.0], np.cumsum(0.5 * (self._kappa_nodes[1:] + self._kappa_nodes[:-1]) * self._grid_step)])
        centres = (np.arange(self.lanes) + 0.5) * self.lane_width
        require(bool(np.all(1.0 + np.outer(centres, kappa) > 0.0)), "road",
                "a lane centre lies beyond a centre of curvature (1 + kappa*d <= 0)")
        self._lane_total = self.loop_length + centres * self._theta_nodes[-1]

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
        min_gap, jitter, adjacent = place["min_gap"], place["jitter"], place["adjacent_clear"]
        zones = np.array([(clear_behind, clear_ahead) if k == ego_lane else (adjacent, adjacent)
                          for k in range(self.lanes)])
        room = self._lane_total - zones.sum(axis=1)
        require(bool(np.all(room > 0.0)), "clear_zone", "the ego's clear zone is longer than the loop")

        # cars per lane in proportion to room (largest remainder; no randomness needed)
        share = n * room / room.sum()
        per_lane = np.floor(share).astype(np.int64)
        rest = n - int(per_lane.sum())
        per_lane[np.argsort(-(share - per_lane), kind="stable")[:rest]] += 1

        first = 0
        for k in range(self.lanes):
            cars = np.arange(first, first + per_lane[k])
            first += per_lane[k]
            self.lane[cars] = k
            if cars.size == 0:
                continue
            lengths = self.length[cars]
            spare = room[k] - lengths.sum() - (cars.size - 1) * min_gap
            require(spare >= 0.0, "vehicles_count",
                    f"{n} cars do not fit round the loop outside the ego's clear zone")
            weights = rng.uniform(1.0 - jitter, 1.0 + jitter, cars.size + 1)
            shares = spare * weights / weights.sum()
            gaps_between = min_gap + shares[1:-1]
            rear = shares[0] + np.concatenate([[0.0], np.cumsum(lengths[:-1] + gaps_between)])
            centre = rear + 0.5 * lengths
            # from metres past the zone's front edge to stations on the reference line
            lane_d = self.lane_centres[k]
            nodes_s = np.arange(self._theta_nodes.size) * self._grid_step
            nodes_pos = nodes_s + lane_d * self._theta_nodes
            ego_pos = float(np.interp(ego_s, nodes_s, nodes_pos))
            pos = np.mod(ego_pos + zones[k, 1] + centre, self._lane_total[k])
            self.s[cars] = np.mod(np.interp(pos, nodes_pos, nodes_s), self.loop_length)
            # gap to the next car; the last one's leader is the ego (its lane) or the first car
            gap = np.empty(cars.size)
            gap[:-1] = gaps_between
            if k == ego_lane:
                gap[-1] = shares[-1] + zones[k, 0]
            else:
                gap[-1] = shares[-1] + zones[k].sum() + shares[0]
            leader = np.arange(1, cars.size + 1)
            leader[-1] = -1 if k == ego_lane else 0
            self.v[cars] = _start_speeds(gap, leader, ego_speed, self.desired_speed[cars],
                                         self.time_headway[cars], self.min_gap[cars], self.max_accel[cars],
                                         self.comfort_decel[cars], idm["delta"], idm["max_decel"],
                                         place["start_decel"])
        self.lane_from[:] = self.lane
        self.d[:] = self.lane_centres[self.lane]

    # -- stepping ----------------------------------------------------------------------------------

    def step(self, dt: float, ego_s: float, ego_d: float, ego_v: float, ego_length: float,
             ego_width: float) -> None:
        """Advance the traffic by ``dt`` seconds around an ego at (s, d) moving at ``ego_v``.

        The ego is a leader / follower in every lane its footprint overlaps; it is not moved.
        """
        if not dt > 0.0:
            raise ValueError(f"dt: must be > 0, got {dt!r}")
        n = self.count
        self._s[n] = float(ego_s) % self.loop_length
        self._v[n] = float(ego_v)
        self._length[n] = float(ego_length)
        self._lane_changes += _tick(float(dt), self.loop_length, *self.kernel_arguments(), float(ego_d),
                                    float(ego_width), self._order, self._lists, self._counts)

    def kernel_arguments(self) -> tuple:
        """The arrays of ``_tick`` from ``lane_width`` to ``began``, for callers that run the
        tick kernel inside their own compiled loop (the world)."""
        return (self.lane_width, self.lane_centres, self._lane_total, self._kappa_nodes, self._theta_nodes,
                self._grid_step, self._params, self._s, self._v, self._length, self._v0, self._headway,
                self._s0, self._a_max, self._b_comf, self.d, self.a, self.lane, self.lane_from,
                self.changing, self.lane_change_time, self.lane_change_duration, self.cooldown_left,
                self.next_decision, self.politeness, self.began_change)

    # -- read-outs ---------------------------------------------------------------------------------

    @property
    def count(self) -> int:
        """Number of traffic cars N."""
        return int(self.d.shape[0])

    @property
    def lane_change_count(self) -> int:
        """Lane changes begun since reset."""
        return self._lane_changes

    def d_dot(self) -> np.ndarray:
        """Lateral velocity dd/dt [m/s] of every car (positive towards larger d, i.e. rightwards)."""
        _lateral_rate(self._d_dot, self.changing, self.lane, self.lane_from, self.lane_change_time,
                      self.lane_change_duration, self.lane_centres)
        return self._d_dot.copy()

    def heading_offset(self) -> np.ndarray:
        """Yaw of each car relative to the road tangent at its (s, d) [rad], counter-clockwise positive.

        ``atan(dd/dσ)`` with σ the distance along the car's offset line, negated because d grows to
        the right: a car moving rightwards points clockwise of the tangent. The map yaw is
        ``road.heading(s) + heading_offset()``. A stopped car mid-change points sideways.
        """
        return -np.arctan2(self.d_dot(), self.v)

    def lane_distance(self, lane, s_from, s_to) -> np.ndarray:
        """Metres along lane ``lane``'s centre from station ``s_from`` forward to ``s_to`` (wraps)."""
        lane_d = self.lane_centres[np.asarray(lane)]
        nodes_s = np.arange(self._theta_nodes.size) * self._grid_step
        s_from = np.mod(np.asarray(s_from, dtype=np.float64), self.loop_length)
        s_to = np.mod(np.asarray(s_to, dtype=np.float64), self.loop_length)
        pos_from = s_from + lane_d * np.interp(s_from, nodes_s, self._theta_nodes)
        pos_to = s_to + lane_d * np.interp(s_to, nodes_s, self._theta_nodes)
        return pos_to - pos_from + np.where(s_to < s_from, self._lane_total[np.asarray(lane)], 0.0)
