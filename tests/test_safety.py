"""The safety filter's rules on hand-placed cars: box overlap, the time gap to a leader, a new
follower, the lane-change-blocked rule, and the traffic snapshot and prediction they all use.

The ego is at s = 1000 m, 20 m/s, in lane 1 (d = 6) of a 3-lane road with 4 m lanes; every
candidate is built here from its boundary conditions, every car placed by hand.
"""

from __future__ import annotations

import numpy as np
import pytest

from envs.config import env_config
from envs.planning import jmt
from envs.planning.safety import (EgoSize, PredictedCars, SafetyRules, TrafficSnapshot, behind_in_ego_lane,
                                  lane_change_blocked, predict, snapshot_from_traffic, vet_candidates)
from envs.sim.world import World

EGO = EgoSize(4.8, 1.9)
RULES = SafetyRules.from_config(env_config()["safety"])
S0, V0, LANE_D = 1000.0, 20.0, 6.0
CAR_LENGTH, CAR_WIDTH = 4.6, 1.9
HALF = 0.5 * (CAR_LENGTH + EGO.length)  # centre distance of two touching bumpers
TIMES = np.arange(0.0, 4.0 + 1e-9, 0.1)
LOOP = 6946.0


def cars(*rows) -> PredictedCars:
    """Cars at the candidates' start: rows of (s, d, ṡ) or (s, d, ṡ, ḋ, d_goal)."""
    rows = [tuple(r) + (0.0, r[1]) if len(r) == 3 else tuple(r) for r in rows]
    s, d, v, d_dot, goal = np.array(rows, dtype=np.float64).reshape(-1, 5).T
    n = len(rows)
    return PredictedCars(s, d, v, d_dot, goal, np.full(n, CAR_LENGTH), np.full(n, CAR_WIDTH))


def candidate(end_speed: float = V0, end_d: float = LANE_D, T_s: float = 3.0, T_d: float = 3.0) -> jmt.CandidateSet:
    """One trajectory from (S0, V0, lane 1) to ``end_speed`` and offset ``end_d``."""
    cs = jmt.quartic([[S0, V0, 0.0]], [end_speed], [0.0], [T_s])
    cd = jmt.quintic([[LANE_D, 0.0, 0.0]], [[end_d, 0.0, 0.0]], [T_d])
    return jmt.CandidateSet(cs, cd, np.array([T_s]), np.array([T_d]))


def verdict(cand: jmt.CandidateSet, placed: PredictedCars, rules: SafetyRules = RULES) -> tuple[bool, int]:
    start = np.array([S0, V0, 0.0, LANE_D, 0.0, 0.0])
    behind = behind_in_ego_lane(start, placed, EGO.width, rules)
    safe, culprit = vet_candidates(cand, TIMES, placed, behind, EGO, rules, LOOP)
    return bool(safe[0]), int(culprit[0])


# --- vetting ------------------------------------------------------------------------------------

def test_a_stopped_car_ahead_in_the_lane_is_hit_by_a_cruising_candidate():
    stopped = cars((S0 + 60.0, LANE_D, 0.0))
    assert verdict(candidate(), stopped) == (False, 0)
    # the same car one lane over is no conflict, however close
    beside = cars((S0 + 60.0, 10.0, 0.0), (S0, 2.0, V0))
    assert verdict(candidate(), beside) == (True, -1)


def test_a_lane_change_into_a_car_alongside_overlaps_it():
    alongside = cars((S0, 2.0, V0))
    assert verdict(candidate(end_d=2.0), alongside) == (False, 0)
    assert verdict(candidate(end_d=10.0), alongside) == (True, -1)  # the other way is free


def test_the_time_gap_to_a_leader_at_the_same_speed():
    """A leader at the ego's speed: safe iff the bumper gap is at least min_gap + tiv_min·v."""
    need = RULES.min_gap + RULES.tiv_min * V0  # 12 m at the defaults
    for gap, safe in ((need - 0.2, False), (need + 0.2, True)):
        leader = cars((S0 + HALF + gap, LANE_D, V0))
        assert verdict(candidate(), leader)[0] is safe, gap
    # with the time gap waived (the fallback "ACC below the time gap") only the boxes count
    close = cars((S0 + HALF + RULES.margin_s + 0.5, LANE_D, V0))
    assert not verdict(candidate(), close)[0]
    assert verdict(candidate(), close, RULES._replace(tiv_min=0.0, min_gap=0.0))[0]


def test_a_new_follower_must_keep_the_time_gap_behind_the_ego():
    """Changing lanes in front of a car: its gap to the ego must stay min_gap + tiv_min·its speed."""
    v_car = V0  # at the ego's speed the gap stays what it is
    need = RULES.min_gap + RULES.tiv_min * v_car
    for gap, safe in ((need - 0.5, False), (need + 0.5, True)):
        follower = cars((S0 - HALF - gap, 2.0, v_car))
        assert verdict(candidate(end_d=2.0, T_d=2.5), follower)[0] is safe, gap


def test_a_car_already_behind_in_the_ego_lane_is_its_own_business():
    tailgater = cars((S0 - HALF - 3.0, LANE_D, V0))
    start = np.array([S0, V0, 0.0, LANE_D, 0.0, 0.0])
    assert behind_in_ego_lane(start, tailgater, EGO.width, RULES).tolist() == [True]
    assert verdict(candidate(), tailgater) == (True, -1)
    # one lane over and moved in front of, the same gap is a new follower too close
    assert verdict(candidate(end_d=2.0), cars((S0 - HALF - 3.0, 2.0, V0)))[0] is False


def test_vetting_across_the_loop_end():
    """Distances along the loop wrap: a car just past s = 0 is ahead of an ego just before the end."""
    s_ego = LOOP - 10.0
    cs = jmt.quartic([[s_ego, V0, 0.0]], [V0], [0.0], [3.0])
    cd = jmt.quintic([[LANE_D, 0.0, 0.0]], [[LANE_D, 0.0, 0.0]], [3.0])
    cand = jmt.CandidateSet(cs, cd, np.array([3.0]), np.array([3.0]))
    stopped = cars((20.0, LANE_D, 0.0))
    start = np.array([s_ego, V0, 0.0, LANE_D, 0.0, 0.0])
    safe, culprit = vet_candidates(cand, TIMES, stopped, behind_in_ego_lane(start, stopped, EGO.width, RULES),
                                   EGO, RULES, LOOP)
    assert not safe[0] and culprit[0] == 0


# --- the lane-change-blocked rule -----------------------------------------------------------------

START = np.array([S0, V0, 0.0, LANE_D, 0.0, 0.0])


def blocked(*rows) -> bool:
    return lane_change_blocked(START, 2.0, 4.0, cars(*rows), EGO.length, RULES)


def test_lane_change_blocked_by_a_car_alongside_or_closing_from_behind():
    assert not blocked()
    assert blocked((S0 + 1.0, 2.0, V0))                      # alongside
    assert blocked((S0 - HALF - 8.0, 2.0, V0))              # behind at TIV 0.4 s < 0.5 s
    assert blocked((S0 - HALF - 20.0, 2.0, V0 + 25.0))      # 1.1 s of TIV but closing: TTC 0.8 s < 1 s
    assert not blocked((S0 - HALF - 20.0, 2.0, V0 + 5.0))   # TIV 0.8 s, TTC 4 s
    assert not blocked((S0 + HALF + 3.0, 2.0, V0))          # ahead: vetting's business, not this rule's
    assert not blocked((S0, 10.0, V0))                      # alongside in the other lane


# --- the prediction -----------------------------------------------------------------------------

class _Road:
    """Just what the prediction reads from a road: its length and the signed distance along it."""

    length = LOOP

    def ds(self, s_to, s_from):
        return np.mod(np.asarray(s_to) - np.asarray(s_from) + 0.5 * LOOP, LOOP) - 0.5 * LOOP


def snapshot(s, d, s_dot, d_dot, d_goal) -> TrafficSnapshot:
    arr = lambda x: np.array([x], dtype=np.float64)  # noqa: E731
    return TrafficSnapshot(arr(s), arr(d), arr(s_dot), arr(d_dot), arr(d_goal), arr(CAR_LENGTH), arr(CAR_WIDTH))


def test_prediction_at_constant_speed_and_a_lane_change_finished():
    car = snapshot(100.0, 6.5, 15.0, 1.0, 10.0)  # changing right, 3.5 m to go at 1 m/s
    p = predict(car, _Road(), 90.0, 2.0)
    assert p.s[0] == pytest.approx(130.0) and p.d[0] == pytest.approx(8.5)
    p = predict(car, _Road(), 90.0, 10.0)
    assert p.s[0] == pytest.approx(250.0) and p.d[0] == 10.0  # stops at its target lane centre
    left = snapshot(100.0, 9.0, 15.0, -2.0, 6.0)
    assert predict(left, _Road(), 90.0, 5.0).d[0] == 6.0


def test_prediction_is_unwrapped_around_the_ego():
    """The ego's start s is unwrapped (it grows lap after lap); cars are put next to it."""
    car = snapshot(5.0, 6.0, 20.0, 0.0, 6.0)
    ego_s = 3 * LOOP - 10.0  # three laps on, 10 m before the line
    p = predict(car, _Road(), ego_s, 0.5)
    assert p.s[0] == pytest.approx(ego_s + 15.0 + 10.0)


def test_the_vetting_prediction_continues_the_snapshot_prediction():
    """Vetting from a prediction at t1 sees the car where predicting straight to t1 + t puts it."""
    car = snapshot(S0 + 40.0, 6.5, 15.0, 1.0, 10.0)
    early = predict(car, _Road(), S0, 1.0)
    late = predict(car, _Road(), S0, 3.0)
    # a candidate that ends exactly on the car's late position: overlap at t = 2 s from the early start
    cs = jmt.quintic([[S0, V0, 0.0]], [[late.s[0], 15.0, 0.0]], [2.0])
    cd = jmt.quintic([[LANE_D, 0.0, 0.0]], [[late.d[0], 0.0, 0.0]], [2.0])
    cand = jmt.CandidateSet(cs, cd, np.array([2.0]), np.array([2.0]))
    safe, _ = vet_candidates(cand, np.array([2.0]), early, np.zeros(1, dtype=bool), EGO, RULES, LOOP)
    assert not safe[0]


def test_snapshot_and_prediction_are_the_numpy_formulas_bit_for_bit(road):
    """The compiled snapshot and prediction give what the formulas in their docstrings give in
    numpy: the cars within reach (across the loop's end too), ṡ = v / (1 + κd), lane centres,
    and the prediction unwrapped around an ego laps on."""
    cfg = env_config({"traffic": "heavy"})
    world = World(road, cfg, np.random.default_rng(1))
    tr = world.traffic
    for ego_s in (50.0, 3000.0, road.length - 20.0):
        snap = snapshot_from_traffic(tr, road, ego_s, 120.0)
        near = np.flatnonzero(np.abs(road.ds(tr.s, ego_s)) < 120.0)
        assert 0 < len(near) < tr.count
        s, d = tr.s[near], tr.d[near]
        want = (s, d, tr.v[near] / (1.0 + road.curvature(s) * d), tr.d_dot()[near], road.lane_center(tr.lane[near]),
                tr.length[near], tr.width[near])
        for got, expected in zip(snap, want, strict=True):
            assert np.array_equal(got, expected)
        for start_s in (ego_s, ego_s + 2 * road.length):
            p = predict(snap, road, start_s, 0.2)
            assert np.array_equal(p.s, start_s + road.ds(snap.s, start_s % road.length) + snap.s_dot * 0.2)
