"""The world tick: the ego visits every committed point, and the books (collisions, road, lines)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs.config import env_config
from envs.sim.world import World

DT = 0.02


def make_world(road, seed=0, **overrides):
    cfg = env_config({"vehicles_count": 0, **overrides})
    return World(road, cfg, np.random.default_rng(seed))


def lane_path(world, speed, ticks, d=None):
    s = world.s + speed * DT * np.arange(1, ticks + 1)
    return s, np.full(ticks, world.d if d is None else d)


def test_the_ego_visits_every_committed_point(road):
    world = make_world(road)
    s, d = lane_path(world, 15.0, 100)
    d = d + 0.5 * np.sin(np.linspace(0, 3, 100))
    world.commit(s, d)
    x, y = road.to_xy(s, d)
    for k in range(100):
        world.tick()
        assert (world.x, world.y) == (x[k], y[k])
    assert world.ticks == 100 and world.time == pytest.approx(2.0)
    assert world.remaining == 0
    with pytest.raises(RuntimeError, match="no committed points"):
        world.tick()


def test_speed_progress_and_distance_are_measured_on_the_points(road):
    world = make_world(road)
    world.commit(*lane_path(world, 20.0, 250))
    events = world.advance(250)
    assert events.ticks == 250
    assert world.progress == pytest.approx(20.0 * 5.0, rel=1e-9)
    # lane 1 is longer than the reference line in left-hand curves: distance ≈ ṡ·(1 + κd)·t
    assert world.distance == pytest.approx(100.0, rel=0.07)
    assert world.speed == pytest.approx(world.distance / 5.0, rel=0.07)
    assert world.accel < 1.0 and world.jerk < 1.0


def test_commit_keeps_the_requested_points(road):
    world = make_world(road)
    s, d = lane_path(world, 10.0, 50)
    world.commit(s, d)
    world.advance(10)
    world.commit(s[20:40] + 0.1, d[20:40], keep=5)
    pending = world.pending()
    assert len(pending) == 25
    assert np.allclose(pending[:5, 2], road.wrap(s[10:15]))
    assert np.allclose(pending[5:, 2], road.wrap(s[20:40] + 0.1))


def test_collision_with_an_oriented_rectangle(road):
    world = make_world(road, vehicles_count=1, traffic="light")
    tr = world.traffic
    world.commit(*lane_path(world, 0.0, 10))
    # a car parked right in front, overlapping by 10 cm
    tr.s[0] = world.s + 0.5 * (tr.length[0] + world.ego_length) - 0.1
    tr.d[0] = world.d
    tr.v[0] = 0.0
    assert world.tick().collision
    # the same car 20 cm clear of the bumper: no collision
    world = make_world(road, vehicles_count=1, traffic="light")
    tr = world.traffic
    world.commit(*lane_path(world, 0.0, 10))
    tr.s[0] = world.s + 0.5 * (tr.length[0] + world.ego_length) + 0.2
    tr.d[0], tr.v[0] = world.d, 0.0
    assert not world.tick().collision
    # side by side in the next lane, 0.1 m apart laterally: no collision; overlapping: collision
    for lateral_gap, hit in ((0.1, False), (-0.1, True)):
        world = make_world(road, vehicles_count=1, traffic="light")
        tr = world.traffic
        world.commit(*lane_path(world, 0.0, 10))
        tr.s[0], tr.v[0] = world.s, 0.0
        tr.d[0] = world.d + 0.5 * (tr.width[0] + world.ego_width) + lateral_gap
        assert world.tick().collision is hit


def test_leaving_the_road_is_reported(road):
    world = make_world(road)
    world.commit(*lane_path(world, 5.0, 5, d=0.7))
    assert world.tick().off_road
    world = make_world(road)
    world.commit(*lane_path(world, 5.0, 5, d=11.3))
    assert world.tick().off_road
    world = make_world(road)
    world.commit(*lane_path(world, 5.0, 5, d=0.9))
    assert not world.tick().off_road


def test_straddling_a_lane_line_for_more_than_3_s(road):
    world = make_world(road)
    world.commit(*lane_path(world, 10.0, 200, d=4.0))  # right on the line between lanes 0 and 1
    first = world.advance(150)  # 3.0 s: still allowed
    assert not first.straddle_exceeded and world.straddle_time == pytest.approx(3.0)
    assert world.advance(1).straddle_exceeded
    # back in a lane: the clock restarts
    world.commit(*lane_path(world, 10.0, 10, d=6.0), keep=0)
    world.tick()
    assert world.straddle_time == 0.0


def test_same_seed_same_world_bit_for_bit(road):
    def run(seed):
        world = make_world(road, seed=seed, vehicles_count=None, traffic="heavy")
        world.commit(*lane_path(world, 18.0, 600))
        world.advance(600)
        tr = world.traffic
        return np.concatenate([tr.s, tr.d, tr.v]), tr.lane_change_count

    a, changes_a = run(4)
    b, changes_b = run(4)
    c, _ = run(5)
    assert np.array_equal(a, b) and changes_a == changes_b
    assert not np.array_equal(a, c)


def test_trace_holds_every_tick_in_float64(road):
    world = make_world(road, vehicles_count=7, traffic="light", record_trace=True)
    world.commit(*lane_path(world, 12.0, 60))
    world.advance(25)
    world.advance(25)
    trace = world.take_trace()
    assert trace["x"].shape == (50,) and trace["x"].dtype == np.float64
    assert trace["others"]["x"].shape == (50, 7) and trace["others"]["s"].dtype == np.float64
    assert np.allclose(np.diff(trace["t"]), DT)
    x, y = road.to_xy(trace["s"], trace["d"])
    assert np.allclose(x, trace["x"]) and np.allclose(y, trace["y"])
    ox, oy = road.to_xy(trace["others"]["s"], trace["others"]["d"])
    assert np.allclose(ox, trace["others"]["x"]) and np.allclose(oy, trace["others"]["y"])
    assert world.take_trace()["x"].shape == (0,)


def test_the_traffic_counts_its_own_lane_changes(road):
    """Every change begun during world ticks is counted once, by the traffic itself."""
    world = make_world(road, vehicles_count=None, traffic="heavy")
    world.commit(*lane_path(world, 15.0, 400))
    seen = 0
    for _ in range(400):
        world.tick()
        seen += int(world.traffic.began_change.sum())
    assert seen > 0 and world.traffic.lane_change_count == seen


def test_no_car_beyond_the_collision_reach_can_touch_the_ego(road):
    """The broad phase: at |Δs| just beyond ``rules.collision_reach`` the centres are farther
    apart than the two circumscribed radii, on the tightest curve, for any pair of offsets."""
    world = make_world(road, traffic="heavy", vehicles_count=None)
    rules, drivers = world.rules, world.traffic_config["drivers"]
    radii = 0.5 * np.hypot(world.ego_length, world.ego_width) + 0.5 * np.hypot(drivers["length"][1],
                                                                               drivers["width"][1])
    s = np.arange(0.0, road.length, 0.5)
    tightest = s[np.argsort(-np.abs(road.curvature(s)))[:40]]  # both hands, around the sharpest bends
    offsets = np.linspace(-1.0, road.width + 1.0, 15)
    for s_ego in tightest:
        for side in (-1.0, 1.0):
            s_car = s_ego + side * rules.collision_reach * 1.0001
            for d_ego in offsets:
                ex, ey = road.to_xy(s_ego, d_ego)
                cx, cy = road.to_xy(np.full(offsets.size, s_car), np.clip(offsets, 0.0, road.width))
                assert np.all(np.hypot(cx - ex, cy - ey) > radii)
    # and a car right at the sum of the radii on a straight is caught
    assert rules.collision_reach >= radii


def _watch_by_every_car(world, watch, ego):
    """What the watch must see, by a pass over every car: (hit, triggered, follower)."""
    from envs.sim.primitives import boxes_overlap
    from envs.sim.world import S, D, X, Y, YAW, _pose
    tr, rules, pieces = world.traffic, world.rules, world.road.pieces
    length = pieces.length
    ds = tr.s - ego[S]
    ds = np.where(ds > 0.5 * length, ds - length, ds)
    ds = np.where(ds < -0.5 * length, ds + length, ds)
    in_path = (ds < 0.0) & (np.abs(tr.d - ego[D]) < 0.5 * (tr.width + rules.ego_width))
    follower = int(np.flatnonzero(in_path)[np.argmax(ds[in_path])]) if in_path.any() else -1
    triggered = bool(np.any((tr.lane == watch.lane) & (np.abs(ds) < watch.within)
                            & (tr.began_change | ((ds > 0.0) & (tr.a < -watch.brake_trigger)))))
    d_dot = tr.scratch.d_dot
    hit = False
    for c in np.flatnonzero(np.abs(ds) <= rules.collision_reach):
        px, py, heading = _pose(pieces, tr.s[c], tr.d[c])
        yaw = heading - math.atan2(d_dot[c], tr.v[c])
        hit |= boxes_overlap(ego[X], ego[Y], ego[YAW], rules.ego_length, rules.ego_width, px, py, yaw,
                             tr.cars.length[c], tr.width[c], 0.0)
    return hit, triggered, follower


@pytest.mark.parametrize("speed_up", [1.0, 3.0])
def test_the_watch_near_the_ego_sees_what_a_pass_over_every_car_sees(road, speed_up):
    """The world's watch walks the traffic's order of s out from the ego instead of looking at
    every car. At every tick of a heavy run (and with every car three times as fast, so that a
    tick moves cars past each other) it finds the same follower, trigger and collision as a pass
    over all cars, also with the ego put onto a nearby car or across the lanes."""
    from envs.sim.world import S, D, X, Y, YAW, Watch, _pose, _watch_cars
    world = make_world(road, traffic="heavy", vehicles_count=None)
    tr = world.traffic
    tr.v[:] *= speed_up
    rng = np.random.default_rng(3)
    s, d = lane_path(world, 20.0, 1500)
    world.commit(s, d)
    hits = triggers = followers = 0
    for k in range(1500):
        world.tick()
        watch = Watch(True, int(rng.integers(3)), 100.0, 0.02)  # a low trigger: it fires often
        ego = world._ego.copy()
        cases = [ego]
        near = np.flatnonzero(np.abs((tr.s - ego[S] + 0.5 * road.length) % road.length - 0.5 * road.length) < 30.0)
        if near.size:  # the ego onto a nearby car, off its centre: a hit to find
            c = int(rng.choice(near))
            on_car = ego.copy()
            on_car[S], on_car[D] = tr.s[c] + rng.uniform(-2.0, 2.0), tr.d[c] + rng.uniform(-1.0, 1.0)
            on_car[X], on_car[Y], on_car[YAW] = _pose(road.pieces, on_car[S], on_car[D])
            cases.append(on_car)
        for case in cases:
            seen = _watch_cars(case, world.rules, watch, road.pieces, tr.cars, tr.scratch)
            expected = _watch_by_every_car(world, watch, case)
            assert tuple(seen) == expected, (k, seen, expected)
            hits += expected[0]
            triggers += expected[1]
            followers += expected[2] >= 0
    assert hits > 100 and triggers > 10 and followers > 1000


def test_the_watch_finds_a_car_that_overtook_within_the_tick(road):
    """The walk out from the ego trusts the order of the tick's start only as far as the tick
    moved the cars: a car that came from behind two others to hit the ego in one tick is found,
    as the follower and as a collision."""
    world = make_world(road, traffic="heavy", vehicles_count=4)
    tr, reach = world.traffic, world.rules.collision_reach
    world.commit(*lane_path(world, 0.0, 5))  # the ego stands in lane 1
    ego_s, lane_1, lane_0 = world.s, float(road.lane_center(1)), float(road.lane_center(0))
    # F: the follower, Y: farther back in another lane, X: farther back still and very fast;
    # A: a car well ahead (the walk ahead stops at it)
    tr.s[:] = [ego_s - (reach + 0.5), ego_s - (reach + 1.0), ego_s - (reach + 1.5), ego_s + 50.0]
    tr.d[:] = [lane_1, lane_0, lane_1, lane_1]
    tr.lane[:] = tr.lane_from[:] = [1, 0, 1, 1]
    tr.v[:] = [0.0, 0.0, 220.0, 0.0]  # X moves ~4.4 m in the tick: past F and Y, onto the ego
    tr.next_decision[:] = 1e9
    events = world.tick()
    assert tr.s[2] > ego_s - 4.0  # it did overtake
    assert events.collision
