"""The planner: from an explicit planning state and a behaviour to the points to drive.

Pure: it reads a :class:`PlanningState` and returns a :class:`Decision` (with its
:class:`Plan`, or none), and never touches a simulator. The World-driving
:class:`envs.planning.executor.Executor` is one user; a bridge to another simulator, or a
search over copies, builds the state from what it knows and commits the plan its own way.

The planning state is what the design's algorithm flow needs:

1. *Stitch with latency.* The car keeps moving while the planner thinks, so the new trajectory
   starts from the saved Frenet state (s, ṡ, s̈, d, ḋ, d̈) of the last committed point it keeps
   (``start``, ``lead_time`` seconds from now), and joins the points already driven and
   committed (``history_xy``): every joint is smooth to the jerk.
2. *Predict* the nearby traffic (``traffic``, a snapshot now) to the start of the trajectory
   (:func:`envs.planning.safety.predict`).
3. *Candidates* around the behaviour's goal (:mod:`envs.planning.candidates`), in order of cost.
4. *Vet and check.* Cheapest first, each candidate is vetted by the safety filter
   (:func:`envs.planning.safety.vet_candidates`) and checked against the hard limits on the map
   points it would drive (per tick, curvature included, joined to the history:
   :func:`envs.planning.jmt.check_candidates`); the first that passes, and passes the
   simulator's smoothed limits, is the plan. Steps 2–4 run as one compiled call
   (:func:`envs.planning.pipeline.plan_goal`) that looks at each candidate only as far as it
   takes to fail it.
5. *Fall back* when the requested behaviour has no safe, legal candidate: a lane change is
   refused (or aborted, back to the lane it left) for ACC; then ACC vetted for collisions only
   (below the time gap); then a lane change under way carried through, vetted for collisions
   only, when the lane it left has nothing collision-free; then, when the plan in force brings
   the car to rest already, that plan kept ("stop kept"); then a jerk-limited emergency stop;
   then the last resort, which drives
   on along the points already committed (``committed``, checked legal when they were planned)
   and after them slows to rest as gently as the limits allow, in the lane they end in; else
   (not even that passes the limit checks) the previous path is kept, and once its points run
   out there is nothing legal left to drive (the env ends the episode). The reason is reported.

A lane change, once begun, is a :class:`Manoeuvre`: carried through by later decisions unless
the filter has to abort it, and complete once the car has settled in the target lane.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from envs.planning import jmt
from envs.planning.behaviour import Behaviour, Goal, Manoeuvre
from envs.planning.candidates import CostWeights, Following, SpeedCap, speed_cap
from envs.planning.jmt import CandidateSet
from envs.planning.pipeline import PlanSetup, plan_goal
from envs.planning.replan_rules import change_complete, goal_without_scene, replan_goal
from envs.planning.safety import EgoSize, SafetyRules, TrafficSnapshot
from envs.sim.lanes import lane_centre
from envs.sim.scene import Scene
from envs.units import MPH

NO_STATES = np.empty((0, 6))
"""No committed points after the start (a state built without them; read-only)."""
NO_STATES.flags.writeable = False


class PlanningState(NamedTuple):
    """Everything the planner reads: the ego, the committed points it must join, the traffic.

    (Named tuples here and below: immutable, and about four times cheaper to build than frozen
    dataclasses, which counts at several plans per decision period.)
    """

    now: np.ndarray              # (6,) s, ṡ, s̈, d, ḋ, d̈ of the point the ego is on
    start: np.ndarray            # (6,) the same at the stitch point, where the new trajectory starts
    lead_time: float             # s from now to the start (the committed points kept)
    history_xy: np.ndarray       # (m, 2) map points driven and committed up to the start, oldest
    #                              first (the last is the start); ≥ 3, and ≥ 119 for a full smoothed check
    straddle_ticks: int          # ticks in a row the car will have been across a lane line at the start
    speed: float                 # m/s, the ego's Cartesian speed now (goal speeds are set from it)
    home_lane: int               # the lane ACC keeps (during a lane change, the one it left)
    manoeuvre: Manoeuvre | None  # the lane change in progress, if any
    traffic: TrafficSnapshot     # the cars near the ego now
    committed: np.ndarray = NO_STATES  # (k, 6) the committed points after the start, one per tick,
    #                              as ``now``: what the last resort drives on (none: it stops from the start)


class Plan(NamedTuple):
    """The points of a chosen trajectory, one per tick after the start."""

    states: np.ndarray  # (n, 6) s, ṡ, s̈, d, ḋ, d̈ at ticks 1..n after the start (s not wrapped)
    xy: np.ndarray      # (n, 2) m, the map points of (s, d)
    goal: Goal          # what the trajectory was planned for


class Decision(NamedTuple):
    """What the planner made of a behaviour: what to execute, why, and the lane state after it."""

    executed: Behaviour
    reason: str | None           # why the behaviour was overridden, or None
    plan: Plan | None            # None: no legal trajectory, keep the previous path
    manoeuvre: Manoeuvre | None  # the lane change in progress after this decision
    home_lane: int               # the lane ACC keeps after this decision

    @property
    def overridden(self) -> bool:
        return self.reason is not None


def straddle_ticks_at_start(run_ticks: int, kept_d: np.ndarray, lane_width: float, lanes: int,
                            half_width: float) -> int:
    """Ticks in a row the car will have been across a lane line when the new plan starts:
    ``run_ticks`` across now, continued through the kept points' offsets ``kept_d``."""
    return jmt.straddle_run(int(run_ticks), np.asarray(kept_d, dtype=np.float64), float(lane_width), int(lanes),
                            float(half_width))


class Planner:
    """Plans on one road for one ego size, with the settings of an env config.

    :param road: the :class:`envs.sim.road.Road` (reference line, lanes, curvature).
    :param config: a resolved env config (``envs.config.env_config``); its ``executor``,
        ``safety``, ``limits``, ``road``, ``dt`` and ``safety_filter`` entries are read here,
        once.
    :param ego_length: m.
    :param ego_width: m.
    """

    def __init__(self, road, config: dict, ego_length: float, ego_width: float) -> None:
        ex, sf, lim = config["executor"], config["safety"], config["limits"]
        self.road = road
        self.dt = float(config["dt"])
        self.ego = EgoSize(float(ego_length), float(ego_width))
        self.v_limit = float(config["road"]["speed_limit_mph"]) * MPH
        self.safety_filter = bool(config["safety_filter"])
        self.rules = SafetyRules.from_config(sf)
        self.horizon = float(ex["horizon"])
        self.horizon_ticks = int(round(ex["horizon"] / self.dt))
        self.vet_times = np.arange(0.0, ex["horizon"] + 1e-9, sf["sample_period"])
        self.pieces = jmt.road_pieces(road)
        # a margin under the straddle limit, so that the fallbacks still have room
        max_straddle_ticks = int((lim["straddle_time"] - ex["straddle_margin"]) / self.dt)
        self.limits = jmt.Limits(self.v_limit, float(lim["max_accel"]), float(lim["max_jerk"]),
                                 float(lim["road_d_min"]), float(lim["road_d_max"]), 0.5 * self.ego.width,
                                 max_straddle_ticks)
        margin = float(ex["smoothed_margin"])  # the judge's windows sit a few ticks differently
        self.smoothed_accel_bound = float(lim["smoothed_accel"]) - margin
        self.smoothed_jerk_bound = float(lim["smoothed_jerk"]) - margin
        self.keep_times = np.asarray(ex["keep_times"], dtype=np.float64)
        self.change_times = np.asarray(ex["change_times"], dtype=np.float64)
        self.longitudinal_times = np.asarray(ex["longitudinal_times"], dtype=np.float64)
        self.speed_offsets = np.asarray(ex["speed_offsets"], dtype=np.float64)
        self.emergency_times = np.asarray(ex["emergency_times"], dtype=np.float64)
        # the gentlest first: the last resort takes the first stop that passes the checks
        self.last_resort_times = np.sort(np.asarray(ex["last_resort_times"], dtype=np.float64))[::-1]
        self.last_resort_lateral_times = np.sort(np.concatenate([self.keep_times, self.change_times]))[::-1]
        self.following = Following(float(ex["follow_min_gap"]), float(ex["follow_headway"]))
        w = ex["weights"]
        self.weights = CostWeights(float(w["jerk"]), float(w["time"]), float(w["speed"]), float(w["proximity"]))
        self.speed_margin = float(ex["speed_margin"])
        self.speed_cap_samples = int(ex["speed_cap_samples"])
        self.speed_cap_min_speed = float(ex["speed_cap_min_speed"])
        self.speed_cap_extra = float(ex["speed_cap_extra"])
        self.lane_done = float(ex["lane_done"])
        self.lane_done_rate = float(ex["lane_done_rate"])
        self.accel_speed_margin = float(ex["accel_speed_margin"])
        self.accel_leader_gap = float(ex["accel_leader_gap"])
        self.accel_leader_headway = float(ex["accel_leader_headway"])
        self.cap = SpeedCap(self.v_limit, self.speed_margin, self.speed_cap_samples, self.speed_cap_min_speed,
                            self.speed_cap_extra, self.horizon)
        self.checks = jmt.PlanChecks(self.horizon_ticks, self.dt, self.pieces, self.limits,
                                     jmt.window_ticks(jmt.SMOOTHED_ACCEL_WINDOW, self.dt),
                                     jmt.window_ticks(jmt.SMOOTHED_JERK_WINDOW, self.dt),
                                     self.smoothed_accel_bound, self.smoothed_jerk_bound)
        # plain tuples all the way down: numba's fast dispatch (see envs.planning.pipeline)
        self.setup = tuple(PlanSetup(
            tuple(self.pieces), float(road.length), tuple(self.ego), tuple(self.rules), self.safety_filter,
            self.vet_times, self.keep_times, self.change_times, self.longitudinal_times, self.speed_offsets,
            tuple(self.following), tuple(self.weights), tuple(self.cap), self.lane_done, self.checks.plain()))

    # --- the lane state -----------------------------------------------------------------------

    def centre(self, lane: int) -> float:
        """d of the centre of ``lane``: ``Road.lane_center`` of one lane, as a float."""
        return float(lane_centre(int(lane), float(self.road.lane_width)))

    def lane_available(self, home_lane: int, shift: int) -> bool:
        """Whether the lane ``shift`` lanes from ``home_lane`` exists."""
        return 0 <= home_lane + shift < self.road.lanes

    def settled(self, state: PlanningState) -> PlanningState:
        """The state with its lane change marked complete once the ego has settled in the
        target lane (within ``lane_done`` of its centre, moving sideways under ``lane_done_rate``)."""
        m = state.manoeuvre
        if m is None:
            return state
        if change_complete(int(m.to_lane), float(state.now[3]), float(state.now[4]), float(self.road.lane_width),
                           self.lane_done, self.lane_done_rate):
            return state._replace(manoeuvre=None, home_lane=m.to_lane)
        return state

    @staticmethod
    def abandoned(state: PlanningState) -> PlanningState:
        """The state with its lane change given up: the home lane stays the one it left."""
        if state.manoeuvre is None:
            return state
        return state._replace(manoeuvre=None, home_lane=state.manoeuvre.from_lane)

    def goal_for(self, behaviour: Behaviour, state: PlanningState, scene: Scene | None = None) -> Goal:
        """The lane and speed a behaviour aims for, given the scene the agent saw (an accelerating
        lane change aims at the target lane leader's speed when that leader is near)."""
        m = state.manoeuvre
        speed, keep_speed = goal_without_scene(int(behaviour), float(state.speed), self.v_limit)
        if behaviour == Behaviour.ACC:
            return Goal(behaviour, m.to_lane if m is not None else state.home_lane, speed)
        target = state.home_lane + behaviour.lane_shift if m is None else m.to_lane
        if not behaviour.accelerating:
            return Goal(behaviour, target, speed, keep_speed=keep_speed)
        leader = scene.leader_in(behaviour.lane_shift) if scene is not None else None
        if leader is not None and leader.gap < self.accel_leader_gap + self.accel_leader_headway * state.speed:
            # the design's acceleration lane change: end at the target lane leader's speed, or the limit
            speed = min(self.v_limit, max(leader.speed + self.accel_speed_margin, state.speed))
        return Goal(behaviour, target, speed)

    # --- decisions ------------------------------------------------------------------------------

    def decide(self, state: PlanningState, behaviour: Behaviour, scene: Scene | None = None) -> Decision:
        """Plan a newly requested behaviour (the start of a decision period).

        A lane change in progress is carried through (a different lane change request is
        overridden); a lane change towards a lane that does not exist becomes ACC.
        """
        state, behaviour, goal, reason = self.decision_goal(state, behaviour, scene)
        decision = self.with_fallback(state, behaviour, goal)
        return decision if decision.reason is not None else decision._replace(reason=reason)

    def decision_goal(self, state: PlanningState, behaviour: Behaviour,
                      scene: Scene | None = None) -> tuple[PlanningState, Behaviour, Goal, str | None]:
        """What :meth:`decide` plans before it plans: the state settled, the behaviour it carries
        out (the lane change in progress, or ACC for a lane that is not there), its goal, and why
        the request was not taken as it was (or None). Reads only the state's lane state
        (``now``, ``speed``, ``home_lane``, ``manoeuvre``)."""
        state = self.settled(state)
        reason = None
        m = state.manoeuvre
        if m is not None:
            if behaviour.is_lane_change and behaviour != m.behaviour:
                reason = f"mid-manoeuvre: the lane change to lane {m.to_lane} is carried through"
            behaviour = m.behaviour
        elif behaviour.is_lane_change and not self.lane_available(state.home_lane, behaviour.lane_shift):
            side = "left" if behaviour.lane_shift < 0 else "right"
            reason = f"no lane to the {side}"
            behaviour = Behaviour.ACC
        return state, behaviour, self.goal_for(behaviour, state, scene), reason

    def replan(self, state: PlanningState, goal: Goal) -> Decision:
        """Replan inside a decision period for the behaviour in force: the lane change in
        progress, else ACC. ``goal`` (the one in force) stands if it is still that behaviour's
        goal (its target speed came from the scene at the decision)."""
        return self.with_fallback(*self.replan_goal(state, goal))

    def replan_goal(self, state: PlanningState, goal: Goal) -> tuple[PlanningState, Behaviour, Goal]:
        """What :meth:`replan` plans: the state settled, the behaviour in force and its goal
        (reads only the lane state, as :meth:`decision_goal`)."""
        state = self.settled(state)
        m = state.manoeuvre
        number, lane, speed, keep_speed = replan_goal(
            int(m.behaviour) if m is not None else -1, int(m.to_lane) if m is not None else -1, int(state.home_lane),
            int(goal.behaviour), int(goal.lane), float(goal.target_speed), bool(goal.keep_speed), float(state.speed),
            self.v_limit)
        behaviour = Behaviour(number)
        if goal.behaviour != behaviour or goal.lane != lane:
            goal = Goal(behaviour, int(lane), speed, keep_speed=keep_speed)
        return state, behaviour, goal

    def with_fallback(self, state: PlanningState, behaviour: Behaviour, goal: Goal) -> Decision:
        """Plan ``goal`` for ``behaviour``, else fall back along the chain (module docstring)."""
        plan = self.plan(state, goal)
        if plan is not None:
            return Decision(behaviour, None, plan, self.manoeuvre_after(state, behaviour, goal), state.home_lane)
        return self.fall_back(state, behaviour, goal)

    def fall_back(self, state: PlanningState, behaviour: Behaviour, goal: Goal) -> Decision:
        """The chain of :meth:`with_fallback` once ``goal`` itself has no plan."""
        name = behaviour.name
        changing = state if behaviour.is_lane_change and state.manoeuvre is not None else None
        if behaviour.is_lane_change:
            # abort the change (back to the lane it left) or refuse it (stay): ACC in the home lane
            verb = "aborted" if state.manoeuvre is not None else "refused"
            state = self.abandoned(state)
            plan = self.plan(state, Goal(Behaviour.ACC, state.home_lane, self.v_limit))
            if plan is not None:
                return self._fallen_back(state, plan, f"{verb} {name}: no safe trajectory")
        # a car cut in close ahead: keep to the lane and open the gap again, vetting for
        # collisions only (the time-gap rule is what cannot be met right now)
        plan = self.plan(state, Goal(Behaviour.ACC, state.home_lane, self.v_limit), tiv_min=0.0)
        if plan is not None:
            return self._fallen_back(state, plan, f"ACC below the {self.rules.tiv_min} s time gap: "
                                                  f"no safe trajectory for {name}")
        if changing is not None:
            # nothing collision-free in the lane it left (a car cut in there, slow): the lane change
            # carried through below the time gap beats a stop behind that car
            plan = self.plan(changing, goal, tiv_min=0.0)
            if plan is not None:
                return Decision(behaviour, f"{name} carried through below the {self.rules.tiv_min} s time gap: "
                                           "no collision-free trajectory in the lane it left",
                                plan, changing.manoeuvre, changing.home_lane)
        state = self.abandoned(state)
        if len(state.committed) and state.committed[-1, 1] <= 0.0:
            # the plan in force brings the car to rest already: keep to it (it was vetted when planned);
            # a new stop from its stitch point would inherit its acceleration and, planned again at
            # every replan, could speed the car up towards what it stops for
            plan = self.last_resort(state)
            if plan is not None:
                return self._fallen_back(state._replace(home_lane=plan.goal.lane), plan,
                                         f"stop kept: no safe trajectory for {name}")
        plan = self.emergency_stop(state)
        if plan is not None:
            return self._fallen_back(state._replace(home_lane=plan.goal.lane), plan,
                                     f"emergency stop: no safe trajectory for {name}")
        plan = self.last_resort(state)
        if plan is not None:
            return self._fallen_back(state._replace(home_lane=plan.goal.lane), plan,
                                     f"last resort: on along the committed points, then the gentlest legal "
                                     f"stop: no legal trajectory for {name}")
        return self._fallen_back(state, None, f"kept the previous path: no legal trajectory for {name}")

    @staticmethod
    def manoeuvre_after(state: PlanningState, behaviour: Behaviour, goal: Goal) -> Manoeuvre | None:
        """The lane change in progress once a plan for ``behaviour``'s ``goal`` is committed: the
        one in progress, or the one this plan begins."""
        if behaviour.is_lane_change and state.manoeuvre is None:
            return Manoeuvre(state.home_lane, goal.lane, behaviour)
        return state.manoeuvre

    @staticmethod
    def _fallen_back(state: PlanningState, plan: Plan | None, reason: str) -> Decision:
        return Decision(Behaviour.ACC, reason, plan, state.manoeuvre, state.home_lane)

    # --- one goal -------------------------------------------------------------------------------

    def plan(self, state: PlanningState, goal: Goal, *, tiv_min: float | None = None) -> Plan | None:
        """The cheapest safe, legal trajectory for ``goal``, or None.

        Candidates are taken in order of their cost: each is vetted by the safety filter
        (``tiv_min`` overrides the rule's time gap) and checked against the limits, and the first
        that passes is the plan (:func:`envs.planning.pipeline.plan_goal`, one compiled call).
        """
        found, states, xy = plan_goal(np.asarray(state.start, dtype=np.float64), tuple(state.traffic),
                                      float(state.lead_time), self.goal_spec(state, goal, tiv_min),
                                      jmt.history_points(state.history_xy), int(state.straddle_ticks), self.setup)
        return Plan(states, xy, goal) if found else None

    def goal_spec(self, state: PlanningState, goal: Goal, tiv_min: float | None = None) -> tuple:
        """What :func:`envs.planning.pipeline.plan_goal` is asked for ``goal``, as a plain
        :class:`envs.planning.pipeline.GoalSpec` tuple (reads only the state's lane state)."""
        return (self.centre(goal.lane), float(goal.target_speed), bool(goal.keep_speed),
                state.manoeuvre is None and goal.lane != state.home_lane,
                self.rules.tiv_min if tiv_min is None else float(tiv_min))

    def emergency_stop(self, state: PlanningState) -> Plan | None:
        """A jerk-limited stop in the lane the car is in at the start (legal, not vetted: the last
        resort; so it never steers across a lane line, back to a lane it was leaving)."""
        start = state.start
        T = self.emergency_times
        n = len(T)
        cs = jmt.quartic(np.tile(start[:3], (n, 1)), np.zeros(n), np.zeros(n), T)
        lane = int(self.road.lane_of(float(start[3])))
        d_goal = float(self.road.lane_center(lane))
        T_d = np.full(n, self.keep_times[-1])
        cd = jmt.quintic(np.tile(start[3:], (n, 1)), np.tile([d_goal, 0.0, 0.0], (n, 1)), T_d)
        return self._first_legal(CandidateSet(cs, cd, T, T_d), state, Goal(Behaviour.ACC, lane, 0.0))

    def last_resort(self, state: PlanningState) -> Plan | None:
        """The committed points after the start (``state.committed``), then the gentlest stop the
        limits allow after them, in the lane they end in; or None if no stop passes the checks.

        The committed points were checked against the limits when they were planned, joined to
        the points before them, which are the ones the car drives; the stop is checked here,
        per tick and smoothed, joined to them. Its s(t) is a jerk-limited quartic to rest over
        each of ``executor.last_resort_times`` (longest, so gentlest, first); its d(t) a quintic
        to the lane centre over each lateral manoeuvre time (longest first); unvetted, like the
        emergency stop. With no committed points after the start it stops from the start, and a
        car at rest in a lane stays at rest; with a horizon of them or more (a last resort before)
        they are the plan as they are, so that the committed points never grow without bound.
        """
        tail = state.committed
        end, history, straddle = state.start, state.history_xy, state.straddle_ticks
        tail_xy = np.empty((0, 2))
        if len(tail):
            tail_xy = np.column_stack(self.road.to_xy(tail[:, 0], tail[:, 3]))
            end = tail[-1]
            if len(tail) >= self.horizon_ticks:
                return Plan(tail, tail_xy, Goal(Behaviour.ACC, int(self.road.lane_of(end[3])), 0.0))
            history = np.vstack([history, tail_xy])[-len(state.history_xy):]
            straddle = straddle_ticks_at_start(straddle, tail[:, 3], self.road.lane_width, self.road.lanes,
                                               0.5 * self.ego.width)
        lane = int(self.road.lane_of(end[3]))
        T_s, T_d = (grid.ravel() for grid in np.meshgrid(self.last_resort_times, self.last_resort_lateral_times,
                                                         indexing="ij"))
        n = len(T_s)
        cs = jmt.quartic(np.tile(end[:3], (n, 1)), np.zeros(n), np.zeros(n), T_s)
        cd = jmt.quintic(np.tile(end[3:], (n, 1)), np.tile([float(self.road.lane_center(lane)), 0.0, 0.0], (n, 1)), T_d)
        after = state._replace(start=end, history_xy=history, straddle_ticks=straddle)
        stop = self._first_legal(CandidateSet(cs, cd, T_s, T_d), after, Goal(Behaviour.ACC, lane, 0.0))
        if stop is None:
            return None
        return Plan(np.vstack([tail, stop.states]), np.vstack([tail_xy, stop.xy]), stop.goal)

    # --- pieces -----------------------------------------------------------------------------------

    def speed_cap(self, s: float, sd: float, d_values: np.ndarray) -> float:
        """ṡ that keeps the Cartesian speed ṡ·(1 + κ·d) under the limit over the road ahead
        (at the offsets ``d_values``), from s at ṡ = sd."""
        p = self.pieces
        return speed_cap(p.cx, p.cy, p.step, float(s), float(sd), np.asarray(d_values, dtype=np.float64),
                         tuple(self.cap))

    def _first_legal(self, ordered: CandidateSet, state: PlanningState, goal: Goal) -> Plan | None:
        """The first of ``ordered`` that keeps the per-tick and the smoothed limits, as a Plan."""
        k, states, xy = jmt.first_legal(ordered, np.arange(len(ordered.T_s)), state.history_xy,
                                        state.straddle_ticks, self.checks)
        return Plan(states, xy, goal) if k >= 0 else None
