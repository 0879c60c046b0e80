"""Tests of envs.sim.traffic: IDM car following, MOBIL lane changes, placement, config, determinism.

The traffic only needs a duck-typed road (length, lanes, lane_width, grid_step, kappa_grid), so
these tests use a fake one: a circle of the Udacity loop's length or a straight-like loop.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs.config import load_yaml
from envs.sim.scene import lane_neighbours
from envs.sim.primitives import idm_accel
from envs.sim.traffic import Traffic
from envs.sim.traffic_config import resolve_traffic_config
from envs.units import MPH

DT = 0.02
LOOP = 6946.0
EGO_LENGTH, EGO_WIDTH = 4.8, 1.9


class FakeRoad:
    """A loop of constant curvature: a circle (curved=True) or a straight loop (kappa = 0)."""

    def __init__(self, length: float = LOOP, curved: bool = True, lanes: int = 3, step: float = 1.0):
        self.length = float(length)
        self.lanes = lanes
        self.lane_width = 4.0
        n = int(round(length / step))
        self.grid_step = self.length / n
        self.kappa = 2.0 * math.pi / self.length if curved else 0.0
        self.kappa_grid = np.full(n, self.kappa)


def make(road: FakeRoad, traffic="medium", count=None, seed=0, ego_s=124.8, ego_lane=1, **kwargs) -> Traffic:
    cfg = resolve_traffic_config(traffic, count, road.length, road.lanes)
    return Traffic(road, cfg, np.random.default_rng(seed), ego_s, ego_lane, **kwargs)


def set_cars(tr: Traffic, s, lane, v, desired_speed=None) -> None:
    """Put the traffic into a hand-made state (cars in lane centres, no change in progress)."""
    tr.s[:] = s
    tr.lane[:] = lane
    tr.lane_from[:] = lane
    tr.d[:] = tr.lane_centres[tr.lane]
    tr.v[:] = v
    if desired_speed is not None:
        tr.desired_speed[:] = desired_speed
    tr.changing[:] = False
    tr.cooldown_left[:] = 0.0
    tr.next_decision[:] = 1e9  # nobody decides unless a test says so


def ego_model_accel(tr: Traffic, gap: float, ego_v: float, leader_v: float) -> float:
    """The IDM acceleration of the traffic's model of the ego (configs/traffic.yaml ego_model)."""
    em, idm = tr.config["ego_model"], tr.config["idm"]
    return idm_accel(ego_v, em["desired_speed_mph"] * MPH, em["time_headway"], em["min_gap"],
                     em["max_accel"], em["comfort_decel"], gap, ego_v - leader_v, idm["delta"],
                     idm["max_decel"])


def ego_leader_gap(tr: Traffic, ego_s: float, ego_lane: int) -> tuple[float, float]:
    """Gap [m] from the ego to its leader in its lane and the leader's speed (inf, 0 if none)."""
    ahead, _, _, _ = lane_neighbours(tr.s, tr.d, tr.length, tr.width, ego_s, EGO_LENGTH, tr.loop_length,
                                     tr.lane_width, tr.lanes, 0.5 * tr.loop_length, 1)
    j = int(ahead[ego_lane, 0])
    if j < 0:
        return math.inf, 0.0
    gap = float(tr.lane_distance(ego_lane, ego_s, tr.s[j])) - 0.5 * (tr.length[j] + EGO_LENGTH)
    return gap, float(tr.v[j])


def overlapping_pairs(tr: Traffic, road: FakeRoad, window: int = 8) -> np.ndarray:
    """Pairs of traffic cars whose Frenet boxes overlap (laterally and longitudinally).

    Cars are compared with their next ``window`` neighbours in s order (round the loop): any
    two overlapping cars lie within one car length in s, and at most a handful of cars fit there.
    """
    n = tr.count
    order = np.argsort(tr.s)
    found = []
    for k in range(1, min(window, n - 1) + 1):
        i, j = order, np.roll(order, -k)
        ds = np.mod(tr.s[j] - tr.s[i] + 0.5 * road.length, road.length) - 0.5 * road.length
        kappa = np.asarray(road.kappa_grid)[(tr.s[i] / road.grid_step).astype(np.int64) % len(road.kappa_grid)]
        ds_m = ds * (1.0 + kappa * 0.5 * (tr.d[i] + tr.d[j]))
        lateral = np.abs(tr.d[i] - tr.d[j]) < 0.5 * (tr.width[i] + tr.width[j])
        longitudinal = np.abs(ds_m) < 0.5 * (tr.length[i] + tr.length[j])
        hit = lateral & longitudinal
        if hit.any():
            found.append(np.column_stack([i[hit], j[hit]]))
    return np.concatenate(found) if found else np.empty((0, 2), dtype=np.int64)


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

def mobil_scene(extra_s=None, extra_v=25.0, **config):
    """Car 0 in lane 0 stuck behind a slow car 1; optional car 2 in lane 1 at ``extra_s``."""
    road = FakeRoad(length=20000.0, curved=False)
    n = 2 if extra_s is None else 3
    tr = make(road, dict(config), count=n, ego_s=10000.0, ego_lane=2)
    s = [1000.0, 1025.0] + ([] if extra_s is None else [extra_s])
    v = [20.0, 10.0] + ([] if extra_s is None else [extra_v])
    set_cars(tr, s=s, lane=[0, 0] + ([] if extra_s is None else [1]), v=v,
             desired_speed=[30.0, 10.0] + ([] if extra_s is None else [30.0]))
    tr.next_decision[0] = 0.0  # car 0 decides in the first tick
    return road, tr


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

# --- what the tick keeps between ticks ------------------------------------------------------------

def test_a_car_moved_across_lanes_between_ticks_changes_its_neighbours():
    """The lane lists are kept while nothing changes: a car put into another lane by hand (its
    station, so the order, untouched) leaves its follower a free road the very next tick."""
    road = FakeRoad(length=20000.0, curved=False)
    tr = make(road, {}, count=2, ego_s=10000.0, ego_lane=2)
    set_cars(tr, s=[1030.0, 1000.0], lane=1, v=[5.0, 20.0], desired_speed=[5.0, 20.0])
    for _ in range(2):
        tr.step(DT, 10000.0, 10.0, 0.0, EGO_LENGTH, EGO_WIDTH)
    assert tr.a[1] < -2.0  # closing on its slow leader
    tr.lane[0] = tr.lane_from[0] = 0
    tr.d[0] = tr.lane_centres[0]
    tr.step(DT, 10000.0, 10.0, 0.0, EGO_LENGTH, EGO_WIDTH)
    assert tr.a[1] > 0.0  # a free road: back up towards its desired speed


def test_kept_lane_lists_drive_like_lists_rebuilt_every_tick():
    """Keeping the lists on the ticks where nothing changed gives the traffic a rebuild gives."""
    road = FakeRoad()
    kept, rebuilt = make(road, "heavy", seed=4), make(road, "heavy", seed=4)
    ego_s = 124.8
    for k in range(int(60.0 / DT)):
        ego_s = (ego_s + 15.0 * DT) % road.length
        ego_d = 6.0 + 2.5 * math.sin(0.004 * k)  # across the lines: the ego's lanes change too
        rebuilt.scratch.lists_key[0] = 0  # forget the last fill: rebuild
        for tr in (kept, rebuilt):
            tr.step(DT, ego_s, ego_d, 15.0, EGO_LENGTH, EGO_WIDTH)
    assert kept.lane_change_count == rebuilt.lane_change_count > 20
    for name in ("s", "d", "v", "a", "lane", "lane_from", "changing", "next_decision"):
        assert np.array_equal(getattr(kept, name), getattr(rebuilt, name)), name


def test_driver_parameters_written_between_ticks_take_effect():
    """The tick keeps 2 sqrt(a b) per driver, renewed when a_max or b is written."""
    road = FakeRoad(length=20000.0, curved=False)
    tr = make(road, {}, count=2, ego_s=10000.0, ego_lane=2)
    set_cars(tr, s=[1030.0, 1000.0], lane=1, v=[15.0, 15.0], desired_speed=[15.0, 25.0])
    idm = tr.config["idm"]

    def expected_follower_accel() -> float:
        gap = 30.0 - 0.5 * (tr.length[0] + tr.length[1])
        return idm_accel(tr.v[1], tr.desired_speed[1], tr.time_headway[1], tr.min_gap[1], tr.max_accel[1],
                         tr.comfort_decel[1], gap, tr.v[1] - tr.v[0], idm["delta"], idm["max_decel"])

    tr.step(DT, 10000.0, 10.0, 0.0, EGO_LENGTH, EGO_WIDTH)
    for max_accel, comfort_decel in ((1.2, 1.6), (1.2, 2.4), (1.9, 2.4)):
        tr.s[:] = [1030.0, 1000.0]
        tr.v[:] = 15.0
        tr.max_accel[1], tr.comfort_decel[1] = max_accel, comfort_decel
        expected = expected_follower_accel()
        tr.step(DT, 10000.0, 10.0, 0.0, EGO_LENGTH, EGO_WIDTH)
        assert tr.a[1] == expected


def test_the_lateral_rates_a_tick_leaves_are_d_dot():
    """The world reads the rates the lateral phase leaves in the scratch; they are ``d_dot()``."""
    road = FakeRoad()
    tr = make(road, "heavy", seed=6)
    changing_ticks = 0
    for _ in range(int(30.0 / DT)):
        tr.step(DT, 124.8, 6.0, 0.0, EGO_LENGTH, EGO_WIDTH)
        assert np.array_equal(tr.scratch.d_dot, tr.d_dot())
        changing_ticks += bool(tr.changing.any())
    assert changing_ticks > 100


# --- long runs ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def heavy_run():
    """Ten simulated minutes of heavy traffic around an IDM-driven ego in lane 1, checked every tick."""
    road = FakeRoad()
    tr = make(road, "heavy", seed=11)
    ego_s, ego_v, ego_lane = 124.8, 15.0, 1
    lines = road.lane_width * np.arange(1, road.lanes)
    straddle = np.zeros(tr.count)
    stats = dict(collisions=0, max_straddle=0.0, d_min=np.inf, d_max=-np.inf, lat_acc=0.0, lat_jerk=0.0,
                 rate_error=0.0, changes_started=0)
    history = [tr.d.copy()]
    d_dot_prev = tr.d_dot()
    for _ in range(int(600.0 / DT)):
        gap, lead_v = ego_leader_gap(tr, ego_s, ego_lane)
        acc = ego_model_accel(tr, gap, ego_v, lead_v)
        ego_v = max(0.0, ego_v + acc * DT)
        ego_s = (ego_s + ego_v * DT / (1.0 + road.kappa * 6.0)) % road.length
        tr.step(DT, ego_s, 6.0, ego_v, EGO_LENGTH, EGO_WIDTH)
        stats["changes_started"] += int(tr.began_change.sum())
        stats["collisions"] += len(overlapping_pairs(tr, road))
        stats["d_min"] = min(stats["d_min"], tr.d.min())
        stats["d_max"] = max(stats["d_max"], tr.d.max())
        across = np.any(np.abs(tr.d[:, None] - lines[None, :]) < 0.5 * tr.width[:, None], axis=1)
        straddle = np.where(across, straddle + DT, 0.0)
        stats["max_straddle"] = max(stats["max_straddle"], straddle.max())
        d_dot = tr.d_dot()
        stats["rate_error"] = max(stats["rate_error"],
                                  np.abs((tr.d - history[-1]) / DT - 0.5 * (d_dot + d_dot_prev)).max())
        d_dot_prev = d_dot
        history = (history + [tr.d.copy()])[-4:]
        if len(history) == 4:
            h = history
            stats["lat_acc"] = max(stats["lat_acc"], np.abs(h[3] - 2 * h[2] + h[1]).max() / DT**2)
            stats["lat_jerk"] = max(stats["lat_jerk"], np.abs(h[3] - 3 * h[2] + 3 * h[1] - h[0]).max() / DT**3)
    stats["traffic"] = tr
    return stats


def test_no_traffic_collisions_in_ten_heavy_minutes(heavy_run):
    assert heavy_run["traffic"].count == 292
    assert heavy_run["collisions"] == 0
    assert 0.8 < heavy_run["d_min"] and heavy_run["d_max"] < 11.2
    assert heavy_run["changes_started"] == heavy_run["traffic"].lane_change_count > 50


def test_lane_changes_are_smooth_and_short_across_lines(heavy_run):
    mob = heavy_run["traffic"].config["mobil"]
    shortest, shift = mob["duration"][0], 4.0
    # the quintic's peaks: |d''| <= 10/sqrt(3) Δ/D², |d'''| <= 60 Δ/D³
    assert heavy_run["lat_acc"] <= 10.0 / math.sqrt(3.0) * shift / shortest**2 * 1.02
    assert heavy_run["lat_jerk"] <= 60.0 * shift / shortest**3 * 1.05
    assert heavy_run["rate_error"] < 1e-3      # d_dot() is the derivative of d
    assert 0.0 < heavy_run["max_straddle"] <= mob["max_straddle_time"]


def test_heavy_traffic_on_the_project_road(road):
    """A minute of heavy traffic on the real loop (varying curvature): no overlaps, all on the road."""
    tr = make(road, "heavy", seed=2)
    ego_s, ego_v = 124.8, 15.0
    kappa = np.asarray(road.kappa_grid)
    for _ in range(int(60.0 / DT)):
        gap, lead_v = ego_leader_gap(tr, ego_s, 1)
        ego_v = max(0.0, ego_v + ego_model_accel(tr, gap, ego_v, lead_v) * DT)
        kap = kappa[int(ego_s / road.grid_step) % kappa.size]
        ego_s = (ego_s + ego_v * DT / (1.0 + kap * 6.0)) % road.length
        tr.step(DT, ego_s, 6.0, ego_v, EGO_LENGTH, EGO_WIDTH)
        assert len(overlapping_pairs(tr, road)) == 0
    assert np.all((tr.d > 0.8) & (tr.d < 11.2)) and tr.lane_change_count > 0
    assert 10.0 < tr.v.mean() < 27.0


def test_cut_ins_ahead_of_a_fixed_speed_ego():
    """A slow, fixed-speed ego in lane 1: cars change into its lane ahead of it, never too close."""
    road = FakeRoad()
    tr = make(road, "medium", seed=5)
    ego_s, ego_v, ego_lane = 124.8, 14.0, 1
    limit = tr.config["mobil"]["ego_safe_decel"]
    cut_ins = 0
    for _ in range(int(240.0 / DT)):
        ego_s = (ego_s + ego_v * DT / (1.0 + road.kappa * 6.0)) % road.length
        s_before, v_before = tr.s.copy(), tr.v.copy()
        gap_lead, _ = ego_leader_gap(tr, ego_s, ego_lane)
        tr.step(DT, ego_s, 6.0, ego_v, EGO_LENGTH, EGO_WIDTH)
        new = np.flatnonzero(tr.began_change & (tr.lane == ego_lane))
        for i in new:
            gap = float(tr.lane_distance(ego_lane, ego_s, s_before[i])) - 0.5 * (tr.length[i] + EGO_LENGTH)
            if 0.0 < gap < min(150.0, gap_lead):  # the ego is its new follower
                cut_ins += 1
                assert ego_model_accel(tr, gap, ego_v, v_before[i]) >= -limit - 1e-9
    assert tr.lane_change_count > 0
    assert cut_ins > 0


def test_lateral_motion_signs():
    _, tr = mobil_scene()
    tr.step(DT, 10000.0, 10.0, 20.0, EGO_LENGTH, EGO_WIDTH)
    for _ in range(40):
        tr.step(DT, 10000.0, 10.0, 20.0, EGO_LENGTH, EGO_WIDTH)
    assert tr.changing[0] and 2.0 < tr.d[0] < 6.0
    assert tr.d_dot()[0] > 0.0 and tr.heading_offset()[0] < 0.0   # rightwards: clockwise of the tangent
    assert tr.d_dot()[1] == 0.0 and tr.heading_offset()[1] == 0.0
    for _ in range(int(4.0 / DT)):
        tr.step(DT, 10000.0, 10.0, 20.0, EGO_LENGTH, EGO_WIDTH)
    assert not tr.changing[0] and tr.d[0] == 6.0 and tr.lane_from[0] == 1 and tr.cooldown_left[0] > 0.0


# --- determinism --------------------------------------------------------------------------------

def _snapshot(seed: int) -> dict[str, bytes]:
    road = FakeRoad()
    tr = make(road, "medium", seed=seed)
    ego_s = 124.8
    for _ in range(int(60.0 / DT)):
        ego_s = (ego_s + 18.0 * DT) % road.length
        tr.step(DT, ego_s, 6.0, 18.0, EGO_LENGTH, EGO_WIDTH)
    names = ("s", "d", "v", "a", "lane", "lane_from", "changing", "length", "width", "desired_speed",
             "politeness", "next_decision", "cooldown_left", "lane_change_time")
    out = {name: getattr(tr, name).tobytes() for name in names}
    out["count"] = str(tr.lane_change_count).encode()
    return out


def test_same_seed_same_traffic_bit_for_bit():
    a, b, c = _snapshot(7), _snapshot(7), _snapshot(8)
    assert a == b
    assert a["s"] != c["s"] and a["desired_speed"] != c["desired_speed"]


# --- queries ------------------------------------------------------------------------------------

def test_lane_neighbours_wrap_and_count_changing_cars_in_both_lanes():
    s = np.array([10.0, 990.0, 500.0, 20.0, 30.0])
    d = np.array([6.0, 6.0, 6.0, 8.0, 2.0])   # car 3 is on the line between lanes 1 and 2
    length, width = np.full(5, 4.0), np.full(5, 2.0)
    ahead, ahead_gap, behind, behind_gap = lane_neighbours(s, d, length, width, 995.0, 4.0, 1000.0, 4.0, 3, 600.0, 2)
    assert list(ahead[1]) == [0, 3] and behind[1] == 1              # wraps past s = 0
    assert ahead_gap[1, 0] == pytest.approx(15.0 - 4.0)             # bumper to bumper
    assert list(ahead[2]) == [3, -1]                                # the changing car is in lane 2 too
    assert list(ahead[0]) == [4, -1] and behind[0] == -1
    ahead, _, behind, _ = lane_neighbours(s, d, length, width, 15.0, 4.0, 1000.0, 4.0, 3, 600.0, 1)
    assert ahead[1, 0] == 3 and behind[1] == 0


# --- trucks ----------------------------------------------------------------------------------------

TRUCKS = {"preset": "medium", "drivers": {"trucks_share": 0.3}}


def test_trucks_are_drawn_in_the_right_lanes_with_their_own_parameters():
    """A share of the cars, all starting in the two right lanes, long and slow as configured; a
    config without trucks draws the cars it always did."""
    road = FakeRoad()
    tr = make(road, TRUCKS, seed=5)
    trucks = tr.truck
    spec = tr.config["drivers"]["trucks"]
    assert 0.2 < trucks.mean() < 0.4
    assert set(tr.lane[trucks].tolist()) <= {1, 2} and trucks[tr.lane == 0].sum() == 0
    assert np.all((tr.length[trucks] >= spec["length"][0]) & (tr.length[trucks] <= spec["length"][1]))
    mph = tr.desired_speed[trucks] / MPH
    assert np.all((mph >= spec["desired_speed_mph"][0] - 1e-9) & (mph <= spec["desired_speed_mph"][1] + 1e-9))
    assert not np.any(tr.assertive & trucks)
    assert tr.length[~trucks].max() <= tr.config["drivers"]["length"][1]
    plain, zero_share = make(road, "medium", seed=5), make(road, {"preset": "medium", "drivers": {"trucks_share": 0.0}},
                                                           seed=5)
    for name in ("s", "v", "length", "desired_speed", "time_headway", "politeness", "next_decision"):
        np.testing.assert_array_equal(getattr(plain, name), getattr(zero_share, name))
    assert not plain.truck.any()


def test_trucks_keep_to_the_right_lanes_and_drift_right():
    """Four simulated minutes of medium traffic with trucks: no truck is ever in (or heading to, or
    leaving) the inner lane, no collision, and the trucks move right when they may."""
    road = FakeRoad()
    tr = make(road, TRUCKS, seed=2)
    trucks = tr.truck
    right_lane_start = int((tr.lane[trucks] == 2).sum())
    inner_lane_visits, collisions = 0, 0
    for k in range(int(240 / DT)):
        tr.step(DT, (124.8 + 20.0 * k * DT) % road.length, 6.0, 20.0, EGO_LENGTH, EGO_WIDTH)
        inner_lane_visits += int(np.sum(trucks & ((tr.lane == 0) | (tr.lane_from == 0))))
        if k % 50 == 0:
            collisions += len(overlapping_pairs(tr, road))
    assert inner_lane_visits == 0 and collisions == 0
    assert int((tr.lane[trucks] == 2).sum()) > right_lane_start + 5
    assert np.all(tr.d[trucks] > 4.0 + 0.5 * tr.width[trucks])   # never over the inner lane line


@pytest.mark.parametrize("drivers, key", [({"trucks_share": 1.5}, "traffic.drivers.trucks_share"),
                                          ({"trucks": {"lanes": 0}}, "traffic.drivers.trucks.lanes"),
                                          ({"trucks": {"keep_right_bias": -0.1}}, "traffic.drivers.trucks.keep_right_bias"),
                                          ({"trucks": {"length": [18.0, 12.0]}}, "traffic.drivers.trucks.length"),
                                          ({"trucks": {"axles": 5}}, "traffic.drivers.trucks")])
def test_truck_keys_are_checked(drivers, key):
    from envs.config import ConfigError
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        resolve_traffic_config({"preset": "medium", "drivers": drivers}, None, LOOP, 3)


def _lane_list_pairs(tr: Traffic):
    """(lane, car, the vehicle ahead of it in that lane's list or -1) for every car in every lane
    list it is in (the ego is in them as a leader only)."""
    lists, counts = tr.scratch.lists, tr.scratch.counts
    for k in range(tr.lanes):
        row = lists[k, :counts[k]]
        for p, c in enumerate(row):
            if c != tr.count:
                yield k, c, (row[(p + 1) % len(row)] if len(row) > 1 else -1)


def _leaders_from_lists(tr: Traffic) -> tuple[np.ndarray, np.ndarray]:
    """Each car's leader in its lane's list and (changing) in the list of the lane it leaves."""
    leader, leader_from = np.full(tr.count, -1), np.full(tr.count, -1)
    for k, c, ahead in _lane_list_pairs(tr):
        (leader if tr.lane[c] == k else leader_from)[c] = ahead
    return leader, leader_from


def _idm_over_lane_lists(tr: Traffic) -> np.ndarray:
    """The IDM phase as a pass over the lane lists: each car's least acceleration over the
    leaders of the lanes it occupies, lane by lane (what the tick's per-car kernel must equal)."""
    from envs.sim.driving_rules import pair_accel
    accel = np.full(tr.count, np.inf)
    geo = tr.geometry
    for k, c, ahead in _lane_list_pairs(tr):
        acc = pair_accel(c, ahead, geo.centre[k], geo.total[k], tr.cars, tr.drivers, tr.model, tr.scratch)
        accel[c] = acc if acc < accel[c] else accel[c]
    return accel


def test_kept_leaders_and_the_per_car_idm_match_the_lane_lists():
    """The tick keeps each car's leader between ticks and runs IDM car by car: after every tick
    of two heavy minutes (lane changes begun, the ego across lines) the leaders are those of the
    lane lists, and the accelerations are bit for bit those of a pass over the lists."""
    from envs.sim.traffic_tick import idm_accelerations
    road = FakeRoad()
    tr = make(road, "heavy", seed=8)
    ego_s, changes, changing_ticks, checked = 124.8, 0, 0, 0
    for k in range(int(120.0 / DT)):
        ego_s = (ego_s + 14.0 * DT) % road.length
        tr.step(DT, ego_s, 6.0 + 2.5 * math.sin(0.003 * k), 14.0, EGO_LENGTH, EGO_WIDTH)
        changes += int(tr.began_change.sum())
        changing_ticks += bool(tr.changing.any())
        leader, leader_from = _leaders_from_lists(tr)
        assert np.array_equal(tr.scratch.leader, leader), k
        assert np.array_equal(tr.scratch.leader_from[tr.changing], leader_from[tr.changing]), k
        # (the IDM phase runs before the lateral one: where a change ended in this tick, the
        # lists still hold the car in both lanes, so compare on the ticks they are current)
        lane_sets = (1 << tr.lane) | np.where(tr.changing, 1 << tr.lane_from, 0)
        if (k % 50 == 0 or tr.began_change.any()) and np.array_equal(lane_sets, tr.scratch.lane_sets):
            checked += 1
            expected = _idm_over_lane_lists(tr)
            idm_accelerations(tr.cars, tr.drivers, tr.geometry, tr.model, tr.scratch)
            assert np.array_equal(tr.a, expected), k
    assert changes > 50 and changing_ticks > 1000 and checked > 100


def test_the_arrays_a_copy_reads_are_its_own():
    """``Traffic.arrays`` keeps its views of the groups; a deepcopy or a pickle reads its own
    groups (a view of the original's would not move with the copy)."""
    import copy
    import pickle
    tr = make(FakeRoad(), "medium", seed=2)
    tr.arrays()  # the views kept on the original
    for twin in (copy.deepcopy(tr), pickle.loads(pickle.dumps(tr))):
        twin.step(DT, 124.8, 6.0, 15.0, EGO_LENGTH, EGO_WIDTH)
        for name, view in zip(("s", "d", "v", "lane", "length", "width"), twin.arrays(), strict=True):
            assert np.array_equal(view, getattr(twin, name)) and np.shares_memory(view, getattr(twin, name)), name
        assert not np.array_equal(twin.arrays()[0], tr.arrays()[0])  # the copy drove on, the original did not
