"""The TTC/TIV FSM: one test per case of the design's "Highway Generic Scenario", plus its edges.

Every unit test builds an ``info`` dict by hand (``make_info``): vehicle A ahead of the ego in
its own lane, vehicle B in the adjacent lane, gaps bumper to bumper like ``envs.sim.scene``. The ego
is in lane 2 unless a test says otherwise, so B's lane is the left one and there is no right lane.
Thresholds are pinned to the design's values (TTC 1 s, TIV 0.5 s) so tuning the shipped config
cannot change what these tests mean.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import agents
from agents.fsm import B_AHEAD, B_ALONGSIDE, B_FAR_BEHIND, Decision, FsmAgent, Speeds, fsm_config
from agents.perception import Car
from envs.planning.behaviour import Behaviour

V_LIMIT = 50.0 * 0.44704    # m/s, the road's limit (= V_des by default)
EGO_LENGTH = 4.8
CAR_LENGTH = 4.8
DESIGN = dict(ttc_min=1.0, tiv_min=0.5, end_tiv_min=0.5, manoeuvre_time=3.0, gap_margin=0.0)

_serial = itertools.count()


def car(gap: float, speed: float, length: float = CAR_LENGTH) -> tuple[float, float, float]:
    return (gap, speed, length)


def _neighbour(spec, ahead: bool, ego_v: float, lane_d: float) -> dict:
    gap, speed, length = spec
    half = 0.5 * (EGO_LENGTH + length)
    offset = (gap + half) if ahead else -(gap + half)
    rear, front = (ego_v, speed) if ahead else (speed, ego_v)
    closing = rear - front
    return {"gap": gap, "speed": speed, "length": length,
            "ttc": max(gap, 0.0) / closing if closing > 1e-6 else None,
            "tiv": max(gap, 0.0) / rear if rear > 1e-6 else None,
            # distinct positions (the FSM tells cars apart by s, d)
            "s": 1000.0 + offset + 1e-6 * next(_serial), "d": lane_d}


def lane(ego_v: float, lane_index: int, leader=None, follower=None, flow=(), exists=True) -> dict:
    """One relative lane of ``info["scene"]``: leader/follower are ``car(...)`` tuples."""
    if not exists:
        return {"exists": False, "leader": None, "follower": None, "flow": []}
    d = 2.0 + 4.0 * lane_index
    ahead = [_neighbour(c, True, ego_v, d) for c in ([leader] if leader else []) + list(flow)]
    return {"exists": True, "leader": ahead[0] if ahead else None,
            "follower": _neighbour(follower, False, ego_v, d) if follower else None, "flow": ahead}


def make_info(speed: float, a=None, left: dict | None = None, right: dict | None = None, *, ego_lane: int = 2,
              reuse_time: float = 0.0, in_manoeuvre: bool = False, a_flow=(), own_follower=None) -> dict:
    """An ``info`` dict as the env reports it; ``left``/``right`` are kwargs of :func:`lane`."""
    scene = {}
    for rel, spec in ((-1, left), (1, right)):
        index = ego_lane + rel
        if not 0 <= index <= 2:
            scene[rel] = lane(speed, index, exists=False)
        else:
            scene[rel] = lane(speed, index, **(spec or {}))
    scene[0] = lane(speed, ego_lane, leader=a, follower=own_follower, flow=a_flow)
    return {"scene": scene, "speed": speed, "lane": ego_lane, "in_manoeuvre": in_manoeuvre,
            "vehicle_size": (EGO_LENGTH, 1.9), "reuse_time": reuse_time, "speed_limit": V_LIMIT}


@pytest.fixture
def fsm() -> FsmAgent:
    return FsmAgent(**DESIGN)


def check(decision: Decision, behaviour: Behaviour, target: float, case: str) -> None:
    assert decision.behaviour == behaviour, decision
    assert decision.target_speed == pytest.approx(target, abs=1e-6), decision
    assert decision.case == case, decision


# --- Faster vehicle in the adjacent lane (V_E < V_b) -------------------------------------------
# Case 1: V_a < V_des = V_E < V_b. Ego at 22 m/s (≈ V_des), A 25 m ahead at 15 m/s, B at 25 m/s.

def test_faster_case_1_1_b_ahead_normal_lane_change(fsm):
    info = make_info(22.0, a=car(25.0, 15.0), left=dict(leader=car(15.0, 25.0)))
    check(fsm.decide(info), Behaviour.LANE_CHANGE_LEFT, 22.0, "faster-1.1")
    # B already faster than the limit: no need to speed up to it. An ego slowed well below V_des
    # takes the accelerating change to V_des instead (the substitution the design allows).
    slowed = make_info(16.0, a=car(25.0, 15.0), left=dict(leader=car(15.0, 25.0)))
    check(fsm.decide(slowed), Behaviour.ACCEL_LANE_CHANGE_LEFT, V_LIMIT, "faster-1.1")


def test_faster_case_1_2_b_slightly_behind_waits(fsm):
    # B overlaps the ego (its centre 2.8 m behind the ego's, within ½L_E + ½L_b = 4.8 m)
    info = make_info(22.0, a=car(25.0, 15.0), left=dict(follower=car(-2.0, 25.0)))
    check(fsm.decide(info), Behaviour.ACC, 15.0, "faster-1.2")
    # the same with B's centre just ahead of the ego's: still alongside
    info = make_info(22.0, a=car(25.0, 15.0), left=dict(leader=car(-3.0, 25.0)))
    check(fsm.decide(info), Behaviour.ACC, 15.0, "faster-1.2")


def test_faster_case_1_3_b_far_behind_accelerating_change(fsm):
    # TTC = 30 / (25 − 22) = 10 s > 1, TIV = 30 / 25 = 1.2 s > 0.5, V_b − V_a = 10 < V_Limit
    info = make_info(22.0, a=car(25.0, 15.0), left=dict(follower=car(30.0, 25.0)))
    check(fsm.decide(info), Behaviour.ACCEL_LANE_CHANGE_LEFT, V_LIMIT, "faster-1.3")   # min(V_b, limit)


@pytest.mark.parametrize("ego_v, a_v, follower, extra, why", [
    (22.0, 15.0, car(8.0, 25.0), {}, "TIV"),                            # TIV = 8/25 = 0.32 s
    (10.0, 8.0, car(14.0, 25.0), {}, "TTC"),                            # TTC = 14/15 = 0.93 s, TIV 0.56 s
    (22.0, 15.0, car(30.0, 25.0), {"relative_speed_limit": 5.0}, "V_Limit"),  # V_b − V_a = 10 > 5
])
def test_faster_case_1_4_b_violates_ttc_tiv_waits(ego_v, a_v, follower, extra, why):
    fsm = FsmAgent(**DESIGN, **extra)
    info = make_info(ego_v, a=car(25.0, a_v), left=dict(follower=follower))
    decision = fsm.decide(info)
    check(decision, Behaviour.ACC, a_v, "faster-1.4")
    assert why in decision.reason


# Case 2: V_a < V_E < V_b < V_des. Ego at 18 m/s, A 25 m ahead at 15 m/s, B at 21 m/s.

def test_faster_case_2_1_b_ahead_accelerating_change_to_vb(fsm):
    info = make_info(18.0, a=car(25.0, 15.0), left=dict(leader=car(15.0, 21.0)))
    check(fsm.decide(info), Behaviour.ACCEL_LANE_CHANGE_LEFT, 21.0, "faster-2.1")


def test_faster_case_2_1_end_of_manoeuvre_tiv(fsm):
    # B ahead but so close that at the end of the change (T = 3 s, ego 18 → 21 m/s) the time gap
    # to it is (2 + 21·3 − 19.5·3) / 21 = 0.31 s < 0.5 s: wait
    info = make_info(18.0, a=car(25.0, 15.0), left=dict(leader=car(2.0, 21.0)))
    end_only = FsmAgent(**DESIGN, check_during=False).decide(info)
    check(end_only, Behaviour.ACC, 15.0, "faster-2.1")
    assert "at the end of the change" in end_only.reason
    # checked over the whole manoeuvre (the shipped default) it fails at once: 2 m / 18 m/s = 0.11 s
    during = fsm.decide(info)
    check(during, Behaviour.ACC, 15.0, "faster-2.1")
    assert "new leader too close 0.0 s into the change" in during.reason


def test_faster_case_2_2_b_slightly_behind_waits(fsm):
    info = make_info(18.0, a=car(25.0, 15.0), left=dict(follower=car(-1.0, 21.0)))
    check(fsm.decide(info), Behaviour.ACC, 15.0, "faster-2.2")


def test_faster_case_2_3_b_far_behind_accelerating_change_to_vdes(fsm):
    # TTC = 25/3 = 8.3 s, TIV = 25/21 = 1.19 s
    info = make_info(18.0, a=car(25.0, 15.0), left=dict(follower=car(25.0, 21.0)))
    check(fsm.decide(info), Behaviour.ACCEL_LANE_CHANGE_LEFT, V_LIMIT, "faster-2.3")


def test_faster_case_2_4_b_violates_ttc_tiv_waits(fsm):
    # TIV = 9/21 = 0.43 s < 0.5 s
    info = make_info(18.0, a=car(25.0, 15.0), left=dict(follower=car(9.0, 21.0)))
    decision = fsm.decide(info)
    check(decision, Behaviour.ACC, 15.0, "faster-2.4")
    assert "TIV" in decision.reason


# --- Slower vehicle in the adjacent lane (V_E > V_b) -------------------------------------------
# Case 1: V_b < V_a < V_E. Ego at 22 m/s, A 25 m ahead at 18 m/s, B at 14 m/s.

def test_slower_case_1_1_b_leading_stays_behind_a(fsm):
    info = make_info(22.0, a=car(25.0, 18.0), left=dict(leader=car(20.0, 14.0)))
    check(fsm.decide(info), Behaviour.ACC, 18.0, "slower-1.1")


def test_slower_case_1_2_ego_leading_b_normal_lane_change(fsm):
    info = make_info(22.0, a=car(25.0, 18.0), left=dict(follower=car(10.0, 14.0)))
    check(fsm.decide(info), Behaviour.LANE_CHANGE_LEFT, 22.0, "slower-1.2")


# Case 2: V_a < V_b < V_E < V_des. Ego at 20 m/s, A 25 m ahead at 15 m/s, B at 18 m/s.

def test_slower_case_2_1_b_ahead_accelerating_change_behind_b(fsm):
    info = make_info(20.0, a=car(25.0, 15.0), left=dict(leader=car(30.0, 18.0)))
    check(fsm.decide(info), Behaviour.ACCEL_LANE_CHANGE_LEFT, 18.0, "slower-2.1")


def test_slower_case_2_2_b_slightly_behind_waits(fsm):
    info = make_info(20.0, a=car(25.0, 15.0), left=dict(follower=car(-3.0, 18.0)))
    check(fsm.decide(info), Behaviour.ACC, 15.0, "slower-2.2")


def test_slower_case_2_3_b_far_behind_accelerating_change_to_vdes(fsm):
    info = make_info(20.0, a=car(25.0, 15.0), left=dict(follower=car(15.0, 18.0)))
    check(fsm.decide(info), Behaviour.ACCEL_LANE_CHANGE_LEFT, V_LIMIT, "slower-2.3")


# --- priorities, edges, prediction --------------------------------------------------------------

def test_left_has_priority_when_both_changes_possible(fsm):
    both = make_info(22.0, a=car(25.0, 15.0), ego_lane=1, left={}, right={})
    assert fsm.decide(both).behaviour == Behaviour.LANE_CHANGE_LEFT
    same_b = make_info(18.0, a=car(25.0, 15.0), ego_lane=1, left=dict(leader=car(15.0, 21.0)),
                       right=dict(leader=car(15.0, 21.0)))
    assert fsm.decide(same_b).behaviour == Behaviour.ACCEL_LANE_CHANGE_LEFT
    # right passes are allowed when the left is not possible
    left_blocked = make_info(18.0, a=car(25.0, 15.0), ego_lane=1, left=dict(follower=car(-1.0, 21.0)),
                             right=dict(leader=car(15.0, 21.0)))
    check(fsm.decide(left_blocked), Behaviour.ACCEL_LANE_CHANGE_RIGHT, 21.0, "faster-2.1")


def test_each_case_table_names_exactly_one_case_for_every_b():
    # the rows of a table partition the speeds (and positions): the first applicable row is the only one
    rng = np.random.default_rng(7)
    grid = [10.0, 15.0, 18.0, 21.0, 22.352]   # equal speeds on purpose: the edges of each row
    for _ in range(3000):
        v_e, v_a, v_b = rng.choice(grid, 3)
        v_des = min(float(rng.choice(grid)), V_LIMIT)
        b = Car(offset=float(rng.uniform(-10.0, 10.0)), speed=float(v_b), length=CAR_LENGTH, half=4.8)
        v = Speeds(float(v_e), float(v_a), v_des, V_LIMIT)
        for table in (B_ALONGSIDE, B_FAR_BEHIND, B_AHEAD):
            assert sum(row.applies(b, v) for row in table) == 1, (table, b, v)


def _random_side(rng) -> dict:
    spec = {}
    if rng.random() < 0.6:
        spec["leader"] = car(rng.uniform(-4.0, 80.0), rng.uniform(10.0, 28.0))
    if rng.random() < 0.6:
        spec["follower"] = car(rng.uniform(-4.0, 80.0), rng.uniform(10.0, 28.0))
    return spec


@pytest.mark.parametrize("ego_lane, missing", [(0, -1), (2, +1)])
def test_never_changes_into_a_lane_that_does_not_exist(ego_lane, missing):
    fsm = FsmAgent()
    rng = np.random.default_rng(ego_lane)
    moves = set()
    for _ in range(300):
        info = make_info(rng.uniform(5.0, 22.3), a=car(rng.uniform(2.0, 60.0), rng.uniform(5.0, 20.0)),
                         left=_random_side(rng), right=_random_side(rng), ego_lane=ego_lane)
        moves.add(fsm.decide(info).behaviour.lane_shift)
    assert missing not in moves
    assert -missing in moves  # the lane that does exist is used


def test_in_manoeuvre_returns_acc(fsm):
    info = make_info(22.0, a=car(10.0, 10.0), ego_lane=1, left={}, right={}, in_manoeuvre=True)
    decision = fsm.decide(info)
    assert decision.behaviour == Behaviour.ACC and decision.case == "in-manoeuvre"
    assert fsm.act(np.zeros(3), info) == Behaviour.ACC


def test_prediction_to_reuse_time_decides_a_borderline_case(fsm):
    # faster-2.1 with B 5.9 m ahead at 21 m/s: the end-of-manoeuvre TIV is (5.9 + 4.5)/21 = 0.495 s
    # now, but B pulls away by 3 m/s x 0.2 s before the new trajectory starts: 0.524 s
    # (the design's end-of-manoeuvre test alone: 5.9 m is too close at the start for check_during)
    design = FsmAgent(**DESIGN, check_during=False)
    now = make_info(18.0, a=car(25.0, 15.0), left=dict(leader=car(5.9, 21.0)), reuse_time=0.0)
    later = make_info(18.0, a=car(25.0, 15.0), left=dict(leader=car(5.9, 21.0)), reuse_time=0.2)
    assert design.decide(now).behaviour == Behaviour.ACC
    assert design.decide(later).behaviour == Behaviour.ACCEL_LANE_CHANGE_LEFT
    assert FsmAgent(**DESIGN, check_during=False, predict_to_reuse_time=False).decide(later).behaviour == Behaviour.ACC
    # and the other way: slower-2.1 with B 12.3 m ahead at 18 m/s, ego at 20 m/s:
    # (12.3 − 3)/18 = 0.517 s now, (11.9 − 3)/18 = 0.494 s after 0.2 s
    now = make_info(20.0, a=car(25.0, 15.0), left=dict(leader=car(12.3, 18.0)), reuse_time=0.0)
    later = make_info(20.0, a=car(25.0, 15.0), left=dict(leader=car(12.3, 18.0)), reuse_time=0.2)
    assert fsm.decide(now).behaviour == Behaviour.ACCEL_LANE_CHANGE_LEFT
    assert fsm.decide(later).behaviour == Behaviour.ACC


def test_no_change_when_vehicle_a_is_no_constraint(fsm):
    # ego in lane 0 with a free lane to its right: no reason to pass
    for a in (None, car(130.0, 15.0), car(25.0, 22.3)):   # absent, far beyond the look-ahead, not slower
        decision = fsm.decide(make_info(22.0, a=a, ego_lane=0, right={}))
        assert decision.behaviour == Behaviour.ACC and decision.case == "acc-free"
        assert decision.target_speed == pytest.approx(V_LIMIT)


def test_keep_left_with_no_constraint_ahead(fsm):
    free = make_info(22.0, a=None, ego_lane=1, left={}, right={})
    decision = fsm.decide(free)
    assert decision.behaviour == Behaviour.LANE_CHANGE_LEFT and decision.case == "keep-left"
    assert FsmAgent(**DESIGN, keep_left={"enabled": False}).decide(free).behaviour == Behaviour.ACC
    # not into a worse lane, and not unsafely
    worse = make_info(22.0, a=None, ego_lane=1, left=dict(leader=car(30.0, 15.0)), right={})
    assert fsm.decide(worse).behaviour == Behaviour.ACC
    closing = make_info(22.0, a=None, ego_lane=1, left=dict(follower=car(5.0, 26.0)), right={})
    assert fsm.decide(closing).behaviour == Behaviour.ACC


def test_flow_keeps_the_fsm_out_of_a_lane_slower_further_ahead():
    # B 40 m ahead at 21 m/s, but the car after it (60 m ahead) crawls at 10 m/s
    info = make_info(18.0, a=car(25.0, 15.0), left=dict(leader=car(40.0, 21.0), flow=[car(60.0, 10.0)]))
    assert FsmAgent(**DESIGN).decide(info).behaviour == Behaviour.ACC
    blind = FsmAgent(**DESIGN, prospect={"use_flow": False})
    assert blind.decide(info).behaviour == Behaviour.ACCEL_LANE_CHANGE_LEFT


def test_config_overrides_and_errors():
    assert agents.make("fsm", ttc_min=1.5).config["ttc_min"] == 1.5
    assert FsmAgent(config={"prospect": {"horizon": 20.0}}).config["prospect"]["horizon"] == 20.0
    assert fsm_config()["tiv_min"] == 0.5
    with pytest.raises(ValueError, match="fsm.ttc_mni"):
        FsmAgent(ttc_mni=1.0)
    with pytest.raises(ValueError, match="fsm.prospect.horizn"):
        FsmAgent(prospect={"horizn": 3.0})
    with pytest.raises(ValueError, match="fsm.tiv_min"):
        FsmAgent(tiv_min="half a second")
    with pytest.raises(ValueError, match="fsm.manoeuvre_time"):
        FsmAgent(manoeuvre_time=0.0)
    with pytest.raises(ValueError, match="fsm.desired_speed"):
        FsmAgent(desired_speed=-3.0)


def test_desired_speed_below_the_limit():
    fsm = FsmAgent(**DESIGN, desired_speed=20.0)
    info = make_info(18.0, a=car(25.0, 15.0), left=dict(follower=car(25.0, 21.0)))
    # B (21 m/s) is now faster than V_des (20 m/s): case 1.3, target min(V_b, limit) = 21
    check(fsm.decide(info), Behaviour.ACCEL_LANE_CHANGE_LEFT, 21.0, "faster-1.3")


def test_fsm_laps_medium_traffic_without_incidents():
    from training.evaluation.rollout import run_episode

    result = run_episode(agents.make("fsm"), 0, {"traffic": "medium"})
    assert result.lap_complete
    assert result.incidents == 0 and result.collisions == 0
    assert result.lane_changes >= 1
    assert result.mean_speed_mph > 45.0


def test_an_info_without_the_env_keys_is_named_not_a_key_error():
    import gymnasium as gym

    env = gym.make("HighwayLoop-v0")
    obs, info = env.reset(seed=0)
    fsm = agents.make("fsm")
    fsm.reset(0)
    with pytest.raises(ValueError, match=r"lacks 'speed', 'vehicle_size'.*reset\(\) or step\(\) returned"):
        fsm.act(obs, {})
    without_scene = {key: value for key, value in info.items() if key != "scene"}
    with pytest.raises(ValueError, match=r"lacks 'scene':"):
        fsm.act(obs, without_scene)
    assert fsm.act(obs, info) in range(5)       # the env's own info drives
