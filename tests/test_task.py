"""Tasks on the loop (envs/task.py): a route's exits and lane closures, in the config, the book of
exits passed, the traffic's blocks and merging, the env's episode end, reward and observation."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from envs.config import ConfigError
from envs.env import HighwayLoopEnv
from envs.planning.behaviour import Behaviour
from envs.task import TASK_FEATURES, RouteBook, TaskSpec, task_features, task_settings

L = 1000.0  # the loop of the unit tests' specs


def spec(**task) -> TaskSpec:
    return TaskSpec(task_settings(task, 3), L, 3, 4.0)


def make_env(task: dict, **config) -> HighwayLoopEnv:
    return HighwayLoopEnv({"traffic": "light", "task": task, **config})


# --- the config ---------------------------------------------------------------------------------

@pytest.mark.parametrize("task, key", [
    ({"exits": [{"s": 7000.0}]}, "task.exits[0].s"),                       # beyond the loop
    ({"exits": [{"s": 100.0, "zone": 8000.0}]}, "task.exits[0].zone"),     # a zone longer than the loop
    ({"exits": [{"s": 100.0, "sid": "right"}]}, "task.exits[0].sid"),      # an unknown key
    ({"exits": [{"s": 100.0, "side": "up"}]}, "task.exits[0].side"),
    ({"exits": [{"zone": 100.0}]}, "task.exits[0].s"),                     # missing
    ({"exits": [{"s": -5.0}]}, "task.exits[0].s"),
    ({"closures": [{"lane": 3, "s": [100.0, 300.0]}]}, "task.closures[0].lane"),
    ({"closures": [{"lane": 1, "s": [300.0, 100.0]}]}, "task.closures[0].s"),
    ({"closures": [{"lane": 1, "s": [100.0, 200.0], "taper": 150.0}]}, "task.closures[0].taper"),
    ({"closures": [{"lane": 1, "s": [100.0, 7500.0]}]}, "task.closures[0].s"),  # longer than the loop
    ({"closures": [{"lane": 1, "s": [100.0, 300.0], "announce": -1.0}]}, "task.closures[0].announce"),
    ({"max_misses": 0, "exits": [{"s": 100.0}]}, "task.max_misses"),
    ({"start": {"distance": [300.0, 800.0]}}, "task.start"),               # a start needs an exit
    ({"exits": [{"s": 900.0}], "start": {"distance": [800.0, 300.0]}}, "task.start.distance"),
    ({"exits": [{"s": 900.0}], "start": {"distance": [300.0, 800.0], "lanes": [5]}}, "task.start.lanes"),
    ({"exits": "right"}, "task.exits"),
    ({"ramp": []}, "task.ramp"),
])
def test_a_bad_task_is_refused_by_name_before_any_work(task, key):
    with pytest.raises(ConfigError, match="^" + re.escape(key)):
        HighwayLoopEnv({"task": task})


@pytest.mark.parametrize("closures", [
    [{"lane": k, "s": [1000.0, 1200.0]} for k in range(3)],                       # every lane at once
    [{"lane": 0, "s": [1000.0, 1300.0]}, {"lane": 1, "s": [1250.0, 1600.0]},      # staggered, but all
     {"lane": 2, "s": [1280.0, 1400.0]}],                                          # three meet at 1280-1300
])
def test_closures_that_leave_no_lane_open_are_refused(closures):
    with pytest.raises(ConfigError, match=r"^task.closures: every lane is closed at s = 1\d\d\d m"):
        HighwayLoopEnv({"task": {"closures": closures}})


def test_a_route_needs_two_lanes_and_an_exit_zone_clear_of_closures():
    with pytest.raises(ConfigError, match="^task.exits: a route needs a road of 2 lanes"):
        task_settings({"exits": [{"s": 100.0}]}, 1)
    with pytest.raises(ConfigError, match=r"^task.exits\[0\]: its zone .* lies on a closure of its lane 2"):
        HighwayLoopEnv({"task": {"exits": [{"s": 2000.0}], "closures": [{"lane": 2, "s": [1700.0, 1900.0]}]}})


def test_an_ego_start_on_a_closure_is_refused():
    with pytest.raises(ConfigError, match="^ego.initial_s: the ego starts on"):
        HighwayLoopEnv({"task": {"closures": [{"lane": 1, "s": [100.0, 300.0]}]}})  # the ego starts at 124.8 in lane 1
    with pytest.raises(ConfigError, match="^task.start: a start"):
        HighwayLoopEnv({"task": {"exits": [{"s": 2000.0}], "start": {"distance": [300.0, 800.0], "lanes": [1]},
                                 "closures": [{"lane": 1, "s": [1400.0, 1500.0]}]}})


# --- the book of the route -------------------------------------------------------------------------

def test_an_exit_is_taken_from_its_lane_kept_over_the_zone():
    book = RouteBook(spec(exits=[{"s": 500.0, "zone": 100.0}]), start_s=0.0)
    assert book.update(380.0, 1, 30.0) == (False, 0)  # before the zone, any lane
    assert book.update(410.0, 2, 31.0) == (False, 0)
    assert book.update(490.0, 2, 33.0) == (False, 0)
    assert book.update(505.0, 2, 34.0) == (True, 0)
    assert book.taken == 0 and book.time_to_goal == 34.0 and book.misses == 0


def test_an_exit_passed_outside_its_lane_is_missed_and_comes_again_a_lap_later():
    book = RouteBook(spec(exits=[{"s": 500.0, "zone": 100.0}], max_misses=2), start_s=0.0)
    book.update(450.0, 2, 30.0)
    book.update(470.0, 1, 31.0)  # left the exit lane inside the zone
    assert book.update(505.0, 2, 32.0) == (False, 1)  # back in it at the point: still a miss
    assert book.misses == 1 and not book.failed and book.next_pass[0] == 500.0 + L
    assert book.next_exit(505.0)[1] == pytest.approx(L - 5.0)
    assert book.update(1420.0, 2, 80.0) == (False, 0)
    assert book.update(1501.0, 2, 82.0) == (True, 0)  # taken on its second pass


def test_the_misses_end_the_route():
    book = RouteBook(spec(exits=[{"s": 500.0, "zone": 100.0}], max_misses=1), start_s=0.0)
    assert book.update(505.0, 0, 30.0) == (False, 1)
    assert book.failed and book.taken is None


def test_the_route_meets_its_exits_in_the_order_of_the_road():
    book = RouteBook(spec(exits=[{"s": 200.0}, {"s": 800.0, "side": "left"}]), start_s=500.0)
    exit_, distance = book.next_exit(0.0)
    assert exit_.lane == 0 and distance == pytest.approx(300.0)  # the left exit at 800 comes first
    assert book.first_pass == pytest.approx(300.0)


# --- the blocks ----------------------------------------------------------------------------------------

def test_the_blocks_cover_the_closure_and_widen_over_the_taper():
    task = spec(closures=[{"lane": 1, "s": [900.0, 1150.0], "taper": 50.0}])  # across the loop's seam
    s, lane, length, width = task.blocks(4.0)
    assert set(lane) == {1} and np.all((s >= 0.0) & (s < L))
    centres = np.sort(np.mod(s - 900.0, L))
    assert centres[0] - 0.5 * length[0] <= 0.0 and centres[-1] + 0.5 * length[-1] >= 250.0  # no gap at the ends
    assert np.all(np.diff(centres) < length[:-1])  # neighbours overlap
    assert np.all(np.diff(width[:5]) >= 0.0) and width.max() == pytest.approx(4.0 - 2 * 0.4)
    assert width[0] < 0.5 * width.max()


# --- the env: traffic, episode end, reward, observation ---------------------------------------------

CLOSURE = {"closures": [{"lane": 1, "s": [600.0, 900.0], "taper": 40.0, "announce": 600.0}]}


def _drive(env: HighwayLoopEnv, behaviour: Behaviour, steps: int, seed: int = 0) -> tuple[list, dict]:
    obs, info = env.reset(seed=seed)
    seen = [(obs, info)]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(behaviour)
        seen.append((obs, info, reward))
        if terminated or truncated:
            break
    return seen, info


def test_the_traffic_stops_before_a_closure_and_merges_out_of_it():
    env = make_env(CLOSURE, traffic="medium")
    env.reset(seed=3)
    tr = env.world.traffic
    blocks = tr.is_block
    assert blocks.sum() == 25 and np.all(tr.lane[blocks] == 1)
    start_s, start_v = tr.s[blocks].copy(), tr.v[blocks].copy()

    def in_closure(s):
        return (s > 600.0) & (s < 900.0)

    assert not np.any(in_closure(tr.s[~blocks]) & (tr.lane[~blocks] == 1))  # nobody placed on it
    past, merged = set(), 0
    w = env.world
    for _ in range(6000):  # two minutes, the ego standing where it started (behind the zone)
        before = tr.lane_from[~blocks].copy()
        tr.step(0.02, w.s, w.d, 0.0, w.ego_length, w.ego_width)
        cars = np.flatnonzero(~blocks)
        settled = tr.lane[cars] == tr.lane_from[cars]
        assert not np.any(in_closure(tr.s[cars]) & settled & (tr.lane[cars] == 1))
        merged += int(np.sum((before == 1) & (tr.lane[cars] != 1)))
        past |= set(cars[(tr.s[cars] > 900.0) & (tr.s[cars] < 950.0)].tolist())
    assert np.array_equal(tr.s[blocks], start_s) and np.array_equal(tr.v[blocks], start_v)
    assert merged > 0 and len(past) > 0


def test_the_filter_stops_the_ego_before_a_closure_and_without_it_the_ego_drives_in():
    seen, info = _drive(make_env(CLOSURE, traffic="light"), Behaviour.ACC, 80)
    assert info["termination_reason"] is None and not any(i[1]["closure_incursion"] for i in seen[1:])
    assert info["s"] < 600.0 and info["speed"] < 0.5  # waits behind the taper
    assert info["task"]["closures"][0]["relative_lane"] == 0

    seen, info = _drive(make_env(CLOSURE, traffic="light", safety_filter=False), Behaviour.ACC, 80)
    assert info["termination_reason"] == "closure incursion"
    assert info["closure_incursion"] and not info["collision"] and info["task_success"] is False
    assert info["rewards"]["closure"] == pytest.approx(-10.0) and info["rewards"]["collision"] == 0.0
    assert seen[-1][2] == pytest.approx(sum(info["rewards"].values()))


ROUTE = {"exits": [{"s": 1000.0, "zone": 150.0}], "start": {"distance": [400.0, 500.0], "lanes": [2]},
         "max_misses": 1}


def test_an_exit_taken_ends_the_episode_as_a_success():
    seen, info = _drive(make_env(ROUTE), Behaviour.ACC, 60, seed=1)
    assert info["termination_reason"] == "exit taken" and info["exit_taken"] and info["task_success"] is True
    assert info["time_to_goal"] == pytest.approx(info["time"]) and info["missed_exits"] == 0
    assert info["rewards"]["exit_taken"] == pytest.approx(10.0)
    assert all(i[1]["task_success"] is None for i in seen[:-1])
    distances = [i[1]["task"]["exit"]["distance"] for i in seen[:-1]]
    assert np.all(np.diff(distances) < 0.0) and 400.0 <= distances[0] <= 500.0


def test_an_exit_missed_ends_the_route_after_its_misses():
    task = {**ROUTE, "start": {"distance": [400.0, 500.0], "lanes": [0]}}
    _, info = _drive(make_env(task), Behaviour.ACC, 60, seed=1)
    assert info["termination_reason"] == "missed exits" and info["missed_exits"] == 1
    assert info["task_success"] is False and info["rewards"]["missed_exit"] == pytest.approx(-5.0)
    assert info["lane"] == 0


def test_a_route_ignores_the_laps():
    env = make_env({**ROUTE, "max_misses": 3}, laps=1, time_limit=2000.0)
    assert env.goal_distance == np.inf


def test_the_observation_carries_the_task_in_its_last_entries():
    plain = HighwayLoopEnv({"traffic": "light"})
    obs, _ = plain.reset(seed=0)
    assert obs.shape == (45 + TASK_FEATURES,) and plain.observation_space.shape == obs.shape
    np.testing.assert_array_equal(obs[45:], task_features(None, 3, 3000.0, 1000.0).astype(np.float32))
    seen, _ = _drive(make_env(ROUTE), Behaviour.ACC, 5, seed=1)
    obs, info = seen[-1][0], seen[-1][1]
    task = obs[45:]
    assert task[0] == 1.0 and task[2] == 0.0  # a route, in the exit lane already
    assert task[1] == pytest.approx(2 * info["task"]["exit"]["distance"] / 3000.0 - 1, abs=1e-6)
    assert info["scene"]["task"] == info["task"]
    short = HighwayLoopEnv({"traffic": "light", "observation": {"task_features": False}})
    assert short.reset(seed=0)[0].shape == (45,)


def test_a_closure_ahead_reads_in_the_own_lane_entries():
    env = make_env(CLOSURE)
    obs, info = env.reset(seed=0)
    distance = 600.0 - info["s"]
    assert info["task"]["closures"] == [{"lane": 1, "relative_lane": 0, "distance": pytest.approx(distance),
                                         "end": pytest.approx(distance + 300.0)}]
    assert obs[45 + 6] == pytest.approx(2 * distance / 1000.0 - 1, abs=1e-6)
    assert obs[45 + 4] == 1.0 and obs[45 + 8] == 1.0  # nothing closed left or right


def test_a_model_trained_before_the_task_features_still_drives():
    import agents
    env = HighwayLoopEnv({"traffic": "light"})
    model = Path(__file__).resolve().parents[1] / "models" / "maskable_ppo_medium.zip"  # a 45-entry model
    agent = agents.make("maskable_ppo", path=str(model), env=env)
    obs, info = env.reset(seed=0)
    assert obs.shape == (55,)
    assert isinstance(agent.act(obs, info), Behaviour)
    with pytest.raises(ConfigError, match="shape"):
        agent.act(obs[:50], info)


def test_a_stop_in_force_is_kept_rather_than_planned_again_towards_a_closure():
    """An ego waiting in a closed lane behind its taper, with cars coming up behind it that no
    stopping plan can be vetted against: its fallback stops were planned again at every replan
    from an accelerating stitch point, each a little faster, until it rolled into the blocks
    (this seed did so at 59 s). The stop in force is kept instead."""
    from envs.scenarios import scenario_config
    env = HighwayLoopEnv(scenario_config("closure-exit"))
    env.reset(seed=50011)
    reasons = []
    for _ in range(100):
        _, _, terminated, truncated, info = env.step(Behaviour.ACC)
        reasons.append(info["override_reason"] or "")
        assert not info["closure_incursion"] and not info["collision"]
        if terminated or truncated:
            break
    assert any(r.startswith("stop kept") for r in reasons)
    assert info["speed"] < 0.5 and 3600.0 < info["s"] < 3700.0  # waiting before the taper at 3700 m
