"""The highway-env bridge: the policy sees highway-env's own observation, the scene is read through the
bridge's own highway-env observer, behaviours become meta-actions."""

import numpy as np
import pytest
import yaml

import agents
from envs import Behaviour
from envs.config import ConfigError
from training.bridges.highway_env import (FASTER, IDLE, LANE_LEFT, LANE_RIGHT, SLOWER, HighwayEnvBridge,
                                         check_config, episode_row, make_highway_env, run_highway_env_episode)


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
    with pytest.raises(ConfigError, match="must be one of highway-v0, highway-fast-v0; got 'racetrack-v0'"):
        HighwayEnvBridge("racetrack-v0")


def test_the_cruise_baseline_drives_highway_env_without_a_crash():
    results = [run_highway_env_episode(agents.make("idm"), seed, "highway-fast-v0") for seed in range(3)]
    assert all(r.collisions == 0 and r.steps > 0 for r in results)
    assert np.mean([r.mean_speed_mph for r in results]) > 40.0


def test_the_policy_sees_highway_env_default_observation_and_the_same_traffic():
    env, raw = HighwayEnvBridge("highway-fast-v0"), make_highway_env("highway-fast-v0")
    assert env.observation_space == raw.observation_space            # Kinematics, 5 rows of 5 features
    obs, info = env.reset(seed=5)
    raw_obs, _ = raw.reset(seed=5)
    np.testing.assert_array_equal(obs, raw_obs)                     # same seed, same traffic, same view
    assert obs.shape == (5, 5) and np.all(np.abs(obs) <= 1.0)        # normalised, as highway-env's scripts train
    rows = info["kinematics"]                                        # the bridge's own observer: metres, m/s
    ego = env.unwrapped.vehicle
    assert rows.shape == (15, 5)
    assert rows[0, 1] == pytest.approx(ego.position[0], abs=1e-3) and rows[0, 3] == pytest.approx(ego.speed, abs=1e-3)
    for behaviour in (Behaviour.ACC, Behaviour.LANE_CHANGE_LEFT, Behaviour.ACC):  # observing draws no random numbers
        obs, reward, *_, info = env.step(behaviour)
        raw_obs, raw_reward, *_ = raw.step(info["meta_action"])
        np.testing.assert_array_equal(obs, raw_obs)
        assert reward == raw_reward
    env.close()
    raw.close()


def test_episode_rows_hold_only_what_highway_env_measures():
    result = run_highway_env_episode(agents.make("idm"), 4, "highway-fast-v0", {"duration": 5})
    row = episode_row(result)
    assert row["steps"] == 5 and row["time"] == pytest.approx(5.0) and row["seed"] == 4
    assert {"reward", "mean_speed_mph", "collisions", "lane_changes", "lane_changes_per_km"} <= set(row)
    assert not {"rms_jerk", "max_jerk", "lap_time", "incidents", "limit_violations", "min_ttc"} & set(row)
    assert row["reward"] == pytest.approx(result.reward)


def test_highway_env_config_is_checked():
    assert check_config("highway-fast-v0", {"duration": 12})["duration"] == 12
    with pytest.raises(ConfigError, match="unknown key 'traffic'"):
        check_config("highway-fast-v0", {"traffic": "heavy"})
    with pytest.raises(ConfigError, match="highway-fast-v0 config: duration: must be a finite number, got 'long'"):
        check_config("highway-fast-v0", {"duration": "long"})


@pytest.mark.parametrize("key, value, wants", [
    ("duration", float("nan"), "a finite number"),
    ("duration", None, "a finite number"),                   # null only where highway-env's default is null
    ("lanes_count", True, "a finite number"),
    ("normalize_reward", 1, "true or false"),
    ("other_vehicles_type", 3, "a string"),
    ("observation", "Kinematics", "a mapping"),
    ("reward_speed_range", "fast", "list of finite numbers"),
    ("reward_speed_range", ["a", "b"], "list of finite numbers"),  # before: passed on to highway-env
])
def test_a_highway_env_value_of_the_wrong_kind_is_named(key, value, wants):
    with pytest.raises(ConfigError, match=f"highway-fast-v0 config: {key}: must be .*{wants}"):
        check_config("highway-fast-v0", {key: value})


def test_highway_env_values_are_taken_as_plain_numbers():
    """Ints and floats stand for each other (a float duration, an int density) and numpy scalars
    come back as Python numbers, so the resolved config is YAML-dumpable."""
    config = check_config("highway-fast-v0", {"duration": 12.5, "vehicles_density": np.float64(1.5),
                                              "lanes_count": np.int64(2), "initial_lane_id": 1})
    assert config["duration"] == 12.5 and config["lanes_count"] == 2 and config["initial_lane_id"] == 1
    assert type(config["vehicles_density"]) is float and type(config["lanes_count"]) is int
    assert yaml.safe_load(yaml.safe_dump(config)) == config


# --- the adapter: what the harness asks of highway-env ----------------------------------------------

def test_one_adapter_per_env_id():
    from training.bridges import ENV_IDS, adapter_for

    assert ENV_IDS[0] == "HighwayLoop-v0" and set(ENV_IDS) == {"HighwayLoop-v0", "highway-v0", "highway-fast-v0"}
    assert all(adapter_for(env_id).env_id == env_id for env_id in ENV_IDS)
    loop, fast, slow = (adapter_for(e) for e in ("HighwayLoop-v0", "highway-fast-v0", "highway-v0"))
    assert fast.family == slow.family != loop.family          # highway-env configs serve both of its ids
    assert loop.algorithms == ("ppo", "maskable_ppo", "dqn", "a2c") and fast.algorithms == ("ppo",)
    with pytest.raises(ConfigError, match="action masks"):
        fast.check_algorithm("maskable_ppo", "--algo maskable_ppo")
    with pytest.raises(ConfigError, match="--env must be one of HighwayLoop-v0, highway-v0, highway-fast-v0"):
        adapter_for("racetrack-v0")


def test_the_adapter_rows_are_the_bridge_episode_and_refuse_loop_options():
    from training.bridges import adapter_for

    adapter = adapter_for("highway-fast-v0")
    config = adapter.benchmark_config({}, env_sets=["duration=4"])
    assert config["duration"] == 4 and config == check_config("highway-fast-v0", {"duration": 4})
    row, trace = adapter.run_episode(agents.make("idm"), 2, config, native_actions=False, want_trace=True)
    assert trace is None                                             # highway-env records no trace
    assert row == episode_row(run_highway_env_episode(agents.make("idm"), 2, "highway-fast-v0", config))
    assert list(row) == ["seed", "distance", "time", "mean_speed_mph", "max_speed_mph", "lane_changes", "collisions",
                         "steps", "terminated", "truncated", "env", "reward", "lane_changes_per_km"]
    for option, given in (("--traffic", {"traffic": "heavy"}), ("--laps", {"laps": 2}),
                          ("--no-safety-filter", {"safety_filter": False})):
        with pytest.raises(ConfigError, match=f"{option} is an option of HighwayLoop-v0"):
            adapter.benchmark_config({}, **given)
