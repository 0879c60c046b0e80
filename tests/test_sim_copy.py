"""A copy of the simulator is the simulator: deepcopy and pickle continue bit for bit.

Search-based drivers, tree-search planners, Ray workers and ``SubprocVecEnv`` users copy or
pickle the state and step the copy. Every array of the traffic and the world is stored once (the
public arrays are views made on each read), so the copy's kernels move the numbers its readers
read. Each test steps the original and its copies side by side with the same inputs and compares
every array after every chunk.
"""

from __future__ import annotations

import copy
import pickle

import numba
import numpy as np
import pytest

from envs.config import env_config
from envs.sim.traffic import Traffic, tick_specialised
from envs.sim.traffic_config import resolve_traffic_config
from envs.sim.world import World

DT = 0.02
TRAFFIC_ARRAYS = ("s", "d", "v", "a", "lane", "lane_from", "changing", "began_change", "length", "width",
                  "desired_speed", "time_headway", "min_gap", "max_accel", "comfort_decel", "politeness",
                  "assertive", "lane_change_time", "lane_change_duration", "cooldown_left", "next_decision",
                  "lane_centres")


def pickled(obj):
    return pickle.loads(pickle.dumps(obj))


def assert_same_traffic(a: Traffic, b: Traffic) -> None:
    for name in TRAFFIC_ARRAYS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    for group in ("cars", "drivers", "geometry", "model", "scratch"):
        for field, x, y in zip(getattr(a, group)._fields, getattr(a, group), getattr(b, group), strict=True):
            assert np.array_equal(x, y), f"{group}.{field}"
    assert np.array_equal(a.d_dot(), b.d_dot()) and np.array_equal(a.heading_offset(), b.heading_offset())
    assert a.lane_change_count == b.lane_change_count


def ego_motion(k: int) -> tuple[float, float, float]:
    """An ego that speeds up and slows down and weaves across lane 1 (s, d, v at tick k)."""
    v = 15.0 + 5.0 * np.sin(0.01 * k)
    return 124.8 + 17.0 * DT * k, 6.0 + 2.5 * np.sin(0.004 * k), v


@pytest.mark.parametrize("make_copy", [copy.deepcopy, pickled], ids=["deepcopy", "pickle"])
def test_a_copied_traffic_drives_on_like_the_original(road, make_copy):
    cfg = resolve_traffic_config("heavy", None, road.length, road.lanes)
    original = Traffic(road, cfg, np.random.default_rng(7), 124.8, 1)
    for k in range(200):
        original.step(DT, *ego_motion(k)[:2], ego_motion(k)[2], 4.8, 1.9)
    twin = make_copy(original)
    assert_same_traffic(original, twin)
    # the copy's public arrays read its own state, not the original's
    assert np.shares_memory(twin.s, twin.cars.s) and not np.shares_memory(twin.s, original.cars.s)
    changes_at_copy = original.lane_change_count
    for k in range(200, 1200):
        s, d, v = ego_motion(k)
        original.step(DT, s, d, v, 4.8, 1.9)
        twin.step(DT, s, d, v, 4.8, 1.9)
        if k % 100 == 0:
            assert_same_traffic(original, twin)
    assert_same_traffic(original, twin)
    assert original.lane_change_count > changes_at_copy + 10  # the cars did change lanes meanwhile


def test_a_copied_traffic_is_independent(road):
    cfg = resolve_traffic_config("medium", None, road.length, road.lanes)
    original = Traffic(road, cfg, np.random.default_rng(3), 124.8, 1)
    before = copy.deepcopy(original)
    twin = copy.deepcopy(original)
    for _ in range(50):
        twin.step(DT, 130.0, 6.0, 15.0, 4.8, 1.9)
    assert_same_traffic(original, before)  # stepping the copy left the original alone
    assert not np.array_equal(twin.s, original.s)


def test_copies_keep_the_types_the_kernels_were_compiled_for(road):
    cfg = resolve_traffic_config("light", None, road.length, road.lanes)
    original = Traffic(road, cfg, np.random.default_rng(0), 124.8, 1)
    original.step(DT, 130.0, 6.0, 15.0, 4.8, 1.9)  # resolves the specialisation if nothing has yet
    for twin in (copy.deepcopy(original), pickled(original)):
        assert tick_specialised.matches(DT, 130.0, 6.0, 6.0, 15.0, 4.8, 1.9, twin.cars, twin.drivers, twin.geometry,
                                        twin.model, twin.scratch)
    world = World(road, env_config({"traffic": "light"}), np.random.default_rng(0))
    twin = pickled(world)
    for a, b in ((world.rules, twin.rules), (world.road.pieces, twin.road.pieces)):
        assert numba.typeof(a) == numba.typeof(b)


def weaving_path(world: World, ticks: int, start: int) -> tuple[np.ndarray, np.ndarray]:
    """Points from the end of the committed path on: 16 m/s, drifting over to lane 2 and back."""
    k = np.arange(start, start + ticks)
    s = world.road.wrap(124.8 + 16.0 * DT * (k + 1))
    d = 6.0 + 2.0 * (1.0 - np.cos(2.0 * np.pi * k / 900.0))
    return s, d


def world_state(world: World) -> list[np.ndarray]:
    ego = [world.x, world.y, world.yaw, world.s, world.d, world.speed, world.time, world.progress, world.distance,
           world.straddle_time, world.accel, world.jerk, world.max_accel_seen, world.max_jerk_seen]
    return [np.array(ego), np.array([world.ticks, world.remaining]), world.pending(), world.executed_xy(128)]


@pytest.mark.parametrize("make_copy", [copy.deepcopy, pickled], ids=["deepcopy", "pickle"])
def test_a_copied_world_with_a_committed_path_runs_on_like_the_original(road, make_copy):
    world = World(road, env_config({"traffic": "heavy", "record_trace": True}), np.random.default_rng(11))
    world.commit(*weaving_path(world, 300, 0))
    world.advance(120)
    world.take_trace()
    twin = make_copy(world)
    for a, b in zip(world_state(world), world_state(twin), strict=True):
        assert np.array_equal(a, b)
    committed = 300
    for _ in range(12):
        for w in (world, twin):  # the same plan for both: 100 more points
            w.commit(*weaving_path(w, 100, committed))
        committed += 100
        events = [w.advance(100, watch_lane=1, watch_range=60.0) for w in (world, twin)]
        assert events[0] == events[1]
        traces = [w.take_trace() for w in (world, twin)]
        for key in ("t", "x", "y", "yaw", "s", "d", "speed"):
            assert np.array_equal(traces[0][key], traces[1][key]), key
        for key in ("x", "y", "yaw", "s", "d"):
            assert np.array_equal(traces[0]["others"][key], traces[1]["others"][key]), key
        for a, b in zip(world_state(world), world_state(twin), strict=True):
            assert np.array_equal(a, b)
        assert_same_traffic(world.traffic, twin.traffic)
    assert world.ticks > 1000 and world.traffic.lane_change_count > 0
