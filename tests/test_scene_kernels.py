"""The compiled readings of the scene (the observation vector, the lane's TTC/TIV) against the
plain-Python definitions they replace, bit for bit, on driven episodes; and the scene and its
``info`` entry built only when read."""

from __future__ import annotations

import copy
import math
import pickle

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers HighwayLoop-v0)
from envs.sim.primitives import tiv, ttc
from envs.sim.scene import Scene, build_scene, lane_conflicts, lane_pair, lane_table
from envs.vector import PerEnvDict


def capped(x: float | None, cap: float) -> float:
    return cap if x is None or not math.isfinite(x) else min(x, cap)


def observation_by_hand(env, scene: Scene, accel: float, shift: int) -> np.ndarray:
    """The scene observation read neighbour by neighbour from the Scene's objects (its definition)."""
    o = env.unwrapped._scene_obs
    v = scene.ego_speed

    def car(n, ahead: bool) -> list[float]:
        if n is None:
            return [1.0 if ahead else -1.0, 0.0, 1.0, 1.0]
        return [n.gap / o.range, (n.speed - v) / o.v_limit, 2.0 * capped(n.ttc, o.max_ttc) / o.max_ttc - 1.0,
                2.0 * capped(n.tiv, o.max_tiv) / o.max_tiv - 1.0]

    out = [2.0 * v / o.v_limit - 1.0, accel / o.max_accel, 2.0 * scene.lane / max(o.lanes - 1, 1) - 1.0,
           (scene.ego_d - (scene.lane + 0.5) * o.lane_width) / (0.5 * o.lane_width), 1.0 if shift else -1.0,
           float(shift)]
    for rel in (-1, 0, 1):
        out.append(1.0 if scene.lane_exists[rel] else -1.0)
        out += car(scene.leader[rel], True) + car(scene.follower[rel], False)
        flow = scene.flow[rel]
        for j in range(1, o.flow_cars):
            out += [flow[j].gap / o.range, (flow[j].speed - v) / o.v_limit] if j < len(flow) else [1.0, 0.0]
    out += [-1.0, 1.0, 0.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0]  # the task's entries: no task (envs.task)
    return np.clip(np.array(out), -1.0, 1.0).astype(np.float32)


def conflicts_by_hand(world, reach: float) -> tuple[float | None, float | None]:
    """The least TTC / TIV to the ego's leader and follower, read in Python from the lane pair."""
    tr, road = world.traffic, world.road
    lead, lead_gap, follow, follow_gap = lane_pair(tr.s, tr.d, tr.length, tr.width, world.s, world.ego_length,
                                                   road.length, road.lane_width, int(road.lane_of(world.d)), reach)
    ttcs, tivs = [], []
    if lead >= 0:
        ttcs.append(ttc(lead_gap, world.speed, float(tr.v[lead])))
        tivs.append(tiv(lead_gap, world.speed))
    if follow >= 0:
        ttcs.append(ttc(follow_gap, float(tr.v[follow]), world.speed))
        tivs.append(tiv(follow_gap, float(tr.v[follow])))
    least = [min((t for t in times if t is not None), default=None) for times in (ttcs, tivs)]
    return least[0], least[1]


def driven(traffic: str, seed: int, steps: int):
    """(env, obs) after each of ``steps`` random behaviours (lane changes included)."""
    env = gym.make("HighwayLoop-v0", config={"traffic": traffic})
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    yield env, obs
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(int(rng.integers(5)))
        yield env, obs
        if terminated or truncated:
            break


@pytest.mark.parametrize("traffic, seed", [("light", 3), ("medium", 0), ("heavy", 1)])
def test_the_observation_is_the_scenes_neighbours_read_one_by_one(traffic, seed):
    seen_cars = 0
    for env, obs in driven(traffic, seed, 60):
        u = env.unwrapped
        scene = u._scene()
        m = u.executor.manoeuvre
        expected = observation_by_hand(env, scene, u.world.accel, m.shift if m is not None else 0)
        assert obs.dtype == np.float32 and np.array_equal(obs, expected)
        seen_cars += sum(len(cars) for cars in scene.flow.values())
    assert seen_cars > 10  # the episodes had traffic to read


def test_a_scene_given_by_its_neighbours_observes_as_the_sensed_one():
    """A Scene built from Neighbour objects (as the highway-env bridge builds one) gives the
    observation of the sensed scene it copies."""
    for env, obs in driven("heavy", 2, 20):
        u = env.unwrapped
        sensed = u._scene()
        given = Scene(sensed.ego_s, sensed.ego_d, sensed.ego_speed, sensed.ego_length, sensed.lane, sensed.lanes,
                      dict(sensed.leader), dict(sensed.follower), dict(sensed.flow), dict(sensed.lane_exists))
        assert given == sensed
        m = u.executor.manoeuvre
        assert np.array_equal(u._scene_obs(given, u.world.accel, m.shift if m is not None else 0), obs)


@pytest.mark.parametrize("traffic, seed", [("medium", 6), ("heavy", 7)])
def test_the_sensed_table_is_the_lane_table_at_the_roads_lane_and_curvature(traffic, seed):
    """build_scene's one compiled call gives the table of its parts called from Python, and a
    scene's single leader read is the one of its whole neighbours."""
    leaders = 0
    for env, _ in driven(traffic, seed, 60):
        w, road = env.unwrapped.world, env.unwrapped.road
        for ego_d in (w.d, 0.3, 3.999, 4.0, 6.0, 11.7):  # lane lines and the road's edges included
            tr = w.traffic
            lane = int(road.lane_of(ego_d))
            table = lane_table(tr.s, tr.d, tr.length, tr.width, tr.v, w.s, w.ego_length, road.length, road.lane_width,
                               road.lanes, 150.0, 3, lane, float(road.curvature(w.s)))
            scene = build_scene(tr, road, w.s, ego_d, w.speed, w.ego_length, 150.0, 3)
            assert scene.lane == lane and np.array_equal(scene.table, table)
            fresh = build_scene(tr, road, w.s, ego_d, w.speed, w.ego_length, 150.0, 3)
            for rel in (-2, -1, 0, 1, 2):
                assert fresh.leader_in(rel) == scene.leader.get(rel)
                leaders += scene.leader.get(rel) is not None
    assert leaders > 50


@pytest.mark.parametrize("traffic, seed", [("medium", 4), ("heavy", 5)])
def test_the_lane_conflicts_are_the_pair_read_in_python(traffic, seed):
    reach, measured = 60.0, 0
    for env, _ in driven(traffic, seed, 60):
        w = env.unwrapped.world
        got = lane_conflicts(w.traffic, w.road, w.s, w.d, w.speed, w.ego_length, reach)
        assert got == conflicts_by_hand(w, reach)
        measured += got[1] is not None
    assert measured > 5  # steps with a car to measure against


def test_the_info_scene_is_built_when_read_and_copies_whole():
    env = gym.make("HighwayLoop-v0", config={"traffic": "medium"})
    env.reset(seed=7)
    _, _, _, _, info = env.step(0)
    scene = env.unwrapped._scene()
    entry = info["scene"]
    # a pickle or copy taken before anyone read it holds the scene of that step
    env.step(1)
    for twin in (pickle.loads(pickle.dumps(entry)), copy.deepcopy(entry)):
        assert type(twin) is PerEnvDict and twin == scene.as_dict()
    assert entry == scene.as_dict() and entry[0]["leader"] == scene.as_dict()[0]["leader"]
    assert set(entry) == {-1, 0, 1} and isinstance(entry[0]["flow"], list)
