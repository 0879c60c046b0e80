"""Tests of envs.sim.traffic: its config, placement, IDM car following and MOBIL lane changes
(the tick's bookkeeping, long runs, determinism and trucks: tests/test_traffic_tick.py)."""

from __future__ import annotations
import math
import numpy as np
import pytest
from envs.config import load_yaml
from envs.sim.primitives import idm_accel
from envs.sim.traffic import Traffic
from envs.sim.traffic_config import resolve_traffic_config
from traffic_helpers import DT, EGO_LENGTH, EGO_WIDTH, FakeRoad, LOOP, ego_model_accel, make, mobil_scene, overlapping_pairs, set_cars


# --- config -------------------------------------------------------------------------------------

def test_presets_give_expected_counts():
    presets = load_yaml("traffic.yaml")["presets"]
    for name, preset in presets.items():
        cfg = resolve_traffic_config(name, None, LOOP, 3)
        assert cfg["vehicles_count"] == round(preset["density"] * 3 * LOOP / 1000.0)
        assert cfg["density"] == preset["density"]
    assert resolve_traffic_config("heavy", None, LOOP, 3)["vehicles_count"] == 292
    assert (resolve_traffic_config("light", None, LOOP, 3)["vehicles_count"]
            < resolve_traffic_config("medium", None, LOOP, 3)["vehicles_count"]
            < resolve_traffic_config("heavy", None, LOOP, 3)["vehicles_count"])
    # a dict may start from a preset or set the density itself
    assert resolve_traffic_config({"preset": "light"}, None, LOOP, 3)["vehicles_count"] == 83
    assert resolve_traffic_config({"density": 10.0}, None, 5000.0, 2)["vehicles_count"] == 100


def test_vehicles_count_override():
    cfg = resolve_traffic_config("heavy", 37, LOOP, 3)
    assert cfg["vehicles_count"] == 37
    road = FakeRoad()
    tr = Traffic(road, cfg, np.random.default_rng(0), 124.8, 1)
    assert tr.count == 37 and tr.s.shape == tr.v.shape == tr.lane.shape == (37,)
    empty = make(road, "heavy", count=0)
    empty.step(DT, 124.8, 6.0, 20.0, EGO_LENGTH, EGO_WIDTH)
    assert empty.count == 0 and empty.lane_change_count == 0


@pytest.mark.parametrize("traffic, count, key", [
    ("hevy", None, "traffic: unknown preset 'hevy'; choose light, medium, heavy"),
    ({"preset": "hevy"}, None, "traffic.preset"),
    ({"foo": 1}, None, "traffic.foo"),
    ({"mobil": {"thresh": 0.1}}, None, "traffic.mobil.thresh"),
    ({"mobil": {"safe_decel": -1.0}}, None, "traffic.mobil.safe_decel"),
    ({"drivers": {"time_headway": [2.0, 1.0]}}, None, "traffic.drivers.time_headway"),
    ({"drivers": {"politeness": [0.2, 1.5]}}, None, "traffic.drivers.politeness"),
    ({"idm": {"delta": "four"}}, None, "traffic.idm.delta"),
    ({"density": -3.0}, None, "traffic.density"),
    (42, None, "traffic"),
    ("medium", -1, "vehicles_count"),
    ("medium", 2.5, "vehicles_count"),
    ("medium", True, "vehicles_count"),
    ("medium", 100000, "vehicles_count"),
])
def test_config_errors_name_the_key(traffic, count, key):
    with pytest.raises(ValueError) as err:
        resolve_traffic_config(traffic, count, LOOP, 3)
    assert key in str(err.value)


def test_lane_change_longer_than_straddle_limit_is_rejected():
    cfg = resolve_traffic_config({"mobil": {"duration": [9.0, 12.0]}}, 10, LOOP, 3)
    with pytest.raises(ValueError, match="traffic.mobil.duration"):
        Traffic(FakeRoad(), cfg, np.random.default_rng(0), 124.8, 1)


# --- placement ----------------------------------------------------------------------------------

@pytest.mark.parametrize("preset", ["light", "medium", "heavy"])
@pytest.mark.parametrize("ego_s", [124.8, 5.0, LOOP - 5.0])
def test_reset_placement(preset, ego_s):
    road = FakeRoad()
    tr = make(road, preset, seed=3, ego_s=ego_s)
    assert len(overlapping_pairs(tr, road)) == 0
    assert set(np.unique(tr.lane)) == {0, 1, 2}
    assert np.all((tr.s >= 0.0) & (tr.s < road.length))
    # the ego's clear zone: no footprint within 120 m behind / 30 m ahead of the ego in its lane,
    # or within 20 m either side in the other lanes (metres along each car's lane)
    ahead = tr.lane_distance(tr.lane, ego_s, tr.s)
    behind = tr.lane_distance(tr.lane, tr.s, ego_s)
    offset = np.where(ahead <= behind, ahead, -behind)   # signed, ego -> car
    half = 0.5 * tr.length
    zone_behind = np.where(tr.lane == 1, 120.0, 20.0)
    zone_ahead = np.where(tr.lane == 1, 30.0, 20.0)
    assert np.all((offset - half >= zone_ahead - 1e-6) | (offset + half <= -zone_behind + 1e-6))
    # speeds are at most the desired speed and nobody starts braking hard
    assert np.all(tr.v >= 0.0) and np.all(tr.v <= tr.desired_speed + 1e-9)
    tr.next_decision[:] = 1e9  # judge the placement alone, without first-tick lane changes
    tr.step(DT, ego_s, 6.0, 0.0, EGO_LENGTH, EGO_WIDTH)
    assert tr.a.min() >= -tr.config["placement"]["start_decel"] - 0.1
    if preset == "heavy":
        assert tr.v.mean() > 15.0  # the traffic flows at reset


def test_too_many_cars_for_the_clear_zone_raise():
    cfg = resolve_traffic_config("medium", 2200, 6946.0, 3)
    with pytest.raises(ValueError, match="vehicles_count"):
        Traffic(FakeRoad(), cfg, np.random.default_rng(0), 124.8, 1, clear_behind=3000.0, clear_ahead=3000.0)


# --- IDM ----------------------------------------------------------------------------------------

def test_idm_platoon_converges_to_equilibrium_gap():
    road = FakeRoad(length=20000.0, curved=False)
    tr = make(road, {"mobil": {"threshold": 1e6}}, count=4, ego_s=10000.0, ego_lane=2)
    set_cars(tr, s=[1300.0, 1200.0, 1100.0, 1000.0], lane=1, v=[14.0, 20.0, 24.0, 10.0],
             desired_speed=[14.0, 26.0, 30.0, 22.0])
    tr.time_headway[:] = [1.5, 1.2, 1.6, 1.0]
    tr.min_gap[:] = [2.0, 2.5, 3.0, 2.2]
    for _ in range(int(300.0 / DT)):
        tr.step(DT, 10000.0, 10.0, 0.0, EGO_LENGTH, EGO_WIDTH)   # ego parked in lane 2
    delta = tr.config["idm"]["delta"]
    v_lead = tr.v[0]
    assert v_lead == pytest.approx(14.0, abs=0.01)           # the leader cruises at its desired speed
    for j in (1, 2, 3):
        v = tr.v[j]
        assert v == pytest.approx(v_lead, abs=1e-3)
        gap = float(tr.lane_distance(1, tr.s[j], tr.s[j - 1])) - 0.5 * (tr.length[j] + tr.length[j - 1])
        expected = (tr.min_gap[j] + v * tr.time_headway[j]) / math.sqrt(1.0 - (v / tr.desired_speed[j]) ** delta)
        assert gap == pytest.approx(expected, rel=2e-3)
        assert abs(tr.a[j]) < 1e-3


def test_idm_braking_is_capped():
    cap = load_yaml("traffic.yaml")["idm"]["max_decel"]
    assert idm_accel(25.0, 25.0, 1.2, 2.0, 1.5, 2.0, 1.0, 20.0, 4.0, cap) == -cap
    assert idm_accel(25.0, 25.0, 1.2, 2.0, 1.5, 2.0, -1.0, 0.0, 4.0, cap) == -cap
    assert idm_accel(0.0, 25.0, 1.2, 2.0, 1.5, 2.0, math.inf, 0.0, 4.0, cap) == pytest.approx(1.5)


# --- MOBIL --------------------------------------------------------------------------------------

def test_mobil_takes_a_beneficial_gap():
    road, tr = mobil_scene()
    tr.step(DT, 10000.0, 10.0, 20.0, EGO_LENGTH, EGO_WIDTH)
    assert tr.changing[0] and tr.began_change[0]
    assert tr.lane[0] == 1 and tr.lane_from[0] == 0
    assert tr.lane_change_count == 1
    assert not tr.changing[1]


def test_mobil_refuses_an_unsafe_gap():
    # a fast car 3 m behind in the target lane: positive gap but it would have to brake hard
    road, tr = mobil_scene(extra_s=1000.0 - 4.8 - 3.0, extra_v=28.0)
    tr.step(DT, 10000.0, 10.0, 20.0, EGO_LENGTH, EGO_WIDTH)
    assert not tr.changing[0] and tr.lane[0] == 0
    # alongside (negative gap): refused as well
    road, tr = mobil_scene(extra_s=1001.0, extra_v=20.0)
    tr.step(DT, 10000.0, 10.0, 20.0, EGO_LENGTH, EGO_WIDTH)
    assert not tr.changing[0]
    # far behind: taken
    road, tr = mobil_scene(extra_s=700.0, extra_v=25.0)
    tr.step(DT, 10000.0, 10.0, 20.0, EGO_LENGTH, EGO_WIDTH)
    assert tr.changing[0]


def test_cut_in_respects_ego_safe_decel():
    """Place the ego in the target lane so that the cut-in would ask it for 2.75 m/s²."""
    _, tr = mobil_scene()
    ego_v = 24.0
    wanted = -2.75
    lo, hi = 1.0, 200.0  # bisection on the ego's gap to the cutting-in car
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ego_model_accel(tr, mid, ego_v, 20.0) > wanted else (mid, hi)
    ego_s = 1000.0 - 0.5 * (tr.length[0] + EGO_LENGTH) - hi
    assert tr.config["mobil"]["ego_safe_decel"] < -wanted < tr.config["mobil"]["safe_decel"]
    for limit, expect in ((2.5, False), (3.0, True)):
        _, tr = mobil_scene(mobil={"ego_safe_decel": limit})
        tr.step(DT, ego_s, 6.0, ego_v, EGO_LENGTH, EGO_WIDTH)
        assert bool(tr.changing[0]) is expect


def test_sequential_decisions_do_not_share_a_gap():
    """Cars in lanes 0 and 2 side by side, both behind slow cars, both due: only one takes lane 1."""
    road = FakeRoad(length=20000.0, curved=False)
    tr = make(road, {}, count=4, ego_s=10000.0, ego_lane=1)
    set_cars(tr, s=[1000.0, 1025.0, 1000.0, 1025.0], lane=[0, 0, 2, 2], v=[20.0, 10.0, 20.0, 10.0],
             desired_speed=[30.0, 10.0, 30.0, 10.0])
    tr.next_decision[[0, 2]] = 0.0
    tr.step(DT, 10000.0, 6.0, 20.0, EGO_LENGTH, EGO_WIDTH)
    assert tr.changing[0] != tr.changing[2]
    assert tr.lane_change_count == 1


def test_changing_car_occupies_both_lanes():
    """Mid-change, car 0 is a leader in lanes 0 and 1 and brakes for leaders in both."""
    road = FakeRoad(length=20000.0, curved=False)
    tr = make(road, {}, count=4, ego_s=10000.0, ego_lane=2)
    set_cars(tr, s=[1000.0, 975.0, 975.0, 1015.0], lane=[1, 0, 1, 0], v=[10.0, 20.0, 20.0, 5.0],
             desired_speed=[30.0, 30.0, 30.0, 5.0])
    tr.lane_from[0] = 0
    tr.changing[0] = True
    tr.lane_change_time[0] = 1.0
    tr.d[0] = 4.0
    tr.step(DT, 10000.0, 10.0, 0.0, EGO_LENGTH, EGO_WIDTH)
    assert tr.a[1] < -2.0 and tr.a[2] < -2.0    # followers in the old and the new lane
    assert tr.a[0] < -2.0                       # its old-lane leader, car 3, is slow and close


def test_ego_is_leader_in_every_lane_its_footprint_overlaps():
    road = FakeRoad(length=20000.0, curved=False)
    tr = make(road, {}, count=3, ego_s=10000.0, ego_lane=2)
    set_cars(tr, s=[960.0, 960.0, 960.0], lane=[0, 1, 2], v=20.0, desired_speed=20.0)
    tr.step(DT, 1000.0, 4.0, 0.0, EGO_LENGTH, EGO_WIDTH)    # stopped across the line of lanes 0 and 1
    assert tr.a[0] < -2.0 and tr.a[1] < -2.0
    assert tr.a[2] == pytest.approx(0.0, abs=0.01)
    tr.step(DT, 1000.0, 6.0, 0.0, EGO_LENGTH, EGO_WIDTH)    # back in lane 1's centre
    assert tr.a[0] >= 0.0 and tr.a[1] < -2.0                  # lane 0 is free again



def test_no_car_begins_a_change_into_the_lane_a_changing_ego_heads_for():
    """Car 0 in lane 0 wants lane 1; the ego beside it in lane 2 plans its way into lane 1 as well."""
    for goal_d, ego_s, expect in ((None, 1000.0, True),      # the ego keeps lane 2: lane 1 is free
                                  (6.0, 1000.0, False),     # it heads for lane 1 alongside: no
                                  (6.0, 1300.0, True)):     # it heads there far ahead: the gap is free
        _, tr = mobil_scene()
        tr.step(DT, ego_s, 10.0, 20.0, EGO_LENGTH, EGO_WIDTH, ego_goal_d=goal_d)
        assert bool(tr.changing[0]) is expect, (goal_d, ego_s)
