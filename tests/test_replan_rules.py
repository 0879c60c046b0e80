"""The replan's goal rule, once: the executor's compiled period and the Python planner must pick
the same goal from the same lane state (``envs.planning.replan_rules``)."""

from __future__ import annotations

import numpy as np

from envs.env import HighwayLoopEnv
from envs.planning.behaviour import Behaviour, Goal, Manoeuvre
from envs.planning.period import (
    L_FROM,
    L_GOAL,
    L_GOAL_LANE,
    L_HOME,
    L_KEEP_SPEED,
    L_MANOEUVRE,
    L_TO,
    LANE,
    replan_state_goal,
)


def random_states(rng: np.random.Generator, planner, base, n: int):
    """n lane states around the settling thresholds, from the lane state ``base``: (planning
    state, goal in force, the period's lane array)."""
    width = float(planner.road.lane_width)
    for _ in range(n):
        home = int(rng.integers(0, 3))
        behaviour = Behaviour(int(rng.integers(0, 5)))
        changing = bool(rng.integers(0, 2)) and behaviour.is_lane_change and 0 <= home + behaviour.lane_shift < 3
        to_lane = home + behaviour.lane_shift if changing else home
        manoeuvre = Manoeuvre(home, to_lane, behaviour) if changing else None
        now = base.now.copy()
        # near the target lane's centre and at slow lateral rates about half the time
        now[3] = (to_lane + 0.5) * width + rng.normal(0.0, 2.0 * planner.lane_done)
        now[4] = rng.normal(0.0, 2.0 * planner.lane_done_rate)
        speed = float(rng.uniform(0.0, 25.0))
        goal = Goal(Behaviour(int(rng.integers(0, 5))), int(rng.integers(0, 3)), float(rng.uniform(0.0, 25.0)),
                    bool(rng.integers(0, 2)))
        if rng.random() < 0.4:  # the goal in force is the one the behaviour in force keeps
            goal = Goal(behaviour if changing else Behaviour.ACC, to_lane, goal.target_speed, goal.keep_speed)
        state = base._replace(now=now, speed=speed, home_lane=home, manoeuvre=manoeuvre)
        lane = np.zeros(LANE, dtype=np.int64)
        lane[L_HOME], lane[L_FROM], lane[L_TO] = home, home, to_lane
        lane[L_MANOEUVRE] = int(behaviour) if changing else -1
        lane[L_GOAL], lane[L_GOAL_LANE], lane[L_KEEP_SPEED] = int(goal.behaviour), goal.lane, int(goal.keep_speed)
        yield state, goal, lane


def test_the_period_and_the_planner_replan_to_the_same_goal():
    """On 2,000 lane states (lane changes complete or not, goals in force kept or replaced) the
    compiled period's replan settles the same lane state and picks the same goal, bit for bit, as
    ``Planner.replan_goal``."""
    env = HighwayLoopEnv()
    env.reset(seed=0)
    ex = env.unwrapped.executor
    planner, constants = ex.planner, ex._constants
    rng = np.random.default_rng(7)
    settled_seen, kept_seen, total = 0, 0, 0
    for state, goal, lane in random_states(rng, planner, ex.lane_state(), 2000):
        py_state, py_behaviour, py_goal = planner.replan_goal(state, goal)
        behaviour, goal_lane, speed, keep = replan_state_goal(lane, goal.target_speed, state.now, state.speed,
                                                              constants)
        assert (behaviour, goal_lane, keep) == (int(py_behaviour), py_goal.lane, py_goal.keep_speed)
        assert np.float64(speed).tobytes() == np.float64(py_goal.target_speed).tobytes()
        assert lane[L_HOME] == py_state.home_lane
        assert (lane[L_MANOEUVRE] >= 0) == (py_state.manoeuvre is not None)
        settled_seen += state.manoeuvre is not None and py_state.manoeuvre is None
        kept_seen += py_goal is goal
        total += 1
    assert total == 2000
    assert settled_seen > 50 and kept_seen > 100  # both branches of the rule were exercised
    env.close()
