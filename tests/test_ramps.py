"""Ramps (envs/task.py, the traffic's ramp and parking lanes): the config's checks, cars let in at
an on-ramp that merge into the edge lane before its acceleration lane ends, cars that leave by an
off-ramp and wait off the road, the same count of cars throughout, and seeded episodes that repeat."""

from __future__ import annotations

import copy
import re

import numpy as np
import pytest

from envs.config import ConfigError
from envs.env import HighwayLoopEnv
from envs.planning.behaviour import Behaviour
from envs.sim.scene import lane_neighbours

ON = {"s": 1500.0, "length": 250.0, "taper": 40.0, "rate": 1800.0, "speed_mph": 30.0, "queue": 3}
OFF = {"s": 1000.0, "length": 200.0, "share": 0.5, "approach": 600.0}
RAMPS = {"on_ramps": [ON], "off_ramps": [OFF]}
DT = 0.02


def make_env(task: dict, **config) -> HighwayLoopEnv:
    return HighwayLoopEnv({"traffic": "medium", "task": task, **config})


@pytest.mark.parametrize("task, key", [
    ({"on_ramps": [{**ON, "rate": -60.0}]}, "task.on_ramps[0].rate"),             # a negative rate
    ({"on_ramps": [{**ON, "speed_mph": 0.0}]}, "task.on_ramps[0].speed_mph"),
    ({"on_ramps": [{**ON, "queue": -1}]}, "task.on_ramps[0].queue"),
    ({"on_ramps": [{**ON, "lane": 2}]}, "task.on_ramps[0].lane"),                  # an unknown key
    ({"on_ramps": [{"length": 100.0}]}, "task.on_ramps[0].s"),                     # missing
    ({"on_ramps": [{**ON, "s": 9000.0}]}, "task.on_ramps[0].s"),                   # beyond the loop
    ({"off_ramps": [{**OFF, "share": 1.5}]}, "task.off_ramps[0].share"),
    ({"off_ramps": [{**OFF, "approach": 100.0}]}, "task.off_ramps[0].approach"),   # inside its own lane
    ({"on_ramps": [{**ON, "queue": 0}]}, "task.on_ramps"),                         # nobody could ever enter
    ({"on_ramps": [ON, {**ON, "s": 1600.0}]}, "task.on_ramps[0]"),                 # overlapping ramps
    ({"on_ramps": [ON], "closures": [{"lane": 2, "s": [1400.0, 1600.0]}]}, "task.on_ramps[0]"),  # beside a closure
    ({"on_ramps": {"s": 100.0}}, "task.on_ramps"),
])
def test_a_bad_ramp_is_refused_by_name_before_any_work(task, key):
    with pytest.raises(ConfigError, match="^" + re.escape(key)):
        HighwayLoopEnv({"task": task})


def test_a_road_without_ramps_has_no_ramp_lanes():
    env = make_env({"closures": [{"lane": 1, "s": [600.0, 900.0]}]})
    env.reset(seed=1)
    tr = env.world.traffic
    assert tr.geometry.ramp_lane == -1 and tr.geometry.centre.size == 3 and not tr.parked.any()


def _run(env: HighwayLoopEnv, seconds: float):
    """Tick the traffic alone (the ego held off the road, in no lane); yield the lanes, stations
    and offsets before each tick."""
    tr, w = env.world.traffic, env.world
    for _ in range(int(seconds / DT)):
        before = (tr.lane.copy(), tr.s.copy(), tr.d.copy())
        tr.step(DT, w.s, -50.0, 0.0, w.ego_length, w.ego_width)
        yield before


def test_cars_enter_at_the_on_ramp_merge_before_it_ends_and_leave_by_the_off_ramp():
    env = make_env(RAMPS)
    env.reset(seed=5)
    tr = env.world.traffic
    ramp, edge = tr.geometry.ramp_lane, tr.lanes - 1
    parked_lane = ramp + 1
    n, cars = tr.count, ~tr.is_block
    assert ramp == 3 and tr.parked.sum() == ON["queue"]
    entered, merged, left = 0, 0, 0
    for lane_before, s_before, _ in _run(env, 240.0):
        assert tr.count == n
        lane = tr.lane
        # a car let in stands at the start of the acceleration lane (a car that left may be let in
        # within the same tick), at the ramp's speed or less
        came_in = (lane == ramp) & (tr.s == ON["s"])
        assert np.all(tr.v[came_in] <= ON["speed_mph"] * 0.44704 + 1e-9)
        assert np.all((lane_before[came_in] == parked_lane) | (lane_before[came_in] == ramp))
        entered += int(came_in.sum())
        went_out = (lane_before == ramp) & ((lane == parked_lane) | came_in)
        assert np.all(np.abs(s_before[went_out] - OFF["s"]) < 2.0)  # only at the off-ramp
        left += int(went_out.sum())
        merge = (lane_before == ramp) & (lane == edge)
        if merge.any():  # out of the ramp lane only into the edge lane, alongside the acceleration lane
            assert np.all((tr.s[merge] >= ON["s"]) & (tr.s[merge] <= ON["s"] + ON["length"] + ON["taper"]))
        merged += int(merge.sum())
        into_ramp = (lane_before == edge) & (lane == ramp)
        if into_ramp.any():  # into it only alongside the deceleration lane
            assert np.all((tr.s[into_ramp] >= OFF["s"] - OFF["length"]) & (tr.s[into_ramp] <= OFF["s"]))
        on_ramp_lane = cars & (lane == ramp) & (tr.lane_from == ramp)
        s = tr.s[on_ramp_lane]
        along = ((s >= ON["s"]) & (s <= ON["s"] + ON["length"] + ON["taper"])) | \
                ((s >= OFF["s"] - OFF["length"]) & (s <= OFF["s"]))
        assert np.all(along)  # nobody in the ramp lane beyond the ramps
        assert np.all(tr.v[tr.parked] == 0.0)
    assert entered >= 20 and merged >= entered - 3 and left >= 10


def test_a_merge_from_the_ramp_does_not_collide_and_the_cars_keep_their_gaps():
    env = make_env(RAMPS)
    env.reset(seed=8)
    tr = env.world.traffic
    ramp = tr.geometry.ramp_lane
    for _ in _run(env, 120.0):
        on_road = ~tr.parked & ~tr.is_block & (tr.lane <= ramp)
        for k in range(ramp):  # bumper to bumper along s in each road lane, the settled cars
            in_lane = np.flatnonzero(on_road & (tr.lane == k) & (tr.lane_from == k))
            s = np.sort(tr.s[in_lane])
            if s.size > 1:
                assert np.min(np.diff(s)) > 3.0  # centres at least a short car's length apart


def test_the_same_seed_gives_the_same_ramps_and_a_copy_drives_on_alike():
    def episode(env):
        env.reset(seed=11)
        for _ in range(40):
            env.step(Behaviour.ACC)
        return env

    a, b = episode(make_env(RAMPS)), episode(make_env(RAMPS))
    assert np.array_equal(a.world.traffic.s, b.world.traffic.s)
    assert np.array_equal(a.world.traffic.cars.exit_wish, b.world.traffic.cars.exit_wish)
    twin = copy.deepcopy(a)
    for _ in range(20):
        a.step(Behaviour.ACC)
        twin.step(Behaviour.ACC)
    assert np.array_equal(a.world.traffic.s, twin.world.traffic.s)
    assert np.array_equal(a.world.traffic.lane, twin.world.traffic.lane)
    assert a.world.traffic.parked.sum() + (a.world.traffic.lane == 3).sum() > 0


def test_the_parked_cars_are_in_no_lane_of_the_road_the_ego_sees():
    env = make_env(RAMPS)
    env.reset(seed=5)
    tr, road = env.world.traffic, env.road
    parked = np.flatnonzero(tr.parked)
    assert parked.size == ON["queue"]
    for c in parked:  # an ego right beside each: the scene's lanes hold other cars, never it
        ahead, _, behind, _ = lane_neighbours(tr.s, tr.d, tr.length, tr.width, float(tr.s[c]), 4.8, road.length,
                                              road.lane_width, road.lanes, 150.0, 3)
        assert c not in set(ahead.ravel().tolist()) | set(behind.tolist())
    assert np.all(tr.d[parked] - 0.5 * tr.width[parked] > (road.lanes + 1) * road.lane_width)
