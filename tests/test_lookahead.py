"""The privileged search reference ``lookahead``: what it chooses on hand-placed scenes, that it
never chooses a masked behaviour, its config, its determinism and copies, that no episode ends
slower than the FSM's own from the same seed, and the harness (``evaluate`` in worker processes).

The scenes are the ego at 20 m/s with one car stopped ahead in its lane and the other lanes free.
The driver searches with the IDM (keep the lane, never change) as its rollout driver, so its
first plan is to stop behind the car: leaving the lane is what the search has to find.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import pickle

import gymnasium as gym
import numpy as np
import pytest

import agents
import envs  # noqa: F401  (registers HighwayLoop-v0)
from agents.lookahead import LOOKAHEAD_SCHEMA, LookaheadAgent, Plan
from envs.config import ConfigError, load_yaml, schema_gaps
from envs.planning.behaviour import Behaviour
from envs.scenarios import scenario_config
from training import cli
from training.evaluation.rollout import run_episode

NO_LANE_CHANGES = {"preset": "light", "mobil": {"threshold": 1000.0}}  # placed cars stay in their lanes
SHORT = dict(horizon=8.0, depth=2, rollouts_per_decision=2, confirm="off")  # a short search: cheap tests
SLOW = {"preset": "medium", "drivers": {"desired_speed_mph": [30.0, 50.0]}}  # most drivers below the limit


def blocked_lane(lane: int, gap: float = 90.0) -> tuple[gym.Env, np.ndarray, dict]:
    """The env one decision after the ego (20 m/s, lane ``lane``) was given a car stopped ``gap``
    metres ahead of it (centre to centre) in its lane; no other car. The obs and info of that step."""
    env = gym.make("HighwayLoop-v0", config={"traffic": NO_LANE_CHANGES, "vehicles_count": 1,
                                             "ego": {"initial_speed": 20.0, "initial_lane": lane}})
    env.reset(seed=0)
    world = env.unwrapped.world
    tr = world.traffic
    tr.s[0], tr.d[0], tr.v[0], tr.desired_speed[0] = world.road.wrap(world.s + gap), world.d, 0.0, 0.0
    tr.lane[0] = lane
    obs, _, _, _, info = env.step(Behaviour.ACC)  # the scene (and the executor) now see it
    assert info["scene"][0]["leader"]["speed"] == 0.0
    return env, obs, info


def searcher(env: gym.Env, **config) -> LookaheadAgent:
    driver = agents.make("lookahead", env=env, rollout_driver="idm", **{**SHORT, **config})
    driver.reset(0)
    return driver


# --- what it chooses ------------------------------------------------------------------------------

def test_it_leaves_a_lane_blocked_by_a_stopped_car_and_passes_it():
    """Its rollout driver would stop behind the car; the search changes lane and drives past."""
    env, obs, info = blocked_lane(1)
    driver = searcher(env)
    first = driver.act(obs, info)
    assert first.is_lane_change
    car_s = float(env.unwrapped.world.traffic.s[0])
    lanes, speeds = [], []
    for _ in range(10):
        obs, _, terminated, _, info = env.step(driver.act(obs, info))
        lanes.append(info["lane"])
        speeds.append(info["speed"])
        assert not terminated
    assert lanes[-1] != 1 and info["s"] > car_s + 20.0  # in another lane, past the stopped car
    assert min(speeds) > 10.0                            # without having stopped behind it
    assert driver.stats["plan_changes"] >= 1


@pytest.mark.parametrize("lane, side", [(0, +1), (2, -1)])
def test_at_the_edge_of_the_road_it_leaves_to_the_only_side_there_is(lane, side):
    env, obs, info = blocked_lane(lane)
    mask = env.unwrapped.action_masks()
    assert not all(mask)  # the changes off the road are masked
    choice = searcher(env).act(obs, info)
    assert mask[choice] and choice.lane_shift == side


@pytest.mark.parametrize("confirm", ["off", "plan"])
def test_it_never_picks_a_masked_behaviour(confirm):
    """Medium traffic, 40 decisions (lane changes under way mask every change, the road's edges
    mask one side): every choice is allowed in the env's mask when it is made."""
    env = gym.make("HighwayLoop-v0", config={"traffic": "medium"})
    obs, info = env.reset(seed=4)
    driver = agents.make("lookahead", env=env, **{**SHORT, "confirm": confirm})
    driver.reset(4)
    masked_some = 0
    for _ in range(40):
        mask = env.unwrapped.action_masks()
        masked_some += not mask.all()
        action = driver.act(obs, info)
        assert mask[action], (action, mask)
        obs, _, terminated, truncated, info = env.step(action)
        assert not (terminated or truncated)
    assert masked_some > 0  # the masks did rule something out


# --- config --------------------------------------------------------------------------------------------

def test_every_yaml_key_has_its_own_spec():
    assert schema_gaps(load_yaml("lookahead.yaml"), LOOKAHEAD_SCHEMA) == ([], [])


@pytest.mark.parametrize("kwargs, named", [
    ({"horizn": 10.0}, "lookahead.horizn"),
    ({"horizon": 0.0}, "lookahead.horizon"),
    ({"horizon": float("nan")}, "lookahead.horizon"),
    ({"depth": 1.5}, "lookahead.depth"),
    ({"depth": 0}, "lookahead.depth"),
    ({"rollouts_per_decision": -1}, "lookahead.rollouts_per_decision"),
    ({"rollout_driver": "ppo"}, "lookahead.rollout_driver"),
    ({"confirm": "maybe"}, "lookahead.confirm"),
    ({"penalties": {"collision": -1.0}}, "lookahead.penalties.collision"),
    ({"penalties": {"crash": 1.0}}, "lookahead.penalties.crash"),
    ({"config": {"min_gain": "a lot"}}, "lookahead.min_gain"),
])
def test_a_bad_setting_is_refused_naming_the_key(kwargs, named):
    with pytest.raises(ConfigError, match=named.replace(".", r"\.")):
        agents.make("lookahead", **kwargs)


def test_settings_merge_over_the_file():
    driver = agents.make("lookahead", config={"horizon": 12.0}, penalties={"override": 9.0})
    defaults = load_yaml("lookahead.yaml")
    assert driver.config["horizon"] == 12.0 and driver.config["penalties"]["override"] == 9.0
    assert driver.config["penalties"]["collision"] == defaults["penalties"]["collision"]
    assert driver.config["depth"] == defaults["depth"]


def test_it_needs_the_env_it_drives():
    env = gym.make("HighwayLoop-v0", config={"traffic": "light"})
    obs, info = env.reset(seed=0)
    driver = agents.make("lookahead")
    with pytest.raises(ConfigError, match="bind"):
        driver.act(obs, info)
    with pytest.raises(ConfigError, match="HighwayLoop-v0"):
        driver.bind(gym.make("CartPole-v1"))


# --- determinism and copies -------------------------------------------------------------------------

def drive(driver: LookaheadAgent, env: gym.Env, seed: int, decisions: int) -> list[int]:
    obs, info = env.reset(seed=seed)
    driver.bind(env)
    driver.reset(seed)
    actions = []
    for _ in range(decisions):
        actions.append(int(driver.act(obs, info)))
        obs, _, terminated, truncated, info = env.step(actions[-1])
        if terminated or truncated:
            break
    return actions


def test_the_same_seed_gives_the_same_decisions():
    """Two drivers, two envs, one seed: the same choices; and each plan the copy predicted was
    what the env then did, bit for bit (the search never had to start again: the copy, which
    records no trace, drives like the env, which does)."""
    runs = []
    for _ in range(2):
        env = gym.make("HighwayLoop-v0", config={"traffic": "heavy", "record_trace": True})
        driver = agents.make("lookahead", **SHORT)
        runs.append(drive(driver, env, seed=7, decisions=30))
        assert driver.stats["restarts"] == 1 and driver.stats["rollouts"] > 0
    assert runs[0] == runs[1]


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copied_driver_acts_like_the_original(how):
    """Copied mid-episode: a deepcopy drives the same env; a pickled copy is bound to it again."""
    env = gym.make("HighwayLoop-v0", config={"traffic": "medium"})
    driver = agents.make("lookahead", **SHORT)
    obs, info = env.reset(seed=1)
    driver.bind(env)
    driver.reset(1)
    for _ in range(8):
        obs, _, _, _, info = env.step(driver.act(obs, info))
    if how == "deepcopy":
        twin = copy.deepcopy(driver)
        assert twin._env is driver._env and twin._sim is not driver._sim
    else:
        twin = pickle.loads(pickle.dumps(driver))
        twin.bind(env)
    for k in range(12):
        action = driver.act(obs, info)
        assert twin.act(obs, info) == action, f"decision {k}"
        obs, _, _, _, info = env.step(action)


# --- the harness -------------------------------------------------------------------------------------

@pytest.mark.parametrize("scenario", ["heavy", "latency", "bends"])
def test_when_no_plan_beats_the_first_it_drives_the_fsms_own_episode(scenario):
    """The first plan is the FSM driving a copy of the env to the end of the episode; with a bar
    no candidate can pass, that plan is the episode: the same behaviours, bit for bit the same
    distance and time as the FSM's own episode from the seed (the copy continues like the env,
    and the FSM keeps no state a rollout would miss)."""
    config = scenario_config(scenario, {"time_limit": 40.0})
    fsm_actions, look_actions = [], []
    fsm = run_episode(agents.make("fsm"), 3, config, on_step=lambda env, info: fsm_actions.append(
        info["behaviour_requested"]))
    driver = agents.make("lookahead", horizon=8.0, depth=2, rollouts_per_decision=2, min_gain=1e9)
    look = run_episode(driver, 3, config, on_step=lambda env, info: look_actions.append(info["behaviour_requested"]))
    assert driver.stats["rollouts"] > 0 and driver.stats["plan_changes"] == 0 and driver.stats["restarts"] == 1
    assert look_actions == fsm_actions
    assert (look.distance, look.time, look.lane_changes) == (fsm.distance, fsm.time, fsm.lane_changes)
    assert fsm.lane_changes > 0  # the FSM did decide something in those 40 s


@pytest.mark.parametrize("confirm", ["plan", "driver"])
@pytest.mark.parametrize("traffic", ["heavy", "slow"])
def test_an_episode_never_ends_slower_than_the_fsm_would_drive_it(traffic, confirm):
    """Every plan change is checked to the end of the episode (here the 45 s time limit), against
    the plan it replaces or against the FSM's own episode: on each seed the mean speed is at least
    the FSM's, with the shipped penalties and without any for lane changes and courtesy (they only
    decide which changes are worth making, not whether the guarantee holds). Without them the search
    finds a faster episode on some seed; with them it may find none worth its lane changes in 45 s."""
    config = {"traffic": SLOW if traffic == "slow" else traffic, "time_limit": 45.0}
    short = dict(horizon=10.0, depth=3, rollouts_per_decision=2, confirm=confirm)
    free = {"lane_change": 0.0, "follower_hard_brake": 0.0}
    gains: dict[str, list[float]] = {"shipped": [], "free": []}
    for seed in range(3):
        fsm = run_episode(agents.make("fsm"), seed, config)
        for penalties, overrides in (("shipped", {}), ("free", {"penalties": free})):
            driver = agents.make("lookahead", **short, **overrides)
            look = run_episode(driver, seed, config)
            assert driver.stats["restarts"] == 1  # the plans the copy predicted held all the way
            gains[penalties].append(look.mean_speed_mph - fsm.mean_speed_mph)
    assert min(gains["shipped"]) >= 0.0 and min(gains["free"]) >= 0.0, gains
    assert max(gains["free"]) > 0.0, gains


def test_cheaper_confirmations_keep_the_guarantee_and_drive_fewer_periods():
    """``confirm_screen`` and ``refusal_memory`` drive fewer candidates to the end of the episode;
    every change they let through is still confirmed there, so no episode ends slower than the
    FSM's own, and over the seeds the copy drives fewer periods than with every candidate confirmed."""
    config = {"traffic": SLOW, "time_limit": 120.0}  # long enough that driving to the end costs more than the screen
    search = dict(horizon=10.0, depth=3, rollouts_per_decision=2, confirm="plan")
    periods = {"all": 0, "cheaper": 0}
    for seed in range(2):
        fsm = run_episode(agents.make("fsm"), seed, config)
        for name, shortcuts in (("all", {}), ("cheaper", {"confirm_screen": 2.0, "refusal_memory": 10})):
            driver = agents.make("lookahead", **search, **shortcuts)
            look = run_episode(driver, seed, config)
            assert driver.stats["restarts"] == 1
            assert look.mean_speed_mph >= fsm.mean_speed_mph
            periods[name] += driver.stats["periods"]
    assert periods["cheaper"] < periods["all"], periods


def test_a_refused_move_is_not_confirmed_again_within_the_memory():
    """``refusal_memory``: the same behaviour deviating up to that many decision points after a
    refused one is not driven to the end; another behaviour, or one deviating later, is."""
    driver = agents.make("lookahead", **SHORT, refusal_memory=3)
    driver._now = 10
    driver._refusals = [(10, int(Behaviour.LANE_CHANGE_LEFT))]

    def candidate(start: int, behaviour: Behaviour):
        return Plan(start, [{}], [None], [0.0], [0.0], [0.0], actions=[int(behaviour)])

    assert driver._refused_lately(candidate(12, Behaviour.LANE_CHANGE_LEFT))
    assert driver._refused_lately(candidate(13, Behaviour.LANE_CHANGE_LEFT))
    assert not driver._refused_lately(candidate(14, Behaviour.LANE_CHANGE_LEFT))
    assert not driver._refused_lately(candidate(12, Behaviour.LANE_CHANGE_RIGHT))
    assert not agents.make("lookahead", **SHORT)._refused_lately(candidate(10, Behaviour.LANE_CHANGE_LEFT))  # off by default


def test_run_episode_binds_the_driver_to_its_env():
    driver = agents.make("lookahead", **SHORT)
    result = run_episode(driver, 3, {"traffic": "light", "time_limit": 5.0})
    assert result.steps == 5 and driver.stats["decisions"] == 5
    assert result.agent == "lookahead (privileged)" and result.collisions == 0


def test_evaluate_suite_runs_it_in_worker_processes(tmp_path):
    """``highway-loop evaluate --scenario slow --scenario bends --agents idm fsm lookahead --jobs 2``:
    the driver is pickled into spawned workers and bound there to each episode's env; the suite's
    scores then have their reference."""
    out = tmp_path / "suite"
    code = cli.main(["evaluate", "--scenario", "slow", "--scenario", "bends", "--agents", "idm", "fsm", "lookahead",
                     "--episodes", "1", "--seed", "30000", "--jobs", "2", "--no-progress", "--no-plots",
                     "--out", str(out), "--env-config", "time_limit=4"])
    assert code == 0
    with open(out / "episodes.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["agent"] == "lookahead"]
    assert sorted(r["scenario"] for r in rows) == ["bends", "slow"]
    assert all(float(r["mean_speed_mph"]) > 0 and r["incidents"] == "0" for r in rows)
    assert json.loads((out / "summary.json").read_text())["scores"]["reference_present"] is True


def test_stopping_hopeless_rollouts_early_changes_no_decision(monkeypatch):
    """A rollout stops once even the speed limit to the horizon could not make it win; driving
    every rollout to the end instead gives the same decisions, at a higher cost."""
    def decisions():
        env = gym.make("HighwayLoop-v0", config={"traffic": "heavy"})
        driver = agents.make("lookahead", **SHORT)
        return drive(driver, env, seed=2, decisions=25), driver.stats["periods"]

    pruned, pruned_cost = decisions()
    monkeypatch.setattr(LookaheadAgent, "_best_case", lambda self, p, horizon: math.inf)
    full, full_cost = decisions()
    assert pruned == full and pruned_cost < full_cost



def test_dropping_deviations_the_filter_merged_into_the_plan_changes_no_decision():
    """A deviation the safety filter overrode into the plan's own period is dropped after it (it
    can only trail the plan); driving each one on as before gives the same decisions, at a higher cost."""
    def decisions(drop: bool):
        env = gym.make("HighwayLoop-v0", config={"traffic": "heavy"})
        driver = agents.make("lookahead", depth=3, drop_merged=drop)
        return drive(driver, env, seed=7, decisions=20), driver.stats

    dropped, dropped_stats = decisions(True)
    kept, kept_stats = decisions(False)
    assert dropped_stats["merged"] > 0 and kept_stats["merged"] == 0
    assert dropped == kept and dropped_stats["rollouts"] == kept_stats["rollouts"]
    assert dropped_stats["periods"] < kept_stats["periods"]

def test_a_step_it_did_not_choose_starts_the_search_again():
    """The env stepped with another behaviour than the one returned: the plan no longer holds."""
    env = gym.make("HighwayLoop-v0", config={"traffic": "medium"})
    obs, info = env.reset(seed=5)
    driver = agents.make("lookahead", env=env, **SHORT)
    driver.reset(5)
    for _ in range(3):
        obs, _, _, _, info = env.step(driver.act(obs, info))
    while env.unwrapped.action_masks().sum() < 2:  # not during a lane change: then every choice means ACC
        obs, _, _, _, info = env.step(driver.act(obs, info))
    assert driver.stats["restarts"] == 1
    action = driver.act(obs, info)
    other = next(b for b in range(5) if b != action and env.unwrapped.action_masks()[b])
    obs, _, _, _, info = env.step(other)
    driver.act(obs, info)
    assert driver.stats["restarts"] == 2
