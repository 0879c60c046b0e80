"""The executor: one behaviour in, one decision period of committed points driven in a World.

:meth:`Executor.run_period` owns a decision period: it plans the requested behaviour (with the
:class:`envs.planning.planner.Planner` and its fallback chain), runs the world's ticks, replans
inside the period (every ``executor.replan_period``, and at once when a car near the ego cuts
into its lane or brakes hard ahead of it), stops on the finish line, watches the least TTC/TIV
to the ego's leader and follower, and reports what happened as a :class:`PeriodResult`.

The executor is the planner's World user: it keeps the Frenet states of the points it has
committed (row i is executed at world tick ``tick0 + i``), builds the :class:`PlanningState`
from them and from the world's public read-outs, and commits the plans the planner returns.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from envs.planning.behaviour import Behaviour, Goal, Manoeuvre
from envs.planning.jmt import straddle_run
from envs.planning.pipeline import plan_goal
from envs.planning.planner import Decision, Planner, PlanningState
from envs.planning.safety import TrafficSnapshot, road_frame, snapshot_rows, traffic_arrays
from envs.sim.primitives import Specialised
from envs.sim.scene import Scene, lane_conflicts
from envs.sim.world import TickEvents, World, joined_path
from envs.units import MPH

DRIVEN_POINTS = 128
"""Executed points joined to a plan for the smoothed check (which needs 119 at the defaults):
the world's ring of them (``World.executed_ring``)."""


class Outcome(NamedTuple):
    """What the executor did with a requested behaviour at one plan."""

    executed: Behaviour
    overridden: bool
    reason: str | None


@dataclass
class PeriodResult:
    """What happened in one decision period (:meth:`Executor.run_period`)."""

    requested: Behaviour
    executed: Behaviour                 # what the decision executed (the behaviour in force)
    overridden: bool                    # the safety filter changed the behaviour at some plan
    reasons: list[str] = field(default_factory=list)  # why: each distinct reason once, in order
    ticks: int = 0                      # ticks run (fewer than asked after a collision, off road, the finish)
    progress: float = 0.0               # m along the reference line
    collision: bool = False
    off_road: bool = False
    finished: bool = False              # the goal distance was reached
    max_accel: float = 0.0              # m/s², Cartesian, per tick, of what was executed
    max_jerk: float = 0.0               # m/s³
    min_ttc: float | None = None        # s, least TTC to the ego's leader or from its follower in its lane
    min_tiv: float | None = None        # s, least TIV likewise
    follower_hard_brakes: int = 0       # ticks at which the ego made its follower brake hard
    lane_change_began: bool = False     # the decision began a lane change
    no_legal_trajectory: str | None = None  # why the ego was left with no committed point to drive:
    #                                         nothing passed the limit checks (the episode must end)

    @classmethod
    def of_decision(cls, requested: Behaviour, outcome: Outcome) -> "PeriodResult":
        """A period of no ticks yet: the decision alone."""
        result = cls(requested, outcome.executed, outcome.overridden)
        result.add_reason(outcome.reason)
        return result

    def add_reason(self, reason: str | None) -> None:
        """Note why a plan was overridden, unless it is already noted (replans that keep
        failing give the same reason every tick)."""
        if reason and reason not in self.reasons:
            self.reasons.append(reason)

    @property
    def reason(self) -> str | None:
        """The override reasons joined, or None."""
        return "; ".join(self.reasons) or None

    def add_ticks(self, events: TickEvents, max_accel: float, max_jerk: float) -> None:
        """Count one :meth:`World.advance` call (and its executed maxima) in."""
        self.ticks += events.ticks
        self.max_accel = max(self.max_accel, max_accel)
        self.max_jerk = max(self.max_jerk, max_jerk)
        self.collision |= events.collision
        self.off_road |= events.off_road
        self.follower_hard_brakes += events.follower_hard_brakes

    def add_conflicts(self, ttc: float | None, tiv: float | None) -> None:
        """Keep the least TTC and TIV seen."""
        self.min_ttc = _least(self.min_ttc, ttc)
        self.min_tiv = _least(self.min_tiv, tiv)

    def add_replan(self, outcome: Outcome | None) -> None:
        """Count a replan inside the period in (an override is reported with its reason)."""
        if outcome is not None and outcome.overridden:
            self.overridden = True
            self.add_reason(outcome.reason)


@njit(cache=True, error_model="numpy", nogil=True)
def _planning_arrays(ring, newest, kept, run_ticks, lanes, half_width, traffic, road, ego_s, reach):
    """The arrays of a :class:`PlanningState`: the map points driven and kept (the executed
    ones, oldest first, read from the world's ring of them (``World.executed_ring``), then the
    kept rows' x, y), the ticks across a lane line at the start
    (:func:`envs.planning.planner.straddle_ticks_at_start`), and the traffic snapshot's rows
    (:func:`envs.planning.safety.snapshot_rows`)."""
    m, k = ring.shape[0], kept.shape[0]
    history = np.empty((m + k, 2))
    for i in range(m):
        row = (newest + 1 + i) % m  # the oldest follows the newest
        history[i, 0], history[i, 1] = ring[row, 0], ring[row, 1]
    history[m:] = kept[:, :2]
    straddle = straddle_run(run_ticks, kept[:, 3], road[4], lanes, half_width)
    return history, straddle, snapshot_rows(traffic, road, ego_s, reach)


@njit(cache=True, error_model="numpy", nogil=True)
def _first_plan(ring, newest, kept, run_ticks, lanes, half_width, traffic, road, ego_s, reach, start, lead_time,
                goal, setup, rows_kept, loop_length):
    """A plan's common case in one compiled call: the :class:`PlanningState`'s arrays
    (:func:`_planning_arrays`), the plan of ``goal`` (a GoalSpec) from them
    (:func:`envs.planning.pipeline.plan_goal`, the planner's first try), and what committing it
    makes: the world's committed path (:func:`envs.sim.world.joined_path`) and the executor's
    Frenet rows (``rows_kept``, now to the start, then the plan's). (found, path, rows, and the
    planning arrays: the planner's fallback chain plans on them when the first try found nothing)."""
    history, straddle, rows = _planning_arrays(ring, newest, kept, run_ticks, lanes, half_width, traffic, road,
                                               ego_s, reach)
    snapshot = (rows[0], rows[1], rows[2], rows[3], rows[4], rows[5], rows[6])  # a TrafficSnapshot
    found, states, xy = plan_goal(start, snapshot, lead_time, goal, history, straddle, setup)
    if found:
        path = joined_path(kept, states[:, 0], states[:, 3], xy, loop_length)
        if path is not None:
            k = rows_kept.shape[0]
            plan_rows = np.empty((k + states.shape[0], 6))
            plan_rows[:k] = rows_kept
            plan_rows[k:] = states
            return True, path, plan_rows, history, straddle, rows
    return False, np.empty((0, 4)), np.empty((0, 6)), history, straddle, rows


first_plan = Specialised(_first_plan)
""":func:`_first_plan` without numba's per-call type resolution (see ``Specialised``): its
arguments' types are fixed by the executor and the planner (the planner's setup alone, a
nested tuple, takes ~10 µs to type; a plan takes ~50 µs)."""


NO_POINTS = np.empty((0, 2))
NO_POINTS.flags.writeable = False
NO_TRAFFIC = TrafficSnapshot(*np.empty((7, 0)))
"""The empty arrays of a lane state (:meth:`Executor.lane_state`)."""


def _least(a: float | None, b: float | None) -> float | None:
    if a is None:
        return b
    return a if b is None else min(a, b)


class Executor:
    """Turns behaviours into committed points for a :class:`World`, one decision period at a time.

    :param world: the world to drive (its ego, traffic and committed path).
    :param config: the resolved env config; ``executor``, ``safety``, ``limits``,
        ``latency_ticks`` and the road's speed limit are read here, once.
    """

    def __init__(self, world: World, config: dict) -> None:
        ex = config["executor"]
        self.world = world
        self.road = world.road
        self.dt = world.dt
        self.config = config
        self.planner = Planner(world.road, config, world.ego_length, world.ego_width)
        self.v_limit = float(config["road"]["speed_limit_mph"]) * MPH
        self.latency = int(config["latency_ticks"])
        self.replan_ticks = max(int(round(ex["replan_period"] / self.dt)), 1)
        self.watch_range = float(ex["watch_range"])
        self.brake_trigger = float(ex["brake_trigger"])
        self.conflict_range = float(ex["conflict_range"])
        self.traffic_range = float(config["safety"]["range"])
        self._road_frame = road_frame(self.road)  # fixed with the road, read at every plan

        # Frenet kinematics of the committed points: row i is executed at world tick tick0 + i.
        # Row 0 is the point the ego is on now (the initial state at reset).
        s0 = world.s
        sd0 = world.speed / (1.0 + float(self.road.curvature(s0)) * world.d)
        self._plan = np.array([[s0, sd0, 0.0, world.d, 0.0, 0.0]])
        self._tick0 = world.ticks
        self.manoeuvre: Manoeuvre | None = None
        # the lane ACC keeps: sticky, so that a car near a lane line does not flip between lanes
        self.home_lane = int(self.road.lane_of(world.d))
        self.goal: Goal | None = None  # the goal of the plan in force
        self.plans = 0
        self._last_plan_tick = world.ticks

    # --- copies -------------------------------------------------------------------------------
    #
    # The planner is a pure function of the road, the config and the ego's size, and its road
    # pieces are the road's own arrays: copies share it, and pickle rebuilds it (~10 µs) rather
    # than writing the road's tables out.

    def __deepcopy__(self, memo: dict) -> "Executor":
        twin = object.__new__(type(self))
        memo[id(self)] = twin
        memo.setdefault(id(self.planner), self.planner)
        twin.__dict__.update(copy.deepcopy(self.__dict__, memo))
        return twin

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        del state["planner"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.planner = Planner(self.road, self.config, self.world.ego_length, self.world.ego_width)

    # --- the lane state -----------------------------------------------------------------------

    @property
    def in_manoeuvre(self) -> bool:
        return self.manoeuvre is not None

    @property
    def goal_lane(self) -> int:
        """The lane the ego is heading for (watched for cut-ins between plans)."""
        return self.goal.lane if self.goal is not None else self.home_lane

    def lane_available(self, shift: int) -> bool:
        return self.planner.lane_available(self.home_lane, shift)

    def current_state(self) -> np.ndarray:
        """(s, ṡ, s̈, d, ḋ, d̈) of the point the ego is on."""
        return self._plan[self.world.ticks - self._tick0]

    # --- one decision period --------------------------------------------------------------------

    def run_period(self, behaviour: Behaviour, scene: Scene | None, ticks: int, *,
                   goal_distance: float = math.inf) -> PeriodResult:
        """Plan ``behaviour`` with the ``scene`` the agent saw, then run up to ``ticks`` ticks,
        replanning on schedule and on events; stop after a collision, off road, or once the ego's
        progress reaches ``goal_distance`` metres (ticked one by one near it, to stop on it)."""
        world = self.world
        was_changing = self.manoeuvre is not None
        result = PeriodResult.of_decision(behaviour, self.decide(behaviour, scene))
        result.lane_change_began = not was_changing and self.manoeuvre is not None
        progress0 = world.progress
        while result.ticks < ticks:
            if world.remaining == 0:
                result.no_legal_trajectory = self._stranded(result)
                break
            chunk = min(self._ticks_to_replan(), ticks - result.ticks)
            if world.progress + chunk * self.v_limit * self.dt >= goal_distance:
                chunk = 1  # near the finish line: tick by tick, to stop on it
            events = world.advance(chunk, watch_lane=self.goal_lane, watch_range=self.watch_range,
                                   brake_trigger=self.brake_trigger)
            result.add_ticks(events, world.max_accel_seen, world.max_jerk_seen)
            if events.collision or events.off_road or world.progress >= goal_distance:
                break
            if result.ticks < ticks and self._wants_replan(events):
                self._watch_conflicts(result)
                result.add_replan(self.replan())
        self._watch_conflicts(result)
        result.progress = world.progress - progress0
        result.finished = world.progress >= goal_distance
        return result

    def decide(self, behaviour: Behaviour, scene: Scene | None) -> Outcome:
        """Plan a newly requested behaviour (the start of a decision period) and commit it: the
        planner's :meth:`~envs.planning.planner.Planner.decide`, its first try compiled with
        the commit (:meth:`_commit_first_try`)."""
        state, executed, goal, reason = self.planner.decision_goal(self.lane_state(), behaviour, scene)
        full = self._commit_first_try(state, executed, goal)
        if full is None:
            return Outcome(executed, reason is not None, reason)
        return self._apply(self.planner.fall_back(full, executed, goal))

    def replan(self) -> Outcome | None:
        """Replan for the behaviour in force (None before the first plan): the planner's
        :meth:`~envs.planning.planner.Planner.replan`, its first try compiled with the commit."""
        if self.goal is None:
            return None
        state, behaviour, goal = self.planner.replan_goal(self.lane_state(), self.goal)
        full = self._commit_first_try(state, behaviour, goal)
        if full is None:
            return Outcome(behaviour, False, None)
        return self._apply(self.planner.fall_back(full, behaviour, goal))

    def _commit_first_try(self, state: PlanningState, behaviour: Behaviour, goal: Goal) -> PlanningState | None:
        """Plan ``goal`` from the lane ``state`` as the planner's first try would (``Planner.plan``
        on the :meth:`planning_state` with that lane state) and commit it as :meth:`_apply`
        would, in one compiled call: None once committed; else (nothing changed) that full
        planning state, for the planner's fallback chain."""
        world = self.world
        keep = self._kept()
        now = world.ticks - self._tick0
        found, path, rows, history, straddle, traffic = first_plan(
            *self._planning_inputs(keep), state.start, state.lead_time, self.planner.goal_spec(state, goal),
            self.planner.setup, self._plan[now:now + keep + 1], self.road.length)
        if not found:
            return state._replace(history_xy=history, straddle_ticks=straddle, traffic=TrafficSnapshot(*traffic),
                                  committed=self._plan[now + keep + 1:])
        world.commit_path(path)
        self.manoeuvre, self.home_lane = self.planner.manoeuvre_after(state, behaviour, goal), state.home_lane
        self._plan, self._tick0, self._last_plan_tick = rows, world.ticks, world.ticks
        self.plans += 1
        self.goal = goal
        return None

    def _stranded(self, result: PeriodResult) -> str:
        """Why the world has no committed point left to drive."""
        w = self.world
        last = f" (the last plan: {result.reasons[-1]})" if result.reasons else ""
        return (f"no committed point left to drive at t = {w.time:.2f} s (s = {w.s:.1f} m, d = {w.d:.2f} m, "
                f"{w.speed:.2f} m/s), and no trajectory from there passes the limit checks{last}")

    def _ticks_to_replan(self) -> int:
        return max(self.replan_ticks - (self.world.ticks - self._last_plan_tick), 1)

    def _wants_replan(self, events: TickEvents) -> bool:
        """On schedule, or at once when a car cuts in or the leader brakes hard."""
        return events.triggered or self.world.ticks - self._last_plan_tick >= self.replan_ticks

    def _watch_conflicts(self, result: PeriodResult) -> None:
        w = self.world
        result.add_conflicts(*lane_conflicts(w.traffic, self.road, w.s, w.d, w.speed, w.ego_length,
                                             self.conflict_range))

    # --- the planning state and the commit ------------------------------------------------------

    def _kept(self) -> int:
        """Committed points the world executes while the planner thinks."""
        return min(self.latency, self.world.remaining)

    def _planning_inputs(self, keep: int) -> tuple:
        """What :func:`_planning_arrays` reads of the world, with ``keep`` committed points kept."""
        world = self.world
        ring, newest = world.executed_ring()
        return (ring, newest, world.pending()[:keep], int(round(world.straddle_time / self.dt)), self.road.lanes,
                0.5 * world.ego_width, traffic_arrays(world.traffic), self._road_frame, world.s, self.traffic_range)

    def lane_state(self) -> PlanningState:
        """The planning state's lane state alone: ``now``, ``start``, ``lead_time``, ``speed``,
        ``home_lane`` and ``manoeuvre`` as :meth:`planning_state` has them, with no history,
        traffic or committed points (what the planner's goal choices read, not enough to plan)."""
        world = self.world
        keep = self._kept()
        now = world.ticks - self._tick0
        return PlanningState(now=self._plan[now], start=self._plan[now + keep], lead_time=keep * self.dt,
                             history_xy=NO_POINTS, straddle_ticks=0, speed=world.speed, home_lane=self.home_lane,
                             manoeuvre=self.manoeuvre, traffic=NO_TRAFFIC)

    def planning_state(self) -> PlanningState:
        """The planner's view of the world now (see :class:`PlanningState`)."""
        keep = self._kept()
        # one compiled call for the stitch (history, lane-line run) and the traffic snapshot
        history, straddle, traffic = _planning_arrays(*self._planning_inputs(keep))
        now = self.world.ticks - self._tick0
        return self.lane_state()._replace(history_xy=history, straddle_ticks=straddle,
                                          traffic=TrafficSnapshot(*traffic), committed=self._plan[now + keep + 1:])

    def _apply(self, decision: Decision) -> Outcome:
        """Take the decision's lane state, and commit its plan after the kept points."""
        self.manoeuvre, self.home_lane = decision.manoeuvre, decision.home_lane
        plan = decision.plan
        if plan is not None:
            world = self.world
            keep = self._kept()
            world.commit(plan.states[:, 0], plan.states[:, 3], keep=keep, xy=plan.xy)
            now = world.ticks - self._tick0
            self._plan = np.concatenate([self._plan[now:now + keep + 1], plan.states])
            self._tick0 = world.ticks
            self._last_plan_tick = world.ticks
            self.plans += 1
            self.goal = plan.goal
        return Outcome(decision.executed, decision.overridden, decision.reason)
