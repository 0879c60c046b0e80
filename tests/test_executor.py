"""The executor and the planner on hand-placed scenes: every step of the fallback chain forced,
lane changes refused, aborted and completed, what a decision period reports, and planning
without a World; and the compiled plan against the public functions it is made of.

Scenes: the default road, the ego at 20 m/s in lane 1 (d = 6 m) at its start (s = 124.8 m), the
traffic cars placed by writing their public arrays (s, d, v, lane) and kept from changing lanes.
Every check is on what the world executed or holds committed, measured here.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers HighwayLoop-v0)
from envs.config import env_config
from envs.planning import jmt
from envs.planning.behaviour import Behaviour, Goal, Manoeuvre
from envs.planning.candidates import Leader, ManoeuvreTimes, build_candidates
from envs.planning.executor import Executor
from envs.planning.planner import Planner, PlanningState
from envs.planning.safety import (TrafficSnapshot, behind_in_ego_lane, lane_change_blocked, predict,
                                  vet_candidates)
from envs.sim.world import World

DT = 0.02
SPEED = 20.0
NO_LANE_CHANGES = {"preset": "light", "mobil": {"threshold": 1000.0}}  # placed cars stay in their lanes


def scene(road, cars=(), speed=SPEED, lane=1, **config):
    """World and executor with the ego at ``speed`` in ``lane`` and cars at (Δs, d, v) from it."""
    cfg = env_config({"vehicles_count": len(cars), "traffic": NO_LANE_CHANGES,
                      "ego": {"initial_speed": speed, "initial_lane": lane}, **config})
    world = World(road, cfg, np.random.default_rng(0))
    for i, (ds, d, v) in enumerate(cars):
        place(world, i, ds, d, v)
    return world, Executor(world, cfg)


def place(world, i, ds, d, v):
    tr = world.traffic
    tr.s[i] = world.road.wrap(world.s + ds)
    tr.d[i] = d
    tr.v[i] = v
    tr.lane[i] = world.road.lane_of(d)


def bumper(world, i, gap):
    """Δs of car i's centre ``gap`` metres ahead of the ego's front bumper."""
    return gap + 0.5 * (world.traffic.length[i] + world.ego_length)


def committed_speed(world) -> np.ndarray:
    """Speeds [m/s] between the committed points (finite differences of their map points)."""
    xy = np.vstack([world.executed_xy(1), world.pending()[:, :2]])
    return np.linalg.norm(np.diff(xy, axis=0), axis=1) / DT


def drive(executor, behaviour=Behaviour.ACC, periods=1, ticks=50):
    return [executor.run_period(behaviour, None, ticks) for _ in range(periods)]


# --- the fallback chain, one step at a time -----------------------------------------------------

def test_a_lane_change_with_a_car_alongside_is_refused_for_acc(road):
    world, ex = scene(road, cars=[(0.0, 2.0, SPEED)])
    out = ex.decide(Behaviour.LANE_CHANGE_LEFT, None)
    assert out.executed == Behaviour.ACC and out.overridden
    assert out.reason == "refused LANE_CHANGE_LEFT: no safe trajectory"
    assert ex.manoeuvre is None and ex.home_lane == 1
    assert np.all(np.abs(world.pending()[:, 3] - 6.0) < 0.01)  # the committed points keep the lane
    # without the filter the same change is planned: it was the filter that refused it
    world, ex = scene(road, cars=[(0.0, 2.0, SPEED)], safety_filter=False)
    out = ex.decide(Behaviour.LANE_CHANGE_LEFT, None)
    assert out.executed == Behaviour.LANE_CHANGE_LEFT and not out.overridden
    assert world.pending()[-1, 3] == pytest.approx(2.0, abs=0.05)


def test_a_lane_change_behind_a_close_new_leader_is_refused(road):
    """Nobody alongside, but the target lane's car just ahead would be under the time gap however
    the ego slowed down while changing."""
    world, ex = scene(road, cars=[(0.0, 10.0, SPEED)])
    place(world, 0, bumper(world, 0, 1.0), 10.0, SPEED)
    out = ex.decide(Behaviour.ACCEL_LANE_CHANGE_RIGHT, None)
    assert out.executed == Behaviour.ACC and out.reason == "refused ACCEL_LANE_CHANGE_RIGHT: no safe trajectory"
    assert np.all(np.abs(world.pending()[:, 3] - 6.0) < 0.01)


def test_a_lane_change_under_way_is_aborted_back_to_the_lane_it_left(road):
    world, ex = scene(road, cars=[(-300.0, 2.0, SPEED)])
    began = ex.run_period(Behaviour.LANE_CHANGE_LEFT, None, 30)
    assert began.executed == Behaviour.LANE_CHANGE_LEFT and began.lane_change_began
    assert ex.manoeuvre == Manoeuvre(1, 0, Behaviour.LANE_CHANGE_LEFT)
    d_then = world.d
    assert 2.0 < d_then < 6.0 - 0.1  # on its way left
    place(world, 0, 0.0, 2.0, world.speed)  # a car appears alongside in the target lane
    result = ex.run_period(Behaviour.ACC, None, 50)
    assert result.executed == Behaviour.ACC and result.overridden
    assert result.reason.startswith("aborted LANE_CHANGE_LEFT: no safe trajectory")
    assert ex.manoeuvre is None and ex.home_lane == 1
    drive(ex, periods=3)
    assert world.d == pytest.approx(6.0, abs=0.1) and ex.home_lane == 1


@pytest.mark.parametrize("gap", [14.0, 18.0])
def test_a_slow_car_cutting_in_behind_a_lane_change_has_it_carried_through(road, gap):
    """Half-way into lane 0, a car at 5 m/s cuts in ahead in the lane the ego is leaving, with a
    car close behind in the target lane: the lane it left has nothing collision-free (its
    emergency stop ran into that car), so the change goes on below the time gap, and the ego
    passes without touching anyone."""
    world, ex = scene(road, cars=[(-300.0, 2.0, SPEED), (300.0, 6.0, SPEED)])
    ex.run_period(Behaviour.LANE_CHANGE_LEFT, None, 60)
    assert 4.5 < world.d < 5.5                      # still mostly in lane 1
    place(world, 1, bumper(world, 1, gap), 6.0, 5.0)
    place(world, 0, -(6.0 + 0.5 * (world.traffic.length[0] + world.ego_length)), 2.0, SPEED)  # 0.3 s behind
    first = ex.run_period(Behaviour.ACC, None, 50)
    assert first.reason.startswith("LANE_CHANGE_LEFT carried through below the 0.5 s time gap")
    later = drive(ex, periods=4)
    assert not any(r.collision for r in [first, *later])            # measured by the world, tick by tick
    assert road.ds(world.traffic.s[1], world.s) < 0                 # the slow car is behind now


def test_a_car_cut_in_close_ahead_gives_acc_below_the_time_gap(road):
    """A leader at 0.3 s: no trajectory keeps 0.5 s at once, so ACC is vetted for collisions only
    and opens the gap again."""
    world, ex = scene(road, cars=[(0.0, 6.0, SPEED)])
    gap0 = 6.0
    place(world, 0, bumper(world, 0, gap0), 6.0, SPEED)
    out = ex.decide(Behaviour.ACC, None)
    assert out.executed == Behaviour.ACC
    assert out.reason == "ACC below the 0.5 s time gap: no safe trajectory for ACC"
    speed = committed_speed(world)
    assert speed[-1] < SPEED - 1.0  # it drops back
    # the gap to the leader (at its constant speed) at the end of the committed points has grown
    ahead = world.traffic.s[0] + SPEED * DT * world.remaining
    gap_end = road.ds(ahead, world.pending()[-1, 2]) - 0.5 * (world.traffic.length[0] + world.ego_length)
    assert gap_end > gap0 + 2.0


def test_a_car_touching_distance_ahead_leaves_only_the_emergency_stop(road):
    world, ex = scene(road, cars=[(0.0, 6.0, SPEED)])
    place(world, 0, bumper(world, 0, 1.5), 6.0, SPEED)
    out = ex.decide(Behaviour.ACC, None)
    assert out.executed == Behaviour.ACC
    assert out.reason == "emergency stop: no safe trajectory for ACC"
    speed = committed_speed(world)
    assert np.all(np.diff(speed) <= 1e-6)  # braking all the way
    assert speed[-1] < 0.2 * SPEED
    assert np.all(np.abs(world.pending()[:, 3] - 6.0) < 0.01)  # in its lane


def test_with_no_legal_stop_either_the_previous_path_is_kept(road):
    no_stop = {"emergency_times": [0.5], "last_resort_times": [0.5]}  # too short for a legal stop from 20 m/s
    world, ex = scene(road, cars=[(-300.0, 6.0, SPEED)], executor=no_stop)
    assert ex.decide(Behaviour.ACC, None).reason is None
    committed = world.pending().copy()
    place(world, 0, bumper(world, 0, 1.5), 6.0, SPEED)
    out = ex.decide(Behaviour.ACC, None)
    assert out.executed == Behaviour.ACC
    assert out.reason == "kept the previous path: no legal trajectory for ACC"
    assert np.array_equal(world.pending(), committed)


def test_a_lane_change_to_no_lane_is_acc(road):
    world, ex = scene(road, lane=0)
    result = ex.run_period(Behaviour.ACCEL_LANE_CHANGE_LEFT, None, 50)
    assert result.executed == Behaviour.ACC and result.reason == "no lane to the left"
    assert not result.lane_change_began and world.d == pytest.approx(2.0, abs=0.01)


# --- a lane change carried through ----------------------------------------------------------------

def test_a_lane_change_goes_through_and_completes(road):
    world, ex = scene(road, record_trace=True)
    first = ex.run_period(Behaviour.LANE_CHANGE_RIGHT, None, 50)
    assert first.executed == Behaviour.LANE_CHANGE_RIGHT and not first.overridden and first.lane_change_began
    assert ex.manoeuvre == Manoeuvre(1, 2, Behaviour.LANE_CHANGE_RIGHT) and ex.home_lane == 1
    # a different request mid-manoeuvre is overridden: the change is carried through
    second = ex.run_period(Behaviour.LANE_CHANGE_LEFT, None, 50)
    assert second.executed == Behaviour.LANE_CHANGE_RIGHT and "carried through" in second.reason
    results = drive(ex, periods=3)
    assert not any(r.overridden for r in results)
    assert ex.manoeuvre is None and ex.home_lane == 2
    d = world.take_trace()["d"]
    assert d[0] < 6.2 and d[-1] == pytest.approx(10.0, abs=0.1)
    peak = int(np.argmax(d))
    assert np.all(np.diff(d[:peak + 1]) > 0.0) and d.max() < 10.01  # rightwards, settling within 1 cm
    across = np.abs(d - 8.0) < 0.5 * world.ego_width
    assert 0 < across.sum() * DT < 3.0  # over the line once, for under the 3 s limit


# --- what a decision period reports ---------------------------------------------------------------

def test_period_ticks_progress_and_extremes_are_those_executed(road):
    world, ex = scene(road, record_trace=True)
    s0, before = world.s, world.executed_xy(3)
    result = ex.run_period(Behaviour.ACC, None, 50)
    trace = world.take_trace()
    assert result.ticks == 50 == len(trace["t"])
    assert result.progress == pytest.approx(float(road.ds(trace["s"][-1], s0)), abs=1e-9)
    pts = np.vstack([before, np.column_stack([trace["x"], trace["y"]])])
    accel = np.linalg.norm(np.diff(pts, 2, axis=0), axis=1)[1:] / DT ** 2
    jerk = np.linalg.norm(np.diff(pts, 3, axis=0), axis=1) / DT ** 3
    assert result.max_accel == pytest.approx(accel.max(), rel=1e-9)
    assert result.max_jerk == pytest.approx(jerk.max(), rel=1e-9)
    assert not (result.collision or result.off_road or result.finished or result.overridden)
    assert result.min_ttc is None and result.min_tiv is None  # nobody around


def test_period_watches_the_least_time_gap_to_the_leader(road):
    world, ex = scene(road, cars=[(0.0, 6.0, 15.0)], record_trace=True)
    place(world, 0, bumper(world, 0, 40.0), 6.0, 15.0)
    result = ex.run_period(Behaviour.ACC, None, 50)
    trace = world.take_trace()
    gap = road.ds(trace["others"]["s"][:, 0], trace["s"]) - 0.5 * (world.traffic.length[0] + world.ego_length)
    tiv = gap / trace["speed"]
    assert tiv.min() - 1e-9 <= result.min_tiv <= tiv[-1] + 1e-9  # watched at replans and at the end
    assert result.min_ttc is not None and result.min_ttc > 0.0


def test_a_collision_ends_the_period_early(road):
    """Unvetted, a car stopped a metre ahead cannot be avoided; the period stops on the hit."""
    world, ex = scene(road, cars=[(0.0, 6.0, 0.0)], safety_filter=False, record_trace=True)
    place(world, 0, bumper(world, 0, 1.0), 6.0, 0.0)
    result = ex.run_period(Behaviour.ACC, None, 50)
    assert result.collision and result.ticks < 50
    assert len(world.take_trace()["t"]) == result.ticks


def test_the_period_stops_on_the_finish_line(road):
    world, ex = scene(road, record_trace=True)
    s0 = world.s
    result = ex.run_period(Behaviour.ACC, None, 50, goal_distance=10.0)
    trace = world.take_trace()
    assert result.finished and result.ticks == len(trace["t"]) < 50
    driven = road.ds(trace["s"], s0)
    assert driven[-1] >= 10.0 > driven[-2]  # the first tick past the line is the last


# --- planning without a World -----------------------------------------------------------------------

def lane_state(road, s0=500.0, speed=SPEED, lane=1, cars=()) -> PlanningState:
    """A car that has been driving its lane at ``speed`` (ṡ) and traffic as (Δs, d, ṡ)."""
    d0 = float(road.lane_center(lane))
    history = np.column_stack(road.to_xy(s0 + speed * DT * np.arange(-127, 1), np.full(128, d0)))
    start = np.array([s0, speed, 0.0, d0, 0.0, 0.0])
    n = len(cars)
    rows = np.array(cars, dtype=np.float64).reshape(n, 3)
    traffic = TrafficSnapshot(road.wrap(s0 + rows[:, 0]), rows[:, 1], rows[:, 2], np.zeros(n),
                              road.lane_center(road.lane_of(rows[:, 1])), np.full(n, 4.6), np.full(n, 1.9))
    return PlanningState(now=start, start=start, lead_time=0.0, history_xy=history, straddle_ticks=0,
                         speed=speed, home_lane=lane, manoeuvre=None, traffic=traffic)


def test_the_planner_plans_from_an_explicit_state_without_a_world(road):
    planner = Planner(road, env_config(), 4.8, 1.9)
    state = lane_state(road, cars=[(40.0, 6.0, 15.0)])
    decision = planner.decide(state, Behaviour.ACC)
    assert decision.executed == Behaviour.ACC and decision.reason is None and decision.manoeuvre is None
    plan = decision.plan
    assert plan.states.shape == (200, 6) and plan.xy.shape == (200, 2)
    np.testing.assert_allclose(plan.xy, np.column_stack(road.to_xy(plan.states[:, 0], plan.states[:, 3])),
                               atol=1e-9)
    pts = np.vstack([state.history_xy, plan.xy])  # joined to the points driven: smooth to the jerk
    assert np.linalg.norm(np.diff(pts, 2, axis=0), axis=1).max() / DT ** 2 <= 10.0
    assert np.linalg.norm(np.diff(pts, 3, axis=0), axis=1).max() / DT ** 3 <= 50.0
    # it follows the slower leader: still behind it, at about its speed, after the 4 s
    leader_end = 540.0 + 15.0 * 4.0
    assert plan.states[-1, 0] < leader_end - 4.7 - 5.0
    assert plan.states[-1, 1] == pytest.approx(15.0, abs=1.5)
    # pure: the same state gives the same plan
    again = planner.decide(state, Behaviour.ACC).plan
    assert np.array_equal(again.states, plan.states) and np.array_equal(again.xy, plan.xy)


def test_the_planner_begins_refuses_and_carries_through_lane_changes(road):
    planner = Planner(road, env_config(), 4.8, 1.9)
    free = planner.decide(lane_state(road), Behaviour.LANE_CHANGE_LEFT)
    assert free.executed == Behaviour.LANE_CHANGE_LEFT and free.manoeuvre == Manoeuvre(1, 0, Behaviour.LANE_CHANGE_LEFT)
    assert free.plan.states[-1, 3] == pytest.approx(2.0, abs=0.05) and free.home_lane == 1
    refused = planner.decide(lane_state(road, cars=[(0.0, 2.0, SPEED)]), Behaviour.LANE_CHANGE_LEFT)
    assert refused.executed == Behaviour.ACC and refused.reason.startswith("refused")
    assert refused.manoeuvre is None and refused.plan.states[-1, 3] == pytest.approx(6.0, abs=0.01)
    # settled in the target lane: the manoeuvre is complete and the new lane is home
    done = lane_state(road, lane=0)
    done = done._replace(manoeuvre=Manoeuvre(1, 0, Behaviour.LANE_CHANGE_LEFT), home_lane=1)
    replanned = planner.replan(done, Goal(Behaviour.LANE_CHANGE_LEFT, 0, SPEED, keep_speed=True))
    assert replanned.manoeuvre is None and replanned.home_lane == 0 and replanned.executed == Behaviour.ACC


# --- the compiled plan is the public functions' plan ------------------------------------------------

def reference_plan(planner: Planner, state: PlanningState, goal: Goal, tiv_min=None):
    """``Planner.plan`` the long way round: the public functions one after another, every
    candidate vetted and checked, numpy where the planner once used numpy. (states, xy) or None."""
    road, start = planner.road, state.start
    cars = predict(state.traffic, road, start[0], state.lead_time)
    d_goal = float(road.lane_center(goal.lane))
    begins_change = state.manoeuvre is None and goal.lane != state.home_lane
    if planner.safety_filter and begins_change and lane_change_blocked(start, d_goal, road.lane_width, cars,
                                                                       planner.ego.length, planner.rules):
        return None
    reach = max(start[1], planner.speed_cap_min_speed) * planner.horizon + planner.speed_cap_extra
    kappa = road.curvature(start[0] + np.linspace(0.0, reach, planner.speed_cap_samples))
    cap = (planner.v_limit - planner.speed_margin) / np.max(1.0 + kappa[:, None] * np.array([start[3], d_goal]))
    target = min(start[1] if goal.keep_speed else goal.target_speed, cap)
    ahead = cars.s - start[0]
    lead = np.flatnonzero((np.abs(cars.d - d_goal) < 0.5 * road.lane_width) & (ahead > 0))
    leader = Leader.none()
    if lead.size:
        k = lead[np.argmin(ahead[lead])]
        leader = Leader(float(cars.s[k]), float(min(cars.s_dot[k], cap)),
                        0.5 * float(cars.length[k] + planner.ego.length))
    lateral = planner.change_times if abs(start[3] - d_goal) > planner.lane_done else planner.keep_times
    grid = ManoeuvreTimes(lateral, planner.longitudinal_times, planner.speed_offsets)
    candidates, cost = build_candidates(start, d_goal, grid, float(target), float(cap), leader, planner.following,
                                        planner.weights, planner.vet_times)
    ordered = candidates.take(np.argsort(cost, kind="stable"))
    safe = np.ones(len(ordered.T_s), dtype=bool)
    if planner.safety_filter and len(cars.s):
        rules = planner.rules if tiv_min is None else planner.rules._replace(tiv_min=tiv_min)
        safe, _ = vet_candidates(ordered, planner.vet_times, cars, behind_in_ego_lane(start, cars, planner.ego.width,
                                                                                      planner.rules),
                                 planner.ego, rules, road.length)
    verdicts = jmt.check_candidates(ordered, planner.horizon_ticks, planner.dt, state.history_xy[-3:], planner.pieces,
                                    planner.limits, state.straddle_ticks)
    for k in np.flatnonzero(safe & verdicts.feasible):
        states = jmt.sample_states(ordered.cs[k], ordered.cd[k], ordered.T_s[k], ordered.T_d[k],
                                   planner.horizon_ticks, planner.dt)
        xy = np.column_stack(road.to_xy(states[:, 0], states[:, 3]))
        accel, jerk = jmt.smoothed_accel_jerk(state.history_xy, xy, planner.dt)
        if accel < planner.smoothed_accel_bound and jerk < planner.smoothed_jerk_bound:
            return states, xy
    return None


def test_the_compiled_plan_is_the_cheapest_that_the_public_functions_pass(road):
    """On the planning states of a heavy-traffic episode of random behaviours, for every goal the
    planner can be asked for (the requested lane changes, ACC, ACC below the time gap): the same
    plan, bit for bit, or none in both."""
    env = gym.make("HighwayLoop-v0", config={"traffic": "heavy"})
    env.reset(seed=3)
    executor = env.unwrapped.executor
    planner = executor.planner
    rng = np.random.default_rng(3)
    outcomes = {"plan": 0, "none": 0}
    for _ in range(40):
        state = executor.planning_state()
        asks = [(planner.goal_for(b, state), None) for b in Behaviour if planner.lane_available(state.home_lane,
                                                                                                 b.lane_shift)]
        asks.append((Goal(Behaviour.ACC, state.home_lane, planner.v_limit), 0.0))
        for goal, tiv_min in asks:
            plan = planner.plan(state, goal, tiv_min=tiv_min)
            expected = reference_plan(planner, state, goal, tiv_min)
            assert (plan is None) == (expected is None)
            if plan is not None:
                assert np.array_equal(plan.states, expected[0]) and np.array_equal(plan.xy, expected[1])
            outcomes["none" if plan is None else "plan"] += 1
        _, _, terminated, truncated, _ = env.step(int(rng.integers(len(Behaviour))))
        if terminated or truncated:
            env.reset(seed=4)
    assert outcomes["plan"] > 100 and outcomes["none"] > 5, outcomes


def test_the_compiled_first_try_commits_what_the_planners_decision_would():
    """Executor.decide / replan plan the first try and commit it in one compiled call; on copies
    of driven envs, that commits exactly what committing the planner's own decision on the full
    planning state does: the same outcome, lane state, goal, committed path and Frenet rows."""
    import copy

    env = gym.make("HighwayLoop-v0", config={"traffic": "heavy"})
    rng = np.random.default_rng(5)
    env.reset(seed=5)
    first_tries = fallbacks = 0
    for _ in range(80):
        u = env.unwrapped
        behaviour = Behaviour(int(rng.integers(5)))
        for replan in (False, True):
            fast, full = copy.deepcopy(u), copy.deepcopy(u)
            ex, ref = fast.executor, full.executor
            if replan:
                outcome = ex.replan()
                expected = ref._apply(ref.planner.replan(ref.planning_state(), ref.goal))
            else:
                outcome = ex.decide(behaviour, fast._scene())
                expected = ref._apply(ref.planner.decide(ref.planning_state(), behaviour, full._scene()))
            assert outcome == expected
            assert (ex.manoeuvre, ex.home_lane, ex.goal, ex.plans) == (ref.manoeuvre, ref.home_lane, ref.goal,
                                                                       ref.plans)
            np.testing.assert_array_equal(ex._plan, ref._plan)
            np.testing.assert_array_equal(fast.world.pending(), full.world.pending())
            # the fallback chain ran when the reason says a trajectory was missing
            fell_back = expected.overridden and "trajectory" in expected.reason
            first_tries += not fell_back
            fallbacks += fell_back
        _, _, terminated, truncated, _ = env.step(int(behaviour))
        if terminated or truncated:
            env.reset(seed=int(rng.integers(1000)))
    assert first_tries > 50 and fallbacks > 0, (first_tries, fallbacks)  # both paths were taken
