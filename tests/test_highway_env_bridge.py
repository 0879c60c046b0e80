"""The highway-env bridge: the scene read from highway-env's observation, behaviours as meta-actions."""

import numpy as np
import pytest

import agents
from envs import Behaviour
from training.highway_env_bridge import (FASTER, IDLE, LANE_LEFT, LANE_RIGHT, SLOWER, HighwayEnvBridge,
                                         run_highway_env_episode)


def test_scene_matches_highway_env_own_neighbours():
    env = HighwayEnvBridge("highway-fast-v0")
    obs, info = env.reset(seed=3)
    base = env.unwrapped
    for _ in range(3):
        obs, _, _, _, info = env.step(Behaviour.ACC)
        front, rear = base.road.neighbour_vehicles(base.vehicle, base.vehicle.lane_index)
        leader = info["scene"][0]["leader"]
        if front is None:
            assert leader is None
        else:
            gap = front.position[0] - base.vehicle.position[0] - base.vehicle.LENGTH
            assert leader["gap"] == pytest.approx(gap, abs=1e-3)
            assert leader["speed"] == pytest.approx(front.velocity[0], abs=1e-3)  # along the road
        assert info["lane"] == base.vehicle.lane_index[2]
        assert info["scene"][-1]["exists"] == (info["lane"] > 0)


def test_behaviours_become_meta_actions():
    env = HighwayEnvBridge("highway-fast-v0")
    env.reset(seed=0)
    assert env.meta_action(Behaviour.LANE_CHANGE_LEFT) == LANE_LEFT
    assert env.meta_action(Behaviour.ACCEL_LANE_CHANGE_LEFT) == LANE_LEFT
    assert env.meta_action(Behaviour.LANE_CHANGE_RIGHT) == LANE_RIGHT
    assert env.meta_action(Behaviour.ACCEL_LANE_CHANGE_RIGHT) == LANE_RIGHT
    assert env.meta_action(Behaviour.ACC) in (IDLE, FASTER, SLOWER)
    with pytest.raises(ValueError, match="action must be an integer"):
        env.step(7)


def test_unknown_env_id():
    with pytest.raises(ValueError, match="--env must be one of"):
        HighwayEnvBridge("racetrack-v0")


def test_the_cruise_baseline_drives_highway_env_without_a_crash():
    results = [run_highway_env_episode(agents.make("idm"), seed, "highway-fast-v0") for seed in range(3)]
    assert all(r.collisions == 0 and r.steps > 0 for r in results)
    assert np.mean([r.mean_speed_mph for r in results]) > 40.0
