"""The executor's compiled parts: a plan's first try with its commit, and a decision period's
ticks and routine replans in one call.

:meth:`envs.planning.executor.Executor.run_period` chooses the goal of the agent's behaviour in
Python (it reads the scene the agent saw) and hands the rest of the period to :func:`run_ticks`.
That kernel does what the executor's Python loop did, in the same order and with the same
arithmetic, so an episode keeps its bits (``tests/test_period.py`` runs that loop beside it):

- the decision's first try (:func:`_first_plan`, the planner's first try of the goal) and its
  commit: the world's committed path, the executor's Frenet rows and lane state;
- the world's ticks up to the next replan (:func:`envs.sim.world.advance_ticks`), watching the goal
  lane for cut-ins and hard braking; stop on a collision, off road, or the finish line (tick
  by tick near it);
- at a replan (on schedule or on a trigger): read the least TTC/TIV to the ego's leader and
  follower, settle a lane change that is complete, take the goal in force (or the behaviour in
  force's own goal), and plan and commit it as at the decision.

A first try that finds nothing hands back before anything changes (:data:`DECISION_FALLS_BACK`,
:data:`FALL_BACK`): the executor then plans in Python, along the planner's fallback chain with
its reasons, and calls the kernel again for the rest of the period. The books of the period
(:data:`BOOKS`) and the executor's lane state (:data:`LANE`) travel as small arrays the kernel
updates in place. ``Executor.decide`` and ``Executor.replan`` are the same call with no ticks.
Per step of medium traffic this leaves about a quarter of the time in Python
(the goal, the scene, the observation, ``info``), down from about a third.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from envs.planning.jmt import straddle_run
from envs.planning.pipeline import plan_goal
from envs.planning.replan_rules import change_complete, replan_goal
from envs.planning.safety import snapshot_rows
from envs.sim.lanes import lane_centre, lane_of
from envs.sim.primitives import KERNEL_ONLY, Specialised, copy_rows
from envs.sim.scene import conflict_times, least_time
from envs.sim.traffic_tick import signalled_rates
from envs.sim.world import (
    EV_COLLISION,
    EV_HARD_BRAKE,
    EV_OFF_ROAD,
    EV_TICKS,
    EV_TRIGGER,
    MAX_ACCEL,
    MAX_JERK,
    PROGRESS,
    SPEED,
    STRADDLE,
    CommittedPath,
    D,
    S,
    Watch,
    advance_ticks,
    joined_path,
)

# what the kernel returns
DONE, FALL_BACK, STRANDED, DECISION_FALLS_BACK = 0, 1, 2, 3

# layout of the period's books (float64), as PeriodResult keeps them
B_TICKS, B_COLLISION, B_OFF_ROAD, B_HARD_BRAKES, B_MAX_ACCEL, B_MAX_JERK, B_MIN_TTC, B_MIN_TIV = range(8)
BOOKS = 8

# layout of the executor's lane state (int64): the home lane, the manoeuvre (-1: none), the goal in
# force (-1: none; its target speed travels beside it), the plans made, and the world's clock
L_HOME, L_FROM, L_TO, L_MANOEUVRE, L_GOAL, L_GOAL_LANE, L_KEEP_SPEED, L_PLANS, L_WORLD_TICKS, L_TICK0, L_LAST_PLAN = \
    range(11)
LANE = 11

_LANE_SHIFT = np.array((0, -1, 1, -1, 1), dtype=np.int64)  # Behaviour.lane_shift by action number


class PeriodConstants(NamedTuple):
    """What the executor fixes once for its periods (from the env config and the road)."""

    dt: float               # s, one tick
    v_limit: float          # m/s
    replan_ticks: int       # ticks between scheduled replans
    latency: int            # committed points kept while the planner thinks
    watch_range: float      # m, |Δs| of the cars watched for a trigger
    brake_trigger: float    # m/s²
    conflict_range: float   # m, the reach of the TTC/TIV reads
    traffic_range: float    # m, the reach of the planner's traffic snapshot
    loop_length: float      # m, the road's length (Road.length)
    lane_width: float       # m
    lanes: int
    half_width: float       # m, half the ego's width
    ego_length: float       # m
    lane_done: float        # m, a lane change is complete within this of the target lane's centre ...
    lane_done_rate: float   # m/s, ... moving sideways slower than this
    tiv_min: float          # s, the safety rules' time gap


@njit(cache=True, error_model="numpy", nogil=True)
def planning_arrays(ring, newest, kept, run_ticks, lanes, half_width, traffic, road, ego_s, reach):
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
    for i in range(k):
        history[m + i, 0], history[m + i, 1] = kept[i, 0], kept[i, 1]
    straddle = straddle_run(run_ticks, kept[:, 3], road[4], lanes, half_width)
    return history, straddle, snapshot_rows(traffic, road, ego_s, reach)


@njit(cache=True, error_model="numpy", nogil=True, inline="always", **KERNEL_ONLY)
def _first_plan(ring, newest, kept, run_ticks, lanes, half_width, traffic, road, ego_s, reach, start, lead_time,
                goal, setup, rows_kept, loop_length):
    """A plan's common case in one compiled call: the :class:`PlanningState`'s arrays
    (:func:`planning_arrays`), the plan of ``goal`` (a GoalSpec) from them
    (:func:`envs.planning.pipeline.plan_goal`, the planner's first try), and what committing it
    makes: the world's committed path (:func:`envs.sim.world.joined_path`) and the executor's
    Frenet rows (``rows_kept``, now to the start, then the plan's): (found, path, rows)."""
    history, straddle, rows = planning_arrays(ring, newest, kept, run_ticks, lanes, half_width, traffic, road,
                                               ego_s, reach)
    snapshot = (rows[0], rows[1], rows[2], rows[3], rows[4], rows[5], rows[6])  # a TrafficSnapshot
    found, states, xy = plan_goal(start, snapshot, lead_time, goal, history, straddle, setup)
    if found:
        finite, path = joined_path(kept, states[:, 0], states[:, 3], xy, loop_length)
        if finite:
            k = rows_kept.shape[0]
            plan_rows = np.empty((k + states.shape[0], 6))
            copy_rows(plan_rows, np.int64(0), rows_kept)
            copy_rows(plan_rows, k, states)
            return True, path, plan_rows
    return False, np.empty((0, 4)), np.empty((0, 6))


@njit(cache=True, error_model="numpy", **KERNEL_ONLY)
def _add_conflicts(books, ego, constants, cars):
    """The least TTC and TIV to the ego's leader and follower in its lane
    (:func:`envs.sim.scene.lane_conflicts`), into the books (NaN for None)."""
    lane = lane_of(ego[D], constants.lane_width, constants.lanes)
    n = cars.d.shape[0]
    ttc, tiv = conflict_times(cars.s[:n], cars.d, cars.length[:n], cars.width, cars.v[:n], ego[S],
                               constants.ego_length, ego[SPEED], constants.loop_length, constants.lane_width, lane,
                               constants.conflict_range)
    books[B_MIN_TTC] = least_time(books[B_MIN_TTC], ttc)
    books[B_MIN_TIV] = least_time(books[B_MIN_TIV], tiv)


@njit(cache=True, error_model="numpy")
def replan_state_goal(lane, goal_speed, now, speed, constants):
    """``Planner.replan_goal`` on the lane state: the manoeuvre settled once complete (in
    ``lane``), and the goal to plan (behaviour, lane, target speed, keep speed), by the rules of
    :mod:`envs.planning.replan_rules`."""
    c = constants
    if lane[L_MANOEUVRE] >= 0 and change_complete(lane[L_TO], now[3], now[4], c.lane_width, c.lane_done,
                                                  c.lane_done_rate):
        lane[L_HOME], lane[L_MANOEUVRE] = lane[L_TO], -1
    return replan_goal(lane[L_MANOEUVRE], lane[L_TO], lane[L_HOME], lane[L_GOAL], lane[L_GOAL_LANE], goal_speed,
                       lane[L_KEEP_SPEED] != 0, speed, c.v_limit)


@njit(cache=True, error_model="numpy", inline="always", **KERNEL_ONLY)
def _first_try(settled, behaviour, goal_lane, speed, keep_speed, lane, plan, ego, committed, cars, drivers, geometry,
               model, constants, frame, setup):
    """Plan the goal (behaviour, lane, target speed, keep speed) from the ``settled`` lane state as
    ``Planner.plan`` would plan it on the full planning state, and commit it: the world's
    path, the executor's rows and its lane state (``lane``). (found, committed path, rows)."""
    c = constants
    path = committed.path
    first = committed.next_index[0]
    keep = min(c.latency, path.shape[0] - first)  # Executor._kept
    now = lane[L_WORLD_TICKS] - lane[L_TICK0]
    begins_change = settled[L_MANOEUVRE] < 0 and goal_lane != settled[L_HOME]
    spec = (lane_centre(goal_lane, c.lane_width), speed, keep_speed, begins_change, c.tiv_min)  # Planner.goal_spec
    n = cars.d.shape[0]
    d_dot = np.empty(n)
    signalled_rates(cars, drivers, geometry, model, d_dot)
    traffic = (cars.s[:n], cars.d, cars.v[:n], cars.lane, cars.length[:n], cars.width, d_dot)  # traffic_arrays
    found, new_path, new_rows = _first_plan(
        committed.history, committed.newest[0], path[first:first + keep], int(round(ego[STRADDLE] / c.dt)), c.lanes,
        c.half_width, traffic, frame, ego[S], c.traffic_range, plan[now + keep], keep * c.dt, spec, setup,
        plan[now:now + keep + 1], c.loop_length)
    if not found:
        return False, committed, plan
    committed.next_index[0] = 0
    for j in range(L_GOAL):
        lane[j] = settled[j]
    if _LANE_SHIFT[behaviour] != 0 and settled[L_MANOEUVRE] < 0:  # Planner.manoeuvre_after: one begins
        lane[L_FROM], lane[L_TO], lane[L_MANOEUVRE] = settled[L_HOME], goal_lane, behaviour
    lane[L_GOAL], lane[L_GOAL_LANE], lane[L_KEEP_SPEED] = behaviour, goal_lane, 1 if keep_speed else 0
    lane[L_PLANS] += 1
    lane[L_TICK0] = lane[L_LAST_PLAN] = lane[L_WORLD_TICKS]
    return True, CommittedPath(new_path, committed.next_index, committed.history, committed.newest), new_rows


@njit(cache=True, error_model="numpy", nogil=True)
def run_ticks(ticks, goal_distance, constants, decision, lane, goal_speed, books, plan, rows, ego, committed, rules,
              events, pieces, cars, drivers, geometry, model, scratch, planner):
    """The decision's first try (``decision``: behaviour, goal lane, target speed, keep speed,
    and the lane state settled as :data:`LANE`; behaviour -1: none), then up to ``ticks`` ticks
    of the period (the module docstring), planning with ``planner`` (the road frame of
    ``safety.road_frame``, the planner's setup): (what ended the call, the committed path, the
    executor's Frenet rows, the goal in force's target speed, the ticks run in this call)."""
    c = constants
    frame, setup = planner
    done = np.int64(0)  # (a plain 0 would also type advance_ticks for a literal first row: a second compile)
    # the try to plan next (the decision's, then each replan's): one call site, compiled once
    settled, behaviour, goal_lane, speed, keep_speed = decision[4], decision[0], decision[1], decision[2], decision[3]
    pending, deciding = decision[0] >= 0, decision[0] >= 0
    status = DONE
    while True:
        if pending:
            pending = False
            found, committed, plan = _first_try(settled, behaviour, goal_lane, speed, keep_speed, lane, plan, ego,
                                                committed, cars, drivers, geometry, model, c, frame, setup)
            if not found:
                if deciding:
                    return DECISION_FALLS_BACK, committed.path, plan, goal_speed, done
                status = FALL_BACK  # the executor replans with the fallback chain, then calls again
                break
            goal_speed = speed
        deciding = False
        if not books[B_TICKS] < ticks:
            break
        remaining = committed.path.shape[0] - committed.next_index[0]
        if remaining == 0:
            status = STRANDED
            break
        since_plan = lane[L_WORLD_TICKS] - lane[L_LAST_PLAN]
        chunk = min(max(c.replan_ticks - since_plan, 1), ticks - int(books[B_TICKS]))
        if ego[PROGRESS] + chunk * c.v_limit * c.dt >= goal_distance:
            chunk = 1  # near the finish line: tick by tick, to stop on it
        chunk = min(chunk, remaining)
        watched = lane[L_GOAL_LANE] if lane[L_GOAL] >= 0 else lane[L_HOME]  # Executor.goal_lane
        watch = Watch(True, watched, c.watch_range, c.brake_trigger)
        advance_ticks(chunk, ego, committed, rules, watch, events, rows, pieces, cars, drivers, geometry, model, scratch,
                      done)
        n = events[EV_TICKS]
        done += n
        lane[L_WORLD_TICKS] += n
        books[B_TICKS] += n
        books[B_MAX_ACCEL] = max(books[B_MAX_ACCEL], ego[MAX_ACCEL])
        books[B_MAX_JERK] = max(books[B_MAX_JERK], ego[MAX_JERK])
        books[B_COLLISION] = 1.0 if events[EV_COLLISION] > 0 or books[B_COLLISION] > 0 else 0.0
        books[B_OFF_ROAD] = 1.0 if events[EV_OFF_ROAD] > 0 or books[B_OFF_ROAD] > 0 else 0.0
        books[B_HARD_BRAKES] += events[EV_HARD_BRAKE]
        if events[EV_COLLISION] > 0 or events[EV_OFF_ROAD] > 0 or ego[PROGRESS] >= goal_distance:
            break
        since_plan = lane[L_WORLD_TICKS] - lane[L_LAST_PLAN]
        if books[B_TICKS] < ticks and (events[EV_TRIGGER] > 0 or since_plan >= c.replan_ticks):
            _add_conflicts(books, ego, c, cars)
            if lane[L_GOAL] < 0:
                continue  # nothing planned yet: nothing to replan
            now = lane[L_WORLD_TICKS] - lane[L_TICK0]
            settled = lane.copy()
            behaviour, goal_lane, speed, keep_speed = replan_state_goal(settled, goal_speed, plan[now], ego[SPEED], c)
            pending = True
    if status != FALL_BACK:
        _add_conflicts(books, ego, c, cars)
    return status, committed.path, plan, goal_speed, done


run_ticks_specialised = Specialised(run_ticks)
""":func:`run_ticks` through its one compiled specialisation (the groups' types are fixed: see ``Specialised``)."""
