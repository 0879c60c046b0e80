"""The executor: one behaviour in, jerk-minimising committed points out, for every agent alike.

Each plan follows the design's algorithm flow:

1. *Stitch with latency.* The world keeps moving while the planner thinks, so the first
   ``latency_ticks`` points of the previous path are kept and the new trajectory starts from the
   saved state (s, ṡ, s̈, d, ḋ, d̈) of the last kept point: every joint is smooth to the jerk.
2. *Predict* the nearby traffic to the moment the new trajectory starts.
3. *Candidates* around the behaviour's goal ("perturbed goals"): lateral quintics to the target
   lane centre over several manoeuvre times, times longitudinal quartics (velocity keeping at
   speeds around the target) and quintics (following the leader at a time gap), all as arrays.
4. *Cost* in Werling's form: jerk integral, manoeuvre time, speed deviation and closeness to the
   leader. The safety filter vets every candidate against the predicted traffic; the cheapest
   safe ones are then checked, in order of cost, against the hard limits on the map points they
   would drive (per tick, curvature included, joined to the points already driven), and the
   first that passes, and passes the simulator's smoothed limits, is committed.
5. *Fall back* when the requested behaviour has no safe, legal candidate: ACC, then a
   jerk-limited emergency stop; the reason is reported.

Inside a decision period the executor replans every ``replan_period`` to keep following its
leader; a lane change, once begun, is carried through unless the filter has to abort it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from envs.planning import jmt
from envs.planning.jmt import jerk_integral, quartic_row, quintic_row
from envs.planning.behaviour import Behaviour, Goal
from envs.planning.safety import vet_candidates
from envs.sim.primitives import held_position_velocity
from envs.sim.world import World
from envs.units import MPH



@njit(cache=True, error_model="numpy")
def _shortfall(c, T, times, lead_s, lead_v, lead_half, follow_min_gap, follow_headway):
    """Σ over the sample times of (wanted gap − gap)² where the gap to the leader is short."""
    total = 0.0
    for t in times:
        s, v = held_position_velocity(c, T, t)
        gap = lead_s + lead_v * t - lead_half - s
        want = follow_min_gap + follow_headway * v
        if gap < want:
            total += (want - gap) * (want - gap)
    return total


@njit(cache=True, error_model="numpy")
def _build_candidates(start, d_goal, lat_T, long_T, offsets, target, cap, lead_s, lead_v, lead_half,
                      follow_min_gap, follow_headway, w_jerk, w_time, w_speed, w_gap, times):
    """Every pairing of a longitudinal and a lateral polynomial, with its Werling cost.

    Longitudinal: quartics to ``target`` + each offset (capped to [0, cap]) for each time, and,
    with a leader (``lead_v`` >= 0), quintics that end ``follow_min_gap + follow_headway·v`` behind
    its predicted position at its speed. Lateral: quintics to the goal lane centre at rest.
    Cost = w_jerk·(∫j_s² + ∫j_d²) + w_time·(T_s + T_d) + w_speed·(v_end − target)²
         + w_gap·Σ (wanted gap − gap)² over the sample times where the leader is nearer than wanted.
    """
    n_long = long_T.shape[0] * (offsets.shape[0] + 1)
    cs_long = np.empty((n_long, 6))
    T_long = np.empty(n_long)
    cost_long = np.empty(n_long)
    m = 0
    for T in long_T:
        for off in offsets:
            v_end = min(max(target + off, 0.0), cap)
            quartic_row(start[0], start[1], start[2], v_end, 0.0, T, cs_long[m])
            T_long[m] = T
            cost_long[m] = w_jerk * jerk_integral(cs_long[m], T) + w_speed * (v_end - target) ** 2
            m += 1
    if lead_v >= 0.0:
        for T in long_T:
            s_target = lead_s + lead_v * T - lead_half - (follow_min_gap + follow_headway * lead_v)
            if s_target > start[0]:
                quintic_row(start[0], start[1], start[2], s_target, lead_v, 0.0, T, cs_long[m])
                T_long[m] = T
                cost_long[m] = w_jerk * jerk_integral(cs_long[m], T) + w_speed * (lead_v - target) ** 2
                m += 1
        for i in range(m):  # closeness to the leader, for every longitudinal candidate
            cost_long[i] += w_gap * _shortfall(cs_long[i], T_long[i], times, lead_s, lead_v, lead_half,
                                               follow_min_gap, follow_headway)
    n_lat = lat_T.shape[0]
    cd_lat = np.empty((n_lat, 6))
    cost_lat = np.empty(n_lat)
    for j in range(n_lat):
        quintic_row(start[3], start[4], start[5], d_goal, 0.0, 0.0, lat_T[j], cd_lat[j])
        cost_lat[j] = w_jerk * jerk_integral(cd_lat[j], lat_T[j])
    K = m * n_lat
    cs = np.empty((K, 6))
    cd = np.empty((K, 6))
    T_s = np.empty(K)
    T_d = np.empty(K)
    cost = np.empty(K)
    k = 0
    for i in range(m):
        for j in range(n_lat):
            cs[k] = cs_long[i]
            cd[k] = cd_lat[j]
            T_s[k] = T_long[i]
            T_d[k] = lat_T[j]
            cost[k] = cost_long[i] + cost_lat[j] + w_time * (T_long[i] + lat_T[j])
            k += 1
    return cs, cd, T_s, T_d, cost


@dataclass
class Outcome:
    """What the executor did with a requested behaviour."""

    executed: Behaviour
    overridden: bool
    reason: str | None


class Executor:
    """Turns behaviours into committed points for a :class:`World`."""

    def __init__(self, world: World, config: dict) -> None:
        self.world = world
        self.road = world.road
        self.config = config
        ex, sf, lim = config["executor"], config["safety"], config["limits"]
        self.ex, self.sf = ex, sf
        self.dt = world.dt
        self.v_limit = float(config["road"]["speed_limit_mph"]) * MPH
        self.max_accel, self.max_jerk = float(lim["max_accel"]), float(lim["max_jerk"])
        self.smoothed_accel, self.smoothed_jerk = float(lim["smoothed_accel"]), float(lim["smoothed_jerk"])
        self.d_min, self.d_max = float(lim["road_d_min"]), float(lim["road_d_max"])
        # a margin under the straddle limit, so that the fallbacks still have room
        self.max_straddle_ticks = int((lim["straddle_time"] - ex["straddle_margin"]) / world.dt)
        self.latency = int(config["latency_ticks"])
        self.replan_ticks = max(int(round(ex["replan_period"] / self.dt)), 1)
        self.horizon_ticks = int(round(ex["horizon"] / self.dt))
        self.safety_filter = bool(config["safety_filter"])
        self.vet_times = np.arange(0.0, ex["horizon"] + 1e-9, sf["sample_period"])
        self.road_cx, self.road_cy, self.road_step = jmt.road_arrays(self.road)
        self._keep_T = np.asarray(ex["keep_times"], dtype=np.float64)
        self._change_T = np.asarray(ex["change_times"], dtype=np.float64)
        self._long_T = np.asarray(ex["longitudinal_times"], dtype=np.float64)
        self._offsets = np.asarray(ex["speed_offsets"], dtype=np.float64)

        # Frenet kinematics of the committed points: row i is executed at world tick tick0 + i.
        # Row 0 is the point the ego is on now (the initial state at reset).
        s0 = world.s
        sd0 = world.speed / (1.0 + float(self.road.curvature(s0)) * world.d)
        self._plan = np.array([[s0, sd0, 0.0, world.d, 0.0, 0.0]])
        self._tick0 = world.ticks
        self.lane_change: tuple[int, int, Behaviour] | None = None  # (from lane, to lane, behaviour)
        # the lane ACC keeps: sticky, so that a car near a lane line does not flip between lanes
        self.home_lane = int(self.road.lane_of(world.d))
        self.goal: Goal | None = None
        self.plans = 0
        self.candidates_checked = 0
        self._last_plan_tick = world.ticks
        self.watch_range = float(ex["watch_range"])

    # --- when to plan -------------------------------------------------------------------------

    @property
    def goal_lane(self) -> int:
        """The lane the ego is heading for (watched for cut-ins between plans)."""
        return self.goal.lane if self.goal is not None else self.lane

    def ticks_to_replan(self) -> int:
        """Ticks until the next scheduled replan."""
        return max(self.replan_ticks - (self.world.ticks - self._last_plan_tick), 1)

    def wants_replan(self, events) -> bool:
        """Replan on schedule, or at once when a car cuts in or the leader brakes hard."""
        return events.triggered or self.world.ticks - self._last_plan_tick >= self.replan_ticks

    # --- state ------------------------------------------------------------------------------

    def current_state(self) -> np.ndarray:
        """(s, ṡ, s̈, d, ḋ, d̈) of the point the ego is on."""
        return self._plan[self.world.ticks - self._tick0]

    @property
    def lane(self) -> int:
        """The lane the ego keeps (its home lane; during a lane change, the one it left)."""
        return self.home_lane

    @property
    def in_manoeuvre(self) -> bool:
        return self.lane_change is not None

    def _update_manoeuvre(self) -> None:
        """Mark a lane change complete once the ego has settled in the target lane."""
        if self.lane_change is None:
            return
        _, target, _ = self.lane_change
        state = self.current_state()
        if abs(state[3] - float(self.road.lane_center(target))) < self.ex["lane_done"] and abs(state[4]) < 0.2:
            self.lane_change = None
            self.home_lane = target

    def _abandon_lane_change(self) -> None:
        """Give up a lane change in progress: the home lane stays the one it left."""
        if self.lane_change is not None:
            self.home_lane = self.lane_change[0]
            self.lane_change = None

    # --- goals --------------------------------------------------------------------------------

    def goal_for(self, behaviour: Behaviour, scene) -> Goal:
        """The lane and speed a behaviour aims for, given the scene."""
        if behaviour == Behaviour.ACC:
            lane = self.lane_change[1] if self.lane_change else self.lane
            return Goal(behaviour, lane, self.v_limit)
        target = self.lane + behaviour.lane_shift if self.lane_change is None else self.lane_change[1]
        if not behaviour.accelerating:
            return Goal(behaviour, target, self.world.speed, keep_speed=True)
        leader = scene.leader.get(behaviour.lane_shift) if scene is not None else None
        speed = self.v_limit
        if leader is not None and leader.gap < 60.0 + 2.0 * self.world.speed:
            # the design's acceleration lane change: end at the target lane leader's speed, or the limit
            speed = min(self.v_limit, max(leader.speed + self.ex["accel_speed_margin"], self.world.speed))
        return Goal(behaviour, target, speed)

    def lane_available(self, shift: int) -> bool:
        return 0 <= self.lane + shift < self.road.lanes

    # --- one decision -----------------------------------------------------------------------

    def execute(self, behaviour: Behaviour, scene) -> Outcome:
        """Plan for a newly requested behaviour (the start of a decision period)."""
        self._update_manoeuvre()
        reason = None
        if self.lane_change is not None:
            # mid-manoeuvre: carried through; a new lane change request is not taken
            ongoing = self.lane_change[2]
            if behaviour.is_lane_change and behaviour != ongoing:
                reason = f"mid-manoeuvre: the lane change to lane {self.lane_change[1]} is carried through"
            behaviour = ongoing
        elif behaviour.is_lane_change and not self.lane_available(behaviour.lane_shift):
            side = "left" if behaviour.lane_shift < 0 else "right"
            reason = f"no lane to the {side}"
            behaviour = Behaviour.ACC
        requested_reason = reason
        executed, fallback_reason = self._plan_with_fallback(behaviour, scene)
        reason = fallback_reason or requested_reason
        return Outcome(executed, reason is not None, reason)

    def replan(self, scene) -> Outcome | None:
        """Replan inside a decision period for the behaviour in force (None if nothing to do)."""
        if self.goal is None:
            return None
        self._update_manoeuvre()
        behaviour = self.lane_change[2] if self.lane_change else Behaviour.ACC
        if self.goal.behaviour.is_lane_change and self.lane_change is None:
            behaviour = Behaviour.ACC  # the change is complete: keep the new lane
        # the goal set at the decision stands (its target speed came from that scene)
        goal = self.goal if self.goal.behaviour == behaviour and self.goal.lane == self._goal_lane(behaviour) else None
        executed, reason = self._plan_with_fallback(behaviour, scene, goal)
        return Outcome(executed, reason is not None, reason)

    def _goal_lane(self, behaviour: Behaviour) -> int:
        if self.lane_change is not None:
            return self.lane_change[1]
        return self.lane + behaviour.lane_shift

    def _plan_with_fallback(self, behaviour: Behaviour, scene, goal: Goal | None = None) -> tuple[Behaviour, str | None]:
        goal = goal or self.goal_for(behaviour, scene)
        if self._search(goal):
            if behaviour.is_lane_change and self.lane_change is None:
                self.lane_change = (self.lane, goal.lane, behaviour)
            return behaviour, None
        name = behaviour.name
        if behaviour.is_lane_change:
            # abort the change (back to the lane it left) or refuse it (stay): ACC in the home lane
            aborted = self.lane_change is not None
            self._abandon_lane_change()
            acc = Goal(Behaviour.ACC, self.lane, self.v_limit)
            if self._search(acc):
                return Behaviour.ACC, f"{'aborted' if aborted else 'refused'} {name}: no safe trajectory"
        # a car cut in close ahead: keep to the lane and open the gap again, vetting for
        # collisions only (the time-gap rule is what cannot be met right now)
        acc = Goal(Behaviour.ACC, self.lane, self.v_limit)
        if self._search(acc, tiv_min=0.0):
            return Behaviour.ACC, f"ACC below the {self.sf['tiv_min']} s time gap: no safe trajectory for {name}"
        if self._emergency():
            return Behaviour.ACC, f"emergency stop: no safe trajectory for {name}"
        return Behaviour.ACC, f"kept the previous path: no legal trajectory for {name}"

    # --- planning -----------------------------------------------------------------------------

    def _stitch(self) -> tuple[int, np.ndarray, np.ndarray]:
        """(points kept, start state, the three map points before the new trajectory)."""
        world = self.world
        keep = min(self.latency, world.remaining)
        start = self._plan[world.ticks + keep - self._tick0]
        before = np.vstack([world.executed_xy(3), world.pending()[:keep, :2]])[-3:]
        return keep, start, before

    def _speed_cap(self, s: float, sd: float, d_values: np.ndarray) -> np.ndarray:
        """ṡ that keeps the Cartesian speed ṡ·(1 + κ·d) under the limit over the road ahead."""
        ahead = s + np.linspace(0.0, max(sd, 5.0) * self.ex["horizon"] + 10.0, 24)
        kappa = self.road.curvature(ahead)
        factor = np.max(1.0 + kappa[:, None] * d_values[None, :])
        return (self.v_limit - self.ex["speed_margin"]) / factor

    def _nearby(self, start: np.ndarray, t_start: float):
        """The cars within range, predicted to the start of the new trajectory."""
        tr = self.world.traffic
        ds = self.road.ds(tr.s, self.world.s)
        near = np.flatnonzero(np.abs(ds) < self.sf["range"])
        d_dot = tr.d_dot()[near]
        kappa = self.road.curvature(tr.s[near])
        s_dot = tr.v[near] / (1.0 + kappa * tr.d[near])
        goal_d = self.road.lane_center(tr.lane[near])
        car_s = start[0] + self.road.ds(tr.s[near], start[0] % self.road.length) + s_dot * t_start
        car_d = tr.d[near] + d_dot * t_start
        car_d = np.where(d_dot > 0, np.minimum(car_d, goal_d), np.where(d_dot < 0, np.maximum(car_d, goal_d), car_d))
        return near, car_s, car_d, s_dot, d_dot, goal_d

    def _candidates(self, goal: Goal, start: np.ndarray, car_s, car_d, s_dot, near):
        """Coefficient arrays of every (longitudinal × lateral) candidate, and their base cost."""
        ex, road = self.ex, self.road
        s, sd = start[0], start[1]
        d_goal = float(road.lane_center(goal.lane))
        cap = self._speed_cap(s, sd, np.array([start[3], d_goal]))
        target = min(sd if goal.keep_speed else goal.target_speed, cap)
        # the goal lane's leader, if any, to follow at the time gap
        in_lane = np.abs(car_d - d_goal) < 0.5 * road.lane_width
        ahead = car_s - s
        lead = np.flatnonzero(in_lane & (ahead > 0))
        lead_s, lead_v, lead_half = 0.0, -1.0, 0.0
        if lead.size:
            k = lead[np.argmin(ahead[lead])]
            lead_s, lead_v = float(car_s[k]), float(min(s_dot[k], cap))
            lead_half = 0.5 * float(self.world.traffic.length[near[k]] + self.world.ego_length)
        changing = abs(start[3] - d_goal) > ex["lane_done"]
        w = ex["weights"]
        return _build_candidates(
            start, d_goal, self._change_T if changing else self._keep_T, self._long_T, self._offsets,
            float(target), float(cap), lead_s, lead_v, lead_half, float(ex["follow_min_gap"]),
            float(ex["follow_headway"]), float(w["jerk"]), float(w["time"]), float(w["speed"]),
            float(w["proximity"]), self.vet_times)

    def _search(self, goal: Goal, tiv_min: float | None = None) -> bool:
        """Find and commit the cheapest safe, legal trajectory for ``goal``.

        Candidates are taken in order of their cost, a few at a time: each batch is vetted by the
        safety filter, and the safe ones are checked against the
        limits; the first batch with a safe, legal candidate decides. Most plans end in the
        first batch, so most candidates are never vetted or sampled.
        """
        world, road = self.world, self.road
        keep, start, before = self._stitch()
        t_start = keep * self.dt
        near, car_s, car_d, s_dot, d_dot, goal_d = self._nearby(start, t_start)
        tr = world.traffic
        if self.safety_filter and self._lane_change_blocked(goal, start, near, car_s, car_d, s_dot):
            return False
        cs, cd, T_s, T_d, cost = self._candidates(goal, start, car_s, car_d, s_dot, near)
        order = np.argsort(cost, kind="stable")
        if near.size:
            # cars behind in a lane the ego occupies now: their following distance is their business
            behind_in_lane = (car_s < start[0]) & (np.abs(car_d - start[3]) < 0.5 * (tr.width[near] + world.ego_width) + 0.3)
            car_length, car_width = tr.length[near], tr.width[near]
        batch = 8
        for lo in range(0, len(order), batch):
            idx = order[lo:lo + batch]
            total = cost[idx]
            if near.size and self.safety_filter:
                safe, _ = vet_candidates(
                    cs[idx], cd[idx], T_s[idx], T_d[idx], self.vet_times, car_s, car_d, s_dot, d_dot,
                    goal_d, car_length, car_width, behind_in_lane, world.ego_length, world.ego_width,
                    road.length, self.sf["margin_s"], self.sf["margin_d"],
                    self.sf["tiv_min"] if tiv_min is None else tiv_min,
                    self.sf["min_gap"])
                idx, total = idx[safe], total[safe]
            if idx.size and self._commit_first_legal(idx[np.argsort(total, kind="stable")], cs, cd, T_s, T_d,
                                                     keep, before, goal):
                return True
        return False

    def _lane_change_blocked(self, goal: Goal, start, near, car_s, car_d, s_dot) -> bool:
        """Before a lane change begins: is a car in the target lane alongside, or coming up from
        behind too close (TIV under ``tiv_min`` or TTC under ``ttc_min``)? Such a car reacts to
        the ego cutting in, so predicting it at constant speed past the ego is not safe."""
        if self.lane_change is not None or goal.lane == self.home_lane or near.size == 0:
            return False
        in_target = np.abs(car_d - float(self.road.lane_center(goal.lane))) < 0.5 * self.road.lane_width
        half = 0.5 * (self.world.traffic.length[near] + self.world.ego_length)
        gap = start[0] - car_s - half  # bumper to bumper, positive when the car is behind
        candidates = in_target & (car_s < start[0] + half)  # behind the ego, or alongside it
        if not candidates.any():
            return False
        gap, v = gap[candidates], s_dot[candidates]
        closing = v - start[1]
        alongside = gap < self.sf["margin_s"]
        short_tiv = gap < self.sf["min_gap"] + self.sf["tiv_min"] * v
        short_ttc = (closing > 0) & (gap < self.sf["ttc_min"] * closing)
        return bool(np.any(alongside | short_tiv | short_ttc))

    def _commit_first_legal(self, order, cs, cd, T_s, T_d, keep, before, goal) -> bool:
        feasible, _, _, _, _ = jmt.check_candidates(
            cs[order], cd[order], T_s[order], T_d[order], self.horizon_ticks, self.dt, before,
            self.road_cx, self.road_cy, self.road_step, self.v_limit, self.max_accel,
            self.max_jerk, self.d_min, self.d_max, 0.5 * self.world.ego_width, self.road.lane_width,
            self.road.lanes, self._straddle_ticks(keep), self.max_straddle_ticks)
        self.candidates_checked += len(order)
        for j in np.flatnonzero(feasible):
            k = order[j]
            states = jmt.sample_states(cs[k], cd[k], T_s[k], T_d[k], self.horizon_ticks, self.dt)
            xy = np.column_stack(self.road.to_xy(states[:, 0], states[:, 3]))
            if self._smoothed_ok(xy, keep):
                self._commit(states, xy, keep)
                self.goal = goal
                return True
        return False

    def _straddle_ticks(self, keep: int) -> int:
        """Ticks the car will have been across a lane line, in a row, when the new plan starts."""
        world = self.world
        run = int(round(world.straddle_time / self.dt))
        lines = self.road.lane_width * np.arange(1, self.road.lanes)
        across = np.any(np.abs(world.pending()[:keep, 3, None] - lines) < 0.5 * world.ego_width, axis=1)
        if across.all():
            return run + len(across)
        return len(across) - 1 - int(np.flatnonzero(~across)[-1])  # the trailing run only

    def _smoothed_ok(self, xy: np.ndarray, keep: int) -> bool:
        driven = np.vstack([self.world.executed_xy(128), self.world.pending()[:keep, :2]])
        accel, jerk = jmt.smoothed_accel_jerk(driven, xy, self.dt)
        margin = self.ex["smoothed_margin"]  # the judge's windows sit a few ticks differently
        return accel < self.smoothed_accel - margin and jerk < self.smoothed_jerk - margin

    def _emergency(self) -> bool:
        """A jerk-limited stop in the lane the ego is in (legal, not vetted: the last resort)."""
        self._abandon_lane_change()
        keep, start, before = self._stitch()
        T = np.asarray(self.ex["emergency_times"], dtype=np.float64)
        n = len(T)
        cs = jmt.quartic(np.tile(start[:3], (n, 1)), np.zeros(n), np.zeros(n), T)
        d_goal = float(self.road.lane_center(self.lane))
        T_d = np.full(n, self.ex["keep_times"][-1])
        cd = jmt.quintic(np.tile(start[3:], (n, 1)), np.tile([d_goal, 0.0, 0.0], (n, 1)), T_d)
        return self._commit_first_legal(np.arange(n), cs, cd, T, T_d, keep, before,
                                        Goal(Behaviour.ACC, self.lane, 0.0))

    def _commit(self, states: np.ndarray, xy: np.ndarray, keep: int) -> None:
        """Commit the chosen candidate's points after the kept ones, and remember their states."""
        self.world.commit(states[:, 0], states[:, 3], keep=keep, xy=xy)
        now = self.world.ticks - self._tick0
        self._plan = np.vstack([self._plan[now:now + keep + 1], states])
        self._tick0 = self.world.ticks
        self._last_plan_tick = self.world.ticks
        self.plans += 1
