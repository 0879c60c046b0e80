"""Values of the right kind that would make an episode meaningless, refused naming their own key.

Each bound is derived from the physics (the episode, the tick grid, float32's range, what the
sensor can see, the road's lanes); each test checks the refusal through ``gymnasium.make`` and
through ``highway-loop evaluate --env-config``, and that the bound's edge is accepted and does
what it says (measured on what the env executed).
"""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers HighwayLoop-v0)
from envs.config import FLOAT32_MAX, REWARD_HEADROOM, ConfigError, env_config
from envs.env import REWARD_PARTS
from envs.sim.traffic_config import resolve_traffic_config
from envs.units import MPH
from training import cli

LOOP = 6946.0  # m, the default loop
EMPTY = {"density": 0.0}


def refusal(config: dict, reset: bool = False) -> str:
    """The message of the ConfigError that ``gymnasium.make`` (and a first reset) raises."""
    with pytest.raises(ConfigError) as err:
        env = gym.make("HighwayLoop-v0", config=config)
        if reset:
            env.reset(seed=0)
    return str(err.value)


def bound_in(message: str, key: str) -> int:
    """The integer upper bound that a refusal of ``key`` states (``... <= 145 (...)``)."""
    found = re.match(rf"^{re.escape(key)}: must be an integer >= 1 and <= (\d+) ", message)
    assert found, message
    return int(found.group(1))


# --- the executor: manoeuvre times and replans ---------------------------------------------------

def test_a_quickest_start_longer_than_the_episode_is_refused():
    message = refusal({"executor": {"longitudinal_times": [1e6]}})
    assert message.startswith("executor.longitudinal_times: the shortest") and "time_limit = 600 s" in message
    # only the quickest counts: a slow candidate next to a quick one changes nothing the ego can do
    assert env_config({"executor": {"longitudinal_times": [1.5, 1e6]}})["executor"]["longitudinal_times"][1] == 1e6
    assert refusal({"time_limit": 20.0, "executor": {"longitudinal_times": [20.5]}}).startswith(
        "executor.longitudinal_times: ")


def test_a_quickest_start_as_long_as_the_episode_gets_the_ego_up_to_speed():
    """At the bound (T = time_limit = 20 s) the ego ends the episode near the limit; five times
    slower it barely creeps (what the bound refuses)."""
    def final_speed(times: float, steps: int = 20) -> float:
        env = gym.make("HighwayLoop-v0", config={"executor": {"longitudinal_times": [times]},
                                                 "time_limit": max(times, 20.0), "traffic": EMPTY})
        env.reset(seed=0)
        for _ in range(steps):
            _, _, terminated, truncated, info = env.step(0)
            assert not terminated
        env.close()
        return info["speed"]

    cap = 50.0 * MPH
    assert final_speed(20.0) > 0.7 * cap
    assert final_speed(100.0) < 0.1 * cap


@pytest.mark.parametrize("value, message", [
    (0.51, "executor.replan_period: must be a positive multiple of dt=0.02, got 0.51"),
    (0.005, "executor.replan_period: must be a positive multiple of dt=0.02, got 0.005"),
    (1.02, "executor.replan_period: must be a finite number > 0 and <= 1 (decision_period), got 1.02"),
    (3.0, "executor.replan_period: must be a finite number > 0 and <= 1 (decision_period), got 3.0"),
])
def test_a_replan_period_off_the_ticks_or_past_the_decision_period_is_refused(value, message):
    assert refusal({"executor": {"replan_period": value}}).startswith(message)


@pytest.mark.parametrize("config, expected", [
    ({}, 0.5),
    ({"executor": {"replan_period": 0.52}}, 0.52),
    ({"executor": {"replan_period": 1.0}}, 1.0),
    ({"decision_period": 0.4, "latency_ticks": 0}, 0.4),        # unset: the default, within the period
    ({"dt": 0.03, "decision_period": 0.9, "latency_ticks": 0}, 17 * 0.03),  # unset: on the tick grid
])
def test_the_replan_period_run_is_the_one_resolved(config, expected):
    """The executor replans every replan_period exactly: a whole number of ticks, nothing rounded."""
    cfg = env_config(config)
    assert cfg["executor"]["replan_period"] == pytest.approx(expected, abs=1e-12)
    env = gym.make("HighwayLoop-v0", config=cfg)
    env.reset(seed=0)
    executor = env.unwrapped.executor
    assert executor.replan_ticks * cfg["dt"] == pytest.approx(cfg["executor"]["replan_period"], abs=1e-12)
    assert executor.replan_ticks <= round(cfg["decision_period"] / cfg["dt"])
    env.close()


# --- the reward: an episode's return stays finite in float32 ------------------------------------

def reward_cap(config: dict | None = None) -> float:
    cfg = env_config(config)
    return FLOAT32_MAX / (REWARD_HEADROOM * cfg["time_limit"] / cfg["decision_period"])


@pytest.mark.parametrize("part", REWARD_PARTS)
def test_a_reward_weight_whose_return_overflows_is_refused(part):
    cap = reward_cap()
    for value in (1e308, -1.01 * cap, 1.01 * cap):
        message = refusal({"reward": {part: value}})
        assert message.startswith(f"reward.{part}: must be a number in [-{cap:.3g}, {cap:.3g}]"), message
        assert "float32" in message
    assert env_config({"reward": {part: -cap}})["reward"][part] == -cap


def test_the_reward_cap_follows_the_episode_length():
    assert reward_cap({"time_limit": 60.0}) == pytest.approx(10 * reward_cap())
    assert env_config({"time_limit": 60.0, "reward": {"progress": 5 * reward_cap()}})
    assert refusal({"time_limit": 6000.0, "reward": {"progress": 0.2 * reward_cap()}}).startswith("reward.progress: ")


def test_rewards_at_the_cap_stay_within_the_headroom_and_finite_in_float32():
    """Every weight at the cap, a collision-free drive with overrides and lane changes: each step
    pays at most REWARD_HEADROOM weights, so the episode's float32 return stays finite."""
    cap = reward_cap({"time_limit": 30.0})
    env = gym.make("HighwayLoop-v0", config={"time_limit": 30.0, "traffic": "heavy",
                                             "reward": {part: cap for part in REWARD_PARTS}})
    env.reset(seed=1)
    total = np.float32(0.0)
    for step in range(12):
        _, reward, terminated, truncated, _ = env.step([0, 1, 0, 2][step % 4])
        assert abs(reward) <= REWARD_HEADROOM * cap
        total = np.float32(total + np.float32(reward))
        if terminated or truncated:
            break
    assert np.isfinite(total)
    env.close()


# --- the observation: no wider than what the sensor can see --------------------------------------

@pytest.mark.parametrize("key", ["kinematics_vehicles", "flow_cars"])
def test_more_observed_cars_than_the_sensor_can_see_are_refused(key):
    message = refusal({"observation": {key: 10 ** 6}})
    cap = bound_in(message, f"observation.{key}")
    assert "observation.sensor_range" in message and "got 1000000" in message
    assert env_config({"observation": {key: cap}})["observation"][key] == cap
    assert bound_in(refusal({"observation": {key: cap + 1}}), f"observation.{key}") == cap


def test_the_observed_cars_bound_follows_the_sensor_and_the_cars():
    def cap(config: dict) -> int:
        return bound_in(refusal({**config, "observation": {**config.get("observation", {}),
                                                           "kinematics_vehicles": 10 ** 6}}),
                        "observation.kinematics_vehicles")

    default = cap({})
    assert default == 1 + 3 * (int(300.0 / (4.3 + 2.0)) + 1)  # 3 lanes, ±150 m, 4.3 m cars 2.0 m apart
    assert cap({"observation": {"sensor_range": 75.0}}) < default
    assert cap({"traffic": {"preset": "medium", "drivers": {"length": [3.0, 5.0]}}}) > default
    assert cap({"road": {"lanes": 4}}) > default


def test_the_densest_traffic_leaves_the_rows_past_the_bound_empty():
    """At the bound, with as many cars as the loop can hold, the kinematics rows are never all full."""
    rows = bound_in(refusal({"observation": {"kinematics_vehicles": 10 ** 6}}), "observation.kinematics_vehicles")
    capacity = int(3 * LOOP // (5.0 + 4.0))  # the densest reset: the longest car at placement.min_gap
    env = gym.make("HighwayLoop-v0", config={"observation": {"type": "kinematics", "kinematics_vehicles": rows},
                                             "vehicles_count": capacity})
    obs, _ = env.reset(seed=0)
    assert obs.shape == (rows, 5)
    seen = int(obs[:, 0].sum())  # presence column, the ego's row included
    assert 1 < seen < rows
    env.close()


# --- the traffic: lanes and room on the road --------------------------------------------------------

def test_trucks_on_more_lanes_than_the_road_has_are_refused():
    trucks = {"preset": "medium", "drivers": {"trucks": {"lanes": 5}}}
    assert refusal({"traffic": trucks}).startswith("traffic.drivers.trucks.lanes: must be an integer in [1, 3]")
    assert env_config({"traffic": trucks, "road": {"lanes": 5}})["traffic"] == trucks
    with pytest.raises(ConfigError, match=r"^traffic\.drivers\.trucks\.lanes: must be an integer in \[1, 2\]"):
        resolve_traffic_config({"preset": "medium", "drivers": {"trucks": {"lanes": 3}}}, None, LOOP, 2)
    assert resolve_traffic_config(trucks, None, LOOP, 5)["drivers"]["trucks"]["lanes"] == 5


@pytest.mark.parametrize("config, key", [
    ({"traffic": {"preset": "medium", "placement": {"min_gap": 1000.0}}}, "traffic.placement.min_gap"),
    ({"traffic": {"preset": "medium", "drivers": {"length": [4.0, 500.0]}}}, "traffic.drivers.length"),
    ({"traffic": {"density": 500.0}}, "traffic.density"),
    ({"vehicles_count": 3000}, "vehicles_count"),
    ({"vehicles_count": 3000, "traffic": {"preset": "medium", "placement": {"min_gap": 1000.0}}}, "vehicles_count"),
])
def test_too_many_cars_for_the_road_blame_the_key_that_crowded_it(config, key):
    """The spacing's key when the cars would fit at the default spacing, else the count's."""
    message = refusal(config, reset=True)
    assert message.startswith(f"{key}: ") and "do not fit on 3 lane(s) of a 6946 m loop" in message, message


# --- through the CLI: one line naming the key, before any episode -----------------------------------

def _no_work(*args, **kwargs):
    raise AssertionError("episodes started before the config was checked")


@pytest.mark.parametrize("assignment, key", [
    ("executor.longitudinal_times=[1e6]", "executor.longitudinal_times"),  # YAML 1.1's text '1e6' read as a number
    ("reward.progress=1e308", "reward.progress"),
    ("observation.kinematics_vehicles=1000000", "observation.kinematics_vehicles"),
    ("traffic.drivers.trucks.lanes=5", "traffic.drivers.trucks.lanes"),
    ("executor.replan_period=0.51", "executor.replan_period"),
    ("executor.replan_period=3", "executor.replan_period"),
    ("traffic.placement.min_gap=1000", "traffic.placement.min_gap"),
])
def test_evaluate_names_the_key_before_any_episode(assignment, key, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(cli, "evaluate", _no_work)
    argv = ["evaluate", "--agents", "fsm", "--episodes", "1", "--env-config", assignment, "--out", str(tmp_path)]
    with pytest.raises(SystemExit) as stop:
        cli.main(argv)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"highway-loop evaluate: error: {key}: "), err
    assert "got ['" not in err, err  # numbers, not the text YAML left them as
