"""HighwayLoop-v0: the Gymnasium and SB3 API checks, determinism, masks, bad input, the trace."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401 - registers HighwayLoop-v0
from envs import Behaviour
from envs.env import HighwayLoopEnv
from envs.errors import ConfigError

SHORT = {"time_limit": 20.0}


def make(**config):
    return gym.make("HighwayLoop-v0", config={**SHORT, **config})


def test_gymnasium_check_env_passes_without_warnings():
    from gymnasium.utils.env_checker import check_env
    env = make().unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    assert [str(w.message) for w in caught] == []


def test_sb3_check_env_passes_without_warnings():
    from stable_baselines3.common.env_checker import check_env
    env = make().unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, warn=True)
    assert [str(w.message) for w in caught] == []


def test_spaces_and_registration():
    env = make()
    assert env.action_space == gym.spaces.Discrete(5)
    assert env.observation_space.dtype == np.float32
    assert env.observation_space.low.min() == -1.0 and env.observation_space.high.max() == 1.0
    assert [int(b) for b in Behaviour] == [0, 1, 2, 3, 4]
    assert Behaviour(3).name == "LANE_CHANGE_LEFT"
    kin = make(observation={"type": "kinematics"})
    obs, _ = kin.reset(seed=0)
    assert obs.shape == (10, 5) and kin.observation_space.contains(obs)


def rollout(seed: int, actions, **config):
    env = make(**config)
    obs, _ = env.reset(seed=seed)
    stream = [obs]
    rewards = []
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        stream.append(obs)
        rewards.append(r)
        if term or trunc:
            break
    return np.array(stream), np.array(rewards)


def test_same_seed_same_episode_bit_for_bit():
    actions = np.random.default_rng(3).integers(0, 5, 20)
    obs_a, rew_a = rollout(7, actions, traffic="heavy")
    obs_b, rew_b = rollout(7, actions, traffic="heavy")
    assert np.array_equal(obs_a, obs_b) and np.array_equal(rew_a, rew_b)
    obs_c, _ = rollout(8, actions, traffic="heavy")
    assert not np.array_equal(obs_a[: len(obs_c)], obs_c[: len(obs_a)])


@pytest.mark.parametrize("action", [5, -1, 1.5, "left", None, 10**9])
def test_out_of_range_action_is_a_clear_error(action):
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be an integer in 0..4"):
        env.unwrapped.step(action)


def test_numpy_integer_actions_are_accepted():
    env = make()
    env.reset(seed=0)
    env.step(np.int64(0))
    env.step(np.array(0))


@pytest.mark.parametrize("config, key", [
    ({"traffic": "hevy"}, "hevy"),
    ({"observation": {"type": "pixels"}}, "observation.type"),
    ({"rewrd": {}}, "'rewrd'"),
    ({"reward": {"colision": -1.0}}, "reward.colision"),
    ({"map": "/no/such/map.csv"}, "does not exist"),
    ({"executor": {"horizon": 0.5}}, "executor.horizon"),
])
def test_bad_config_is_a_clear_error(config, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        env = gym.make("HighwayLoop-v0", config=config)
        env.reset(seed=0)


def test_bad_render_mode():
    with pytest.raises(ValueError, match="render_mode"), pytest.warns(UserWarning, match="render_mode"):
        gym.make("HighwayLoop-v0", render_mode="ascii")


def test_action_masks_follow_the_road_and_the_manoeuvre():
    env = make(ego={"initial_lane": 0}, traffic="light")
    env.reset(seed=0)
    base = env.unwrapped
    mask = base.action_masks()
    assert mask.dtype == bool and mask.shape == (5,)
    assert mask[Behaviour.ACC]
    assert not mask[Behaviour.LANE_CHANGE_LEFT] and not mask[Behaviour.ACCEL_LANE_CHANGE_LEFT]
    assert mask[Behaviour.LANE_CHANGE_RIGHT]
    for _ in range(8):  # get up to speed
        env.step(Behaviour.ACC)
    _, _, _, _, info = env.step(Behaviour.LANE_CHANGE_RIGHT)
    assert info["behaviour_executed"] == Behaviour.LANE_CHANGE_RIGHT and info["in_manoeuvre"]
    mask = base.action_masks()
    assert mask[Behaviour.ACC] and not mask[1:].any()
    assert np.array_equal(info["action_mask"], mask)
    # a masked request mid-manoeuvre is overridden: the change is carried through
    _, _, _, _, info = env.step(Behaviour.LANE_CHANGE_LEFT)
    assert info["overridden"] and "carried through" in info["override_reason"]
    assert info["behaviour_executed"] == Behaviour.LANE_CHANGE_RIGHT
    for _ in range(4):
        _, _, _, _, info = env.step(Behaviour.ACC)
    assert info["lane"] == 1 and abs(info["d"] - 6.0) < 0.2


def test_no_lane_to_the_left_is_reported_as_an_override():
    env = make(ego={"initial_lane": 0})
    env.reset(seed=0)
    _, _, _, _, info = env.step(Behaviour.LANE_CHANGE_LEFT)
    assert info["overridden"] and info["override_reason"] == "no lane to the left"
    assert info["behaviour_executed"] == Behaviour.ACC


def test_info_keys_and_trace_format():
    env = make(record_trace=True)
    obs, info = env.reset(seed=1)
    _, _, _, _, info = env.step(0)
    for key in ("behaviour_requested", "behaviour_executed", "overridden", "override_reason", "action_mask",
                "scene", "speed", "lane", "s", "d", "distance", "lap_complete", "collision", "off_road",
                "max_accel", "max_jerk", "min_ttc", "min_tiv", "trace", "vehicle_size"):
        assert key in info, key
    trace = info["trace"]
    n = env.unwrapped.decision_ticks
    cars = env.unwrapped.world.traffic.count
    for key in ("t", "x", "y", "yaw", "s", "d", "speed"):
        assert trace[key].shape == (n,) and trace[key].dtype == np.float64
    for key in ("x", "y", "yaw", "s", "d"):
        assert trace["others"][key].shape == (n, cars) and trace["others"][key].dtype == np.float64
    assert np.allclose(np.diff(trace["t"]), 0.02)
    scene = info["scene"]
    assert set(scene) == {-1, 0, 1}
    for rel in (-1, 0, 1):
        assert set(scene[rel]) == {"exists", "leader", "follower", "flow"}


def test_render_rgb_array():
    env = gym.make("HighwayLoop-v0", config=SHORT, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.std() > 5  # something is drawn
    env.close()


def test_reward_is_progress_at_the_limit():
    env = make(traffic="light")
    env.reset(seed=0)
    rewards = [env.step(0)[1] for _ in range(15)]
    # up to speed in an open lane: close to 1 per decision period at 50 mph
    assert 0.9 < rewards[-1] <= 1.01
    assert rewards[0] < rewards[-1]


def test_info_rewards_are_the_parts_of_the_reward():
    env = make(traffic="heavy")
    env.reset(seed=2)
    for action in [0, 0, 3, 0, 4, 1, 0, 2]:
        _, reward, term, trunc, info = env.step(action)
        parts = info["rewards"]
        assert set(parts) == {"progress", "collision", "off_road", "override", "lane_change",
                              "exit_taken", "missed_exit", "closure"}  # the last three only a task earns
        assert parts["exit_taken"] == parts["missed_exit"] == parts["closure"] == 0.0
        assert reward == pytest.approx(sum(parts.values()), abs=1e-12)
        assert parts["override"] == (-0.05 if info["overridden"] else 0.0)
        if term or trunc:
            break


def test_scene_observation_entries_are_the_documented_ones():
    """Spot checks of the table in HighwayLoopEnv's docstring against info."""
    env = make(ego={"initial_lane": 0}, traffic="heavy")
    env.reset(seed=4)
    for _ in range(6):
        obs, _, _, _, info = env.step(Behaviour.ACC)
    base = env.unwrapped
    assert obs.shape == (55,)  # the scene's 45, then the task's 10
    assert obs[0] == pytest.approx(2.0 * info["speed"] / base.v_limit - 1.0, abs=1e-6)
    assert obs[1] == pytest.approx(base.world.accel / 10.0, abs=1e-6)
    assert obs[2] == -1.0 and obs[4] == -1.0 and obs[5] == 0.0  # lane 0, no lane change
    assert (obs[6], obs[19], obs[32]) == (-1.0, 1.0, 1.0)  # no lane to the left
    for block, rel in ((19, 0), (32, 1)):
        leader = info["scene"][rel]["leader"]
        if leader is None:
            assert obs[block + 1] == 1.0 and obs[block + 2] == 0.0
        else:
            assert obs[block + 1] == pytest.approx(min(leader["gap"] / 150.0, 1.0), abs=1e-6)
            assert obs[block + 2] == pytest.approx(
                np.clip((leader["speed"] - info["speed"]) / base.v_limit, -1, 1), abs=1e-6)


def test_neighbour_offsets_show_the_lane_changes_under_way():
    """``observation.neighbour_offsets`` appends each lane's leader's and follower's offset from
    its lane's centre (half lane widths) to the default 55 entries, which stay what they were.
    In heavy traffic some neighbour is caught between lanes, and every entry is the one its car
    in ``info["scene"]`` gives."""
    env, plain = make(traffic="heavy", observation={"neighbour_offsets": True}), make(traffic="heavy")
    obs, info = env.reset(seed=5)
    assert env.observation_space.shape == (61,) and plain.observation_space.shape == (55,)
    assert np.array_equal(obs[:55], plain.reset(seed=5)[0])
    width, changing = env.unwrapped.config["road"]["lane_width"], 0
    for _ in range(18):
        obs, _, _, _, info = env.step(Behaviour.ACC)
        assert np.array_equal(obs[:55], plain.step(Behaviour.ACC)[0])
        lane = info["lane"]
        for r, rel in enumerate((-1, 0, 1)):
            for k, side in enumerate(("leader", "follower")):
                car = info["scene"][rel][side]
                want = 0.0 if car is None else np.clip((car["d"] - (lane + rel + 0.5) * width) / (0.5 * width), -1, 1)
                assert obs[55 + 2 * r + k] == pytest.approx(want, abs=1e-6)
        changing += bool(np.any(np.abs(obs[55:]) > 0.1))
    assert changing >= 1
    with pytest.raises(ConfigError, match="observation.neighbour_offsets: adds to the scene observation only"):
        make(observation={"type": "kinematics", "neighbour_offsets": True})


def test_a_lane_change_begun_is_charged_once():
    env = make(traffic="light")
    env.reset(seed=0)
    for _ in range(8):  # up to speed in lane 1, nobody near
        env.step(Behaviour.ACC)
    _, _, _, _, info = env.step(Behaviour.LANE_CHANGE_LEFT)
    assert info["behaviour_executed"] == Behaviour.LANE_CHANGE_LEFT and info["in_manoeuvre"]
    assert info["rewards"]["lane_change"] == pytest.approx(-0.02)
    _, _, _, _, info = env.step(Behaviour.LANE_CHANGE_LEFT)  # carried through: not a new one
    assert info["rewards"]["lane_change"] == 0.0


def test_step_and_render_before_reset_say_to_reset():
    env = HighwayLoopEnv(render_mode="rgb_array")
    with pytest.raises(gym.error.ResetNeeded, match=r"reset\(\) before step"):
        env.step(0)
    with pytest.raises(gym.error.ResetNeeded, match=r"reset\(\) before render"):
        env.render()


def test_the_traffic_config_is_resolved_once_per_env():
    """A reset reuses the traffic config resolved at the first (it depends on the config alone),
    and it is what resolving it afresh gives."""
    from envs.sim.traffic_config import resolve_traffic_config
    env = gym.make("HighwayLoop-v0", config={"traffic": "heavy"})
    env.reset(seed=0)
    world = env.unwrapped.world
    first = world.traffic_config
    env.reset(seed=1)
    assert env.unwrapped.world is not world and env.unwrapped.world.traffic_config is first
    cfg, road = env.unwrapped.config, env.unwrapped.road
    assert first == resolve_traffic_config(cfg["traffic"], cfg["vehicles_count"], road.length, road.lanes)


def _crashed_env():
    """An env whose first step is a collision: a stopped car put on the ego, 2 m ahead."""
    env = HighwayLoopEnv(config={"traffic": "light"})
    env.reset(seed=0)
    w = env.world
    tr = w.traffic
    tr.s[0], tr.d[0], tr.v[0], tr.lane[0] = w.road.wrap(w.s + 2.0), w.d, 0.0, w.road.lane_of(w.d)
    return env


def test_step_after_the_episode_ended_says_to_reset():
    env = _crashed_env()
    before = env.get_state()
    _, reward, terminated, _, info = env.step(0)
    assert terminated and info["collision"] and reward < 0
    with pytest.raises(gym.error.ResetNeeded, match="episode is over"):
        env.step(0)                      # not a second collision penalty
    env.set_state(before)                # a snapshot from before the end steps on
    assert env.step(0)[2]
    env.reset(seed=1)
    assert not env.step(0)[2]            # a new episode steps


def test_action_masks_before_reset_say_to_reset():
    env = HighwayLoopEnv()
    with pytest.raises(gym.error.ResetNeeded, match=r"reset\(\) before action_masks"):
        env.action_masks()
    env.reset(seed=0)
    assert env.action_masks().dtype == bool and env.action_masks()[0]
