"""The executor: one behaviour in, one decision period of committed points driven in a World.

:meth:`Executor.run_period` owns a decision period: it plans the requested behaviour (with the
:class:`envs.planning.planner.Planner` and its fallback chain), runs the world's ticks, replans
inside the period (every ``executor.replan_period``, and at once when a car near the ego cuts
into its lane or brakes hard ahead of it), stops on the finish line, watches the least TTC/TIV
to the ego's leader and follower, and reports what happened as a :class:`PeriodResult`. Past the
choice of the decision's goal, the period runs in one compiled call (:mod:`envs.planning.period`)
that hands back to Python only for the planner's fallback chain.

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

from envs.planning.behaviour import Behaviour, Goal, Manoeuvre
from envs.planning.period import (
    B_MIN_TIV,
    B_MIN_TTC,
    B_TICKS,
    BOOKS,
    DECISION_FALLS_BACK,
    FALL_BACK,
    LANE,
    STRANDED,
    PeriodConstants,
    planning_arrays,
    run_ticks_specialised,
)
from envs.planning.planner import Decision, Planner, PlanningState
from envs.planning.safety import TrafficSnapshot, road_frame, traffic_arrays
from envs.sim.scene import Scene
from envs.sim.world import World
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

    def add_books(self, books: np.ndarray) -> None:
        """Take the books of the period's ticks (:data:`envs.planning.period.BOOKS`: ticks,
        collision, off road, the follower's hard brakes, the executed maxima, the least TTC/TIV
        with NaN for none)."""
        ticks, collision, off_road, hard_brakes, self.max_accel, self.max_jerk, min_ttc, min_tiv = books.tolist()
        self.ticks, self.follower_hard_brakes = int(ticks), int(hard_brakes)
        self.collision, self.off_road = collision > 0, off_road > 0
        self.min_ttc = None if min_ttc != min_ttc else min_ttc
        self.min_tiv = None if min_tiv != min_tiv else min_tiv

    def add_replan(self, outcome: Outcome | None) -> None:
        """Count a replan inside the period in (an override is reported with its reason)."""
        if outcome is not None and outcome.overridden:
            self.overridden = True
            self.add_reason(outcome.reason)


NO_DECISION = (-1, 0, 0.0, False, np.zeros(LANE, dtype=np.int64))
"""The decision of a :func:`envs.planning.period.run_ticks` call that plans none."""

NO_POINTS = np.empty((0, 2))
NO_POINTS.flags.writeable = False
NO_TRAFFIC = TrafficSnapshot(*np.empty((7, 0)))
"""The empty arrays of a lane state (:meth:`Executor.lane_state`)."""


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
        p = self.planner  # the lane-change rule and the time gap its own Python reads
        self._constants = PeriodConstants(
            self.dt, self.v_limit, self.replan_ticks, self.latency, self.watch_range, self.brake_trigger,
            self.conflict_range, self.traffic_range, float(self.road.length), float(self.road.lane_width),
            int(self.road.lanes), 0.5 * world.ego_width, world.ego_length, p.lane_done, p.lane_done_rate,
            p.rules.tiv_min)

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
        for fixed in (self.planner, self._road_frame, self._constants):  # fixed with the road and config
            memo.setdefault(id(fixed), fixed)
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
        progress reaches ``goal_distance`` metres (ticked one by one near it, to stop on it).

        The decision's goal is chosen here (:meth:`decide`'s); its first try, the ticks and the
        routine replans run in one compiled call (:mod:`envs.planning.period`), which hands back
        whenever the planner's fallback chain is needed."""
        world = self.world
        was_changing = self.manoeuvre is not None
        state, executed, goal, reason = self.planner.decision_goal(self.lane_state(), behaviour, scene)
        progress0 = world.progress
        books = np.zeros(BOOKS)
        books[B_MIN_TTC] = books[B_MIN_TIV] = np.nan  # none seen yet
        status = self._run_ticks(ticks, goal_distance, books, (state, executed, goal))
        if status == DECISION_FALLS_BACK:
            outcome = self._fall_back(state, executed, goal)
            began = not was_changing and self.manoeuvre is not None
            status = self._run_ticks(ticks, goal_distance, books)
        else:  # the first try was committed (Planner.manoeuvre_after: a lane change begins if none was on)
            outcome = Outcome(executed, reason is not None, reason)
            began = not was_changing and executed.is_lane_change
        result = PeriodResult.of_decision(behaviour, outcome)
        result.lane_change_began = began
        while status == FALL_BACK:  # a replan's first try found nothing: the planner's fallback chain
            result.add_replan(self._replan_falls_back())
            status = self._run_ticks(ticks, goal_distance, books)
        result.add_books(books)
        if status == STRANDED:
            result.no_legal_trajectory = self._stranded(result)
        result.progress = world.progress - progress0
        result.finished = world.progress >= goal_distance
        return result

    def _run_ticks(self, ticks: int, goal_distance: float, books: np.ndarray,
                   decision: tuple[PlanningState, Behaviour, Goal] | None = None) -> int:
        """One call of :func:`envs.planning.period.run_ticks`: the first try of the ``decision``
        (the settled lane state, the behaviour executed, its goal) if given, then the period's
        ticks and routine replans, until the period ends or the fallback chain is needed; what
        ended the call."""
        world, goal, m = self.world, self.goal, self.manoeuvre
        lane = np.array([self.home_lane, m.from_lane if m else 0, m.to_lane if m else 0, m.behaviour if m else -1,
                         goal.behaviour if goal else -1, goal.lane if goal else 0, goal.keep_speed if goal else 0,
                         self.plans, world.ticks, self._tick0, self._last_plan_tick], dtype=np.int64)
        if decision is None:
            wanted = NO_DECISION
        else:
            state, executed, wanted_goal = decision
            sm = state.manoeuvre
            settled = np.array([state.home_lane, sm.from_lane if sm else 0, sm.to_lane if sm else 0,
                                sm.behaviour if sm else -1] + [0] * (LANE - 4), dtype=np.int64)
            wanted = (int(executed), int(wanted_goal.lane), float(wanted_goal.target_speed),
                      bool(wanted_goal.keep_speed), settled)
        rows = world.trace_rows(ticks - int(books[B_TICKS]))
        status, path, self._plan, goal_speed, done = run_ticks_specialised(
            int(ticks), float(goal_distance), self._constants, wanted, lane, goal.target_speed if goal else 0.0, books,
            self._plan, rows, *world.kernel_groups(), (self._road_frame, self.planner.setup))
        world.commit_path(path, driven=True)
        if done:
            world.ran(done, rows)
        home, from_lane, to_lane, behaviour, goal_behaviour, goal_lane, keep_speed, self.plans, _, self._tick0, \
            self._last_plan_tick = lane.tolist()
        self.home_lane = home
        if behaviour < 0:
            self.manoeuvre = None
        elif m is None or (m.from_lane, m.to_lane, m.behaviour) != (from_lane, to_lane, behaviour):
            self.manoeuvre = Manoeuvre(from_lane, to_lane, Behaviour(behaviour))
        if goal_behaviour >= 0 and (goal is None or (goal.behaviour, goal.lane, goal.target_speed, goal.keep_speed)
                                    != (goal_behaviour, goal_lane, goal_speed, bool(keep_speed))):
            self.goal = Goal(Behaviour(goal_behaviour), goal_lane, goal_speed, bool(keep_speed))
        return status

    def decide(self, behaviour: Behaviour, scene: Scene | None) -> Outcome:
        """Plan a newly requested behaviour (the start of a decision period) and commit it: the
        planner's :meth:`~envs.planning.planner.Planner.decide`, its first try compiled with
        the commit (a :func:`envs.planning.period.run_ticks` call of no ticks)."""
        state, executed, goal, reason = self.planner.decision_goal(self.lane_state(), behaviour, scene)
        if self._run_ticks(0, math.inf, np.zeros(BOOKS), (state, executed, goal)) == DECISION_FALLS_BACK:
            return self._fall_back(state, executed, goal)
        return Outcome(executed, reason is not None, reason)

    def replan(self) -> Outcome | None:
        """Replan for the behaviour in force (None before the first plan): the planner's
        :meth:`~envs.planning.planner.Planner.replan`, its first try compiled with the commit."""
        if self.goal is None:
            return None
        state, behaviour, goal = self.planner.replan_goal(self.lane_state(), self.goal)
        if self._run_ticks(0, math.inf, np.zeros(BOOKS), (state, behaviour, goal)) == DECISION_FALLS_BACK:
            return self._fall_back(state, behaviour, goal)
        return Outcome(behaviour, False, None)

    def _replan_falls_back(self) -> Outcome:
        """:meth:`replan` once the kernel found its first try finds nothing (and changed nothing)."""
        return self._fall_back(*self.planner.replan_goal(self.lane_state(), self.goal))

    def _fall_back(self, state: PlanningState, behaviour: Behaviour, goal: Goal) -> Outcome:
        """The planner's fallback chain for ``goal`` from the lane ``state``, whose first try
        found nothing, on the full planning state; its plan committed."""
        return self._apply(self.planner.fall_back(self._full(state), behaviour, goal))

    def _stranded(self, result: PeriodResult) -> str:
        """Why the world has no committed point left to drive."""
        w = self.world
        last = f" (the last plan: {result.reasons[-1]})" if result.reasons else ""
        return (f"no committed point left to drive at t = {w.time:.2f} s (s = {w.s:.1f} m, d = {w.d:.2f} m, "
                f"{w.speed:.2f} m/s), and no trajectory from there passes the limit checks{last}")

    # --- the planning state and the commit ------------------------------------------------------

    def _kept(self) -> int:
        """Committed points the world executes while the planner thinks."""
        return min(self.latency, self.world.remaining)

    def _planning_inputs(self, keep: int) -> tuple:
        """What :func:`planning_arrays` reads of the world, with ``keep`` committed points kept."""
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
        return self._full(self.lane_state())

    def _full(self, state: PlanningState) -> PlanningState:
        """The lane ``state`` (the executor's, or one the planner settled) with the planning
        arrays of the world now: one compiled call for the stitch (history, lane-line run) and
        the traffic snapshot."""
        keep = self._kept()
        history, straddle, traffic = planning_arrays(*self._planning_inputs(keep))
        now = self.world.ticks - self._tick0
        return state._replace(history_xy=history, straddle_ticks=straddle, traffic=TrafficSnapshot(*traffic),
                              committed=self._plan[now + keep + 1:])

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
