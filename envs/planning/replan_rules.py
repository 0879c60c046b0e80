"""The planner's rules on the lane state, written once: when a lane change is complete, which
behaviour a replan carries on, and the goal it plans.

Compiled, so that the executor's compiled period (:mod:`envs.planning.period`) and the Python
planner (``Planner.settled``, ``Planner.replan_goal``, ``Planner.goal_for``, which the Udacity
bridge drives) call the very same functions. Behaviours travel as their action numbers (the
contract's: 0 ACC, 1/2 accelerating lane change left/right, 3/4 plain lane change left/right),
"no manoeuvre" as −1.
"""

from __future__ import annotations

from numba import njit

from envs.sim.lanes import lane_centre

ACC, ACCEL_LANE_CHANGE_LEFT, ACCEL_LANE_CHANGE_RIGHT = 0, 1, 2  # Behaviour's numbers (the contract's)


@njit(cache=True, error_model="numpy")
def change_complete(to_lane: int, d: float, d_rate: float, lane_width: float, lane_done: float,
                    lane_done_rate: float) -> bool:
    """Whether a lane change to ``to_lane`` is complete: the ego within ``lane_done`` [m] of the
    lane's centre, moving sideways slower than ``lane_done_rate`` [m/s]."""
    return abs(d - lane_centre(to_lane, lane_width)) < lane_done and abs(d_rate) < lane_done_rate


@njit(cache=True, error_model="numpy")
def goal_without_scene(behaviour: int, speed: float, v_limit: float) -> tuple[float, bool]:
    """Target speed [m/s] and keep-speed flag of ``behaviour``'s goal when no scene is read: ACC
    and the accelerating lane changes aim at the limit, a plain lane change holds ``speed``."""
    if behaviour == ACC or behaviour == ACCEL_LANE_CHANGE_LEFT or behaviour == ACCEL_LANE_CHANGE_RIGHT:
        return v_limit, False
    return speed, True


@njit(cache=True, error_model="numpy")
def replan_goal(manoeuvre: int, to_lane: int, home_lane: int, goal_behaviour: int, goal_lane: int,
                goal_speed: float, goal_keep_speed: bool, speed: float,
                v_limit: float) -> tuple[int, int, float, bool]:
    """The goal a replan plans, from a settled lane state (``manoeuvre`` −1: none): the behaviour
    in force (the lane change in progress, else ACC) towards its lane; the goal in force
    (``goal_*``) stands if it is that behaviour's, else the behaviour's goal without a scene
    (:func:`goal_without_scene`). (behaviour, lane, target speed, keep speed)."""
    behaviour = manoeuvre if manoeuvre >= 0 else ACC
    lane = to_lane if manoeuvre >= 0 else home_lane
    if goal_behaviour == behaviour and goal_lane == lane:
        return behaviour, lane, goal_speed, goal_keep_speed
    target, keep = goal_without_scene(behaviour, speed, v_limit)
    return behaviour, lane, target, keep
