"""One goal's plan in one compiled call: steps 2–4 of the planner (see :mod:`envs.planning.planner`).

:func:`plan_goal` predicts the traffic to the start of the trajectory, refuses a lane change
that is blocked, caps the speed to the curvature ahead, finds the goal lane's leader, builds
the candidates and their cost, and then takes them cheapest first: each is vetted by the safety
filter, checked against the per-tick limits on its map points, sampled, and checked against the
simulator's smoothed limits. The first that passes everything is the plan.

The pieces are the compiled insides of the public functions (``predict``, ``lane_change_blocked``,
``build_candidates``, ``vet_candidates``, ``check_candidates``, ``sample_states``, ``Road.to_xy``,
``smoothed_accel_jerk``), so a plan has the same bits as those functions called one after
another on every candidate, cheapest first (``tests/test_executor.py`` holds them to it). Only
the work differs: each candidate is looked at only as far as it takes to fail it, and none after
the first that passes. (The planner used to vet and check ``executor.vet_batch`` candidates at a
time; a batch was never reordered, so its first that passed was this plan too, and the setting
no longer changes anything.)

The groups cross into the kernel as plain tuples (numba's fast dispatch); :class:`PlanSetup`
names what the planner fixes once, :class:`GoalSpec` what one plan asks for.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from envs.planning.candidates import candidate_arrays, goal_leader, speed_cap
from envs.planning.jmt import joined_history, legal_points
from envs.planning.safety import behind_in_lane, change_blocked, first_conflict, predict_positions, predicted_footprints
from envs.sim.primitives import KERNEL_ONLY


class PlanSetup(NamedTuple):
    """What the planner fixes once: the road, the rules, the candidate grid, the checks."""

    road: tuple            # jmt.RoadPieces as a plain tuple (cx, cy, step, lane_width, lanes)
    loop_length: float     # m
    ego: tuple             # EgoSize (length, width) [m]
    rules: tuple           # SafetyRules as a plain tuple
    safety_filter: bool    # vet the candidates (and refuse blocked lane changes)
    vet_times: np.ndarray  # s from the start at which candidates are vetted
    keep_times: np.ndarray     # s, lateral times back to the lane centre
    change_times: np.ndarray   # s, lateral times of a lane change
    longitudinal_times: np.ndarray  # s
    speed_offsets: np.ndarray  # m/s
    following: tuple       # candidates.Following
    weights: tuple         # candidates.CostWeights
    speed_cap: tuple       # candidates.SpeedCap
    lane_done: float       # m: farther than this from the goal lane's centre, the lateral times are a change's
    checks: tuple          # jmt.PlanChecks.plain()


class GoalSpec(NamedTuple):
    """What one plan asks for."""

    d_goal: float          # m, the centre of the goal lane
    target_speed: float    # m/s
    keep_speed: bool       # hold the start's ṡ instead of the target speed
    begins_change: bool    # the plan would begin a lane change (checked against lane_change_blocked)
    tiv_min: float         # s, the time gap the vetting asks for (the rules' own, or a fallback's)


@njit(cache=True, error_model="numpy", **KERNEL_ONLY)
def _goal_candidates(start, goal, cars, setup):
    """The candidate set for the goal from ``start`` and its cost: (cs, cd, T_s, T_d, cost)."""
    road, _, ego, _, _, vet_times, keep_times, change_times, long_times, offsets, following, weights, cap_rules, \
        lane_done, _ = setup
    d_goal, target_speed, keep_speed, _, _ = goal
    cars_s, cars_d, s_dot, _, _, length, _ = cars
    cx, cy, step, lane_width = road[0], road[1], road[2], road[3]
    cap = speed_cap(cx, cy, step, start[0], start[1], np.array((start[3], d_goal)), cap_rules)
    wanted = start[1] if keep_speed else target_speed
    target = cap if cap < wanted else wanted
    leader = goal_leader(cars_s, cars_d, s_dot, length, start[0], d_goal, lane_width, ego[0], cap)
    lateral = change_times if abs(start[3] - d_goal) > lane_done else keep_times
    return candidate_arrays(start, d_goal, (lateral, long_times, offsets), target, cap, leader, following, weights,
                         vet_times)


@njit(cache=True)
def cost_order(cost: np.ndarray) -> np.ndarray:
    """``np.argsort(cost, kind="stable")``: cheapest first, ties in index order, NaN last."""
    n = cost.shape[0]
    numbers = np.flatnonzero(cost == cost)
    order = np.empty(n, dtype=np.int64)
    m = numbers.shape[0]
    ranked = np.argsort(cost[numbers], kind="mergesort")
    for i in range(m):
        order[i] = numbers[ranked[i]]
    j = m
    for i in range(n):  # (elementwise: a slice assignment compiles its shape check's message)
        if cost[i] != cost[i]:
            order[j] = i
            j += 1
    return order


# nogil: envs stepped in threads of one process overlap here (training.vec_envs.ThreadVecEnv)
@njit(cache=True, error_model="numpy", nogil=True)
def plan_goal(start, snapshot, lead_time, goal, history_xy, straddle_ticks, setup):
    """The cheapest safe, legal trajectory for ``goal`` (a :class:`GoalSpec`) from ``start``
    (s, ṡ, s̈, d, ḋ, d̈), ``lead_time`` seconds after the traffic ``snapshot`` (a
    TrafficSnapshot), joined to ``history_xy`` after ``straddle_ticks`` ticks across a lane line
    (as :class:`envs.planning.planner.PlanningState` holds them), with ``setup`` a
    :class:`PlanSetup`: (found, its points (n, 6), its map points (n, 2))."""
    road, loop_length, ego, rules, safety_filter, vet_times, _, _, _, _, _, _, _, _, checks = setup
    d_goal, _, _, begins_change, tiv_min = goal
    snap_s, snap_d, s_dot, d_dot, d_goal_cars, length, width = snapshot
    cars_s, cars_d = predict_positions(snap_s, snap_d, s_dot, d_dot, d_goal_cars, loop_length, start[0], lead_time)
    cars = (cars_s, cars_d, s_dot, d_dot, d_goal_cars, length, width)
    if safety_filter and begins_change and change_blocked(start[0], start[1], d_goal, road[3], cars_s, cars_d, s_dot,
                                                          length, ego[0], rules):
        return False, np.empty((0, 6)), np.empty((0, 2))
    candidates = _goal_candidates(start, goal, cars, setup)
    cs, cd, T_s, T_d, cost = candidates
    vetting = safety_filter and cars_s.shape[0] > 0
    behind = behind_in_lane(start[0], start[3], cars_s, cars_d, width, ego[1], rules[5])
    footprints = predicted_footprints(vet_times if vetting else vet_times[:0], cars)
    vet_rules = (rules[0], rules[1], tiv_min, rules[3], rules[4], rules[5])
    joined = joined_history(history_xy, checks[0])
    for k in cost_order(cost):
        if vetting and first_conflict(cs[k], cd[k], T_s[k], T_d[k], vet_times, footprints, s_dot, behind, ego,
                                      vet_rules, loop_length) >= 0:
            continue
        ok, states, xy = legal_points((cs, cd, T_s, T_d), k, joined, history_xy.shape[0], straddle_ticks, checks)
        if ok:
            return True, states, xy
    return False, np.empty((0, 6)), np.empty((0, 2))
