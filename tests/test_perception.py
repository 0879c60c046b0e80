"""What the rule-based drivers perceive: cars sorted ahead / alongside / behind, predicted to the
reuse time, each counted once; the same perception for the FSM and MOBIL."""

from __future__ import annotations

import pytest

from agents.perception import Perception, perceive, predict_lane
from test_fsm import EGO_LENGTH, V_LIMIT, car, make_info  # the scene builder (pytest puts tests/ on sys.path)


def neighbour(gap: float, speed: float, s: float, length: float = 4.8, d: float = 6.0) -> dict:
    """One car as ``envs.sim.scene`` reports it (only the fields perception reads)."""
    return {"gap": gap, "speed": speed, "length": length, "s": s, "d": d}


def test_cars_are_sorted_by_the_designs_position_rules():
    # half = ½L_E + ½L_b = 4.8 m: ahead when x_b − x_E > half, behind when < −half, else alongside
    scene_lane = {"exists": True,
                  "leader": neighbour(10.0, 20.0, s=114.8),
                  "flow": [neighbour(10.0, 20.0, s=114.8), neighbour(40.0, 18.0, s=144.8),
                           neighbour(-1.0, 21.0, s=103.8)],
                  "follower": neighbour(6.0, 25.0, s=89.2)}
    lane = predict_lane(scene_lane, v_ego=20.0, ego_length=EGO_LENGTH, tau=0.0)
    assert [c.offset for c in lane.ahead] == pytest.approx([14.8, 44.8])        # nearest first
    assert [c.offset for c in lane.alongside] == pytest.approx([3.8])           # a gap of −1 m: overlapping
    assert [c.offset for c in lane.behind] == pytest.approx([-10.8])
    assert lane.leader.gap == pytest.approx(10.0) and lane.follower.gap == pytest.approx(6.0)
    assert lane.alongside[0].gap == pytest.approx(-1.0)


def test_a_car_reported_as_leader_and_in_the_flow_counts_once():
    same = neighbour(10.0, 20.0, s=114.8)
    lane = predict_lane({"exists": True, "leader": same, "flow": [dict(same)], "follower": None},
                        20.0, EGO_LENGTH, 0.0)
    assert len(lane.ahead) == 1 and not lane.alongside and not lane.behind


def test_prediction_to_the_reuse_time_moves_every_car_relative_to_the_ego():
    # a faster car 1 m behind (bumper to bumper) is behind now; 0.4 s later it has gained
    # (26 − 20)·0.4 = 2.4 m and its centre is within half the two lengths: alongside
    scene_lane = {"exists": True, "leader": None, "flow": [], "follower": neighbour(1.0, 26.0, s=94.2)}
    assert predict_lane(scene_lane, 20.0, EGO_LENGTH, 0.0).follower is not None
    later = predict_lane(scene_lane, 20.0, EGO_LENGTH, 0.4)
    assert later.follower is None and later.alongside[0].offset == pytest.approx(-5.8 + 2.4)


def test_a_missing_lane_has_no_cars():
    lane = predict_lane({"exists": False, "leader": None, "follower": None, "flow": []}, 20.0, EGO_LENGTH, 0.4)
    assert not lane.exists and lane.leader is None and lane.follower is None


def test_perceive_reads_the_ego_and_the_three_lanes():
    info = make_info(18.0, a=car(25.0, 15.0), left=dict(follower=car(10.0, 21.0)), reuse_time=0.2)
    seen = perceive(info)
    assert isinstance(seen, Perception)
    assert (seen.speed, seen.ego_length, seen.speed_limit, seen.prediction_time) == (18.0, EGO_LENGTH, V_LIMIT, 0.2)
    assert not seen.in_manoeuvre
    assert not seen.lanes[1].exists and seen.lanes[-1].exists
    # A pulls away by (15 − 18)·0.2 = −0.6 m: 0.6 m nearer at the reuse time
    assert seen.own.leader.gap == pytest.approx(25.0 - 0.6)
    assert perceive(info, predict_to_reuse_time=False).own.leader.gap == pytest.approx(25.0)
    # a desired speed is capped at the limit; None means the limit
    assert seen.capped(None) == seen.capped(99.0) == V_LIMIT and seen.capped(15.0) == 15.0
