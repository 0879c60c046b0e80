"""Tests of envs.sim.traffic over many ticks: what a tick keeps for the next, long runs in heavy
traffic, determinism, lane queries and trucks (its rules one by one: tests/test_traffic.py)."""

from __future__ import annotations
import math
import numpy as np
import pytest
from envs.sim.scene import lane_neighbours
from envs.sim.primitives import idm_accel
from envs.sim.traffic import Traffic
from envs.sim.traffic_config import resolve_traffic_config
from envs.units import MPH
from traffic_helpers import DT, EGO_LENGTH, EGO_WIDTH, FakeRoad, LOOP, ego_leader_gap, ego_model_accel, make, mobil_scene, overlapping_pairs, set_cars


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
