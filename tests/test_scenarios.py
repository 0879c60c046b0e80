"""The scenario suite: configs/scenarios.yaml checked like the env config, every scenario built and
driven, the registered ids, and ``evaluate --suite`` / ``--scenario`` writing one summary."""

from __future__ import annotations

import copy
import csv
import json

import gymnasium as gym
import numpy as np
import pytest
import yaml

import agents
import envs  # noqa: F401  (registers HighwayLoop-v0 and the scenario ids)
from envs.config import ConfigError, env_config
from envs.maps import BENDS_MAP, write_bends_map
from envs.scenarios import configs_folder, get_scenario, load_suite, overlay, read_suite, scenario_config
from envs.sim.road import read_udacity_map
from training import cli

SUITE = load_suite()
NAMES = list(SUITE.scenarios)
REQUIRED = ("light", "medium", "heavy", "slow", "long-vehicles", "cut-ins", "latency", "bends")

GOOD = {"version": 0, "suites": {"quick": ["fast"]},
        "scenarios": {"fast": {"version": 2, "description": "d", "config": {"traffic": {"preset": "light"}}}}}


def with_change(path: str, value) -> dict:
    """GOOD with the dotted ``path`` set to ``value`` (a missing level is made)."""
    data = copy.deepcopy(GOOD)
    *parents, last = path.split(".")
    node = data
    for part in parents:
        node = node.setdefault(part, {})
    node[last] = value
    return data


def test_the_shipped_suite_has_every_scenario_versioned_and_registered():
    assert set(REQUIRED) <= set(NAMES)
    assert isinstance(SUITE.version, int) and SUITE.select() == list(SUITE.scenarios.values())
    for name, entry in SUITE.scenarios.items():
        assert entry.env_id == f"HighwayLoop-{name}-v{entry.version}" and entry.env_id in gym.registry
        assert entry.description
    for suite, members in SUITE.suites.items():
        assert [s.name for s in SUITE.select(suite)] == list(members)
    assert get_scenario("latency").config["latency_ticks"] == 25
    slow = scenario_config("slow")["traffic"]["drivers"]["desired_speed_mph"]
    assert slow[1] <= 50.0                                   # most drivers below the 50 mph limit
    bends = get_scenario("bends").config["map"]
    assert bends == str(configs_folder() / BENDS_MAP)        # relative to configs/, made absolute


def test_a_registered_id_is_the_scenario_with_the_users_keys_merged_in():
    env = gym.make("HighwayLoop-slow-v0", config={"laps": 2, "traffic": {"density": 5.0}})
    try:
        cfg = env.unwrapped.config
        assert cfg == scenario_config("slow", {"laps": 2, "traffic": {"density": 5.0}})
        assert cfg["laps"] == 2 and cfg["time_limit"] == 1200.0
        assert cfg["traffic"]["density"] == 5.0 and cfg["traffic"]["drivers"]["desired_speed_mph"] == [30.0, 50.0]
    finally:
        env.close()
    assert overlay({"traffic": {"preset": "medium"}, "laps": 1}, {"traffic": "heavy"}) == {"traffic": "heavy", "laps": 1}


@pytest.mark.parametrize("name", NAMES)
def test_every_scenario_builds_and_drives_a_slice_cleanly(name):
    """30 decisions of the FSM from a reset: finite observations, no collision, none off the road,
    the scenario's config in force (the latency, the map, the traffic's count)."""
    entry = SUITE.scenarios[name]
    env = gym.make(entry.env_id, config={"record_trace": True})
    agent = agents.make("fsm")
    try:
        obs, info = env.reset(seed=30000)
        agent.reset(30000)
        base = env.unwrapped
        assert base.config == scenario_config(name, {"record_trace": True})
        assert base.latency_ticks == base.config["latency_ticks"]
        assert base.world.traffic.count == base.config["vehicles_count"] or base.config["vehicles_count"] is None
        steps = 0
        for _ in range(30):
            steps += 1
            obs, reward, terminated, truncated, info = env.step(agent.act(obs, info))
            assert np.all(np.isfinite(obs)) and np.isfinite(reward)
            route_over = info["termination_reason"] in ("exit taken", "missed exits")  # a route may end this soon
            assert not info["collision"] and not info["off_road"] and (not terminated or route_over), \
                info["termination_reason"]
            if terminated:
                break
        assert info["distance"] > steps * 5.0   # it drove (over 5 m/s on average)
    finally:
        env.close()


@pytest.mark.parametrize("name", NAMES)
def test_every_scenario_is_a_lap_the_fsm_drives_cleanly(name):
    """A full lap of each scenario by the FSM, judged from its executed trace like every
    evaluated episode: the lap is complete, with no incident of any kind (collision, limit,
    off road, straddle), at a speed the scenario's traffic allows. A route ends at its exit: of
    three seeds the FSM takes it on its first pass on at least two (it is hard, not impossible)."""
    from training.evaluation.rollout import run_episode

    is_task = name in SUITE.suites["tasks"]
    results = [run_episode(agents.make("fsm"), seed, scenario_config(name)) for seed in (30007, 30008, 30009)[
        :3 if is_task else 1]]
    for result in results:
        if is_task:
            assert (result.task_success == 1) == (result.missed_exits == 0)
            assert result.task_success == 0 or result.time_to_goal > 0.0
        else:
            assert result.lap_complete and result.laps_completed == 1
        assert result.incidents == 0 and result.collisions == 0 and result.limit_violations == 0
        assert 25.0 < result.mean_speed_mph <= 50.0
    assert not is_task or sum(r.task_success for r in results) >= 2


def test_the_shipped_map_is_the_bends_loop_regenerated(tmp_path):
    fresh = tmp_path / "bends.txt"
    write_bends_map(fresh)
    shipped = read_udacity_map(configs_folder() / BENDS_MAP)
    for a, b in zip(read_udacity_map(fresh), shipped, strict=True):
        np.testing.assert_allclose(a, b, atol=2e-6)
    assert 170 <= len(shipped[0]) <= 190      # about as many rows as the simulator's highway_map.csv


@pytest.mark.parametrize("path, value, named", [
    ("scenarios.fast.config.latency_tick", 25, r"scenarios\.fast\.config: unknown key 'latency_tick'"),
    ("scenarios.fast.config.latency_ticks", 50, r"scenarios\.fast\.config: latency_ticks: must be an integer in \[0, 50\)"),
    ("scenarios.fast.config.decision_period", -1.0, r"scenarios\.fast\.config: decision_period: must be"),
    ("scenarios.fast.config.traffic.drivers", {"politness": [0, 1]},
     r"scenarios\.fast\.config: .*unknown key 'traffic\.drivers\.politness'"),
    ("scenarios.fast.config.traffic.drivers", {"desired_speed_mph": [50, 30]},
     r"scenarios\.fast\.config: traffic\.drivers\.desired_speed_mph: must be \[low, high\]"),
    ("scenarios.fast.config.traffic", "rush-hour", r"scenarios\.fast\.config: traffic: unknown preset 'rush-hour'"),
    ("scenarios.fast.verison", 1, r"unknown key 'scenarios\.fast\.verison'"),
    ("scenarios.fast.version", -1, r"scenarios\.fast\.version: must be an integer >= 0"),
    ("scenarios.fast.config", "light", r"scenarios\.fast\.config: must be a mapping"),
    ("scenarios.Fast Lane", {"version": 0}, r"scenario name 'Fast Lane' must be lower-case"),
    ("scenarios.all", {"version": 0}, r"scenarios\.all: 'all' means the whole suite"),
    ("scenarios.slow", {"config": {}}, r"scenarios\.slow: needs a version"),
    ("suites.quick", ["fast", "nope"], r"suites\.quick: unknown scenario 'nope'"),
    ("suites.quick", [], r"suites\.quick: must be a non-empty list"),
    ("suites.all", ["fast"], r"suite name 'all'"),
    ("versoin", 0, r"unknown key 'versoin'"),
    ("scoring.min_gap_mph", -1.0, r"scoring\.min_gap_mph: must be a finite number >= 0"),
    ("scoring.least_gap", 1.0, r"unknown key 'scoring\.least_gap'"),
])
def test_a_bad_suite_names_the_scenario_and_the_key(path, value, named):
    with pytest.raises(ConfigError, match=r"^suite\.yaml: " + named):
        read_suite(with_change(path, value), "suite.yaml")


def test_a_suite_file_without_versions_or_scenarios_is_refused(tmp_path):
    assert read_suite(GOOD).scenarios["fast"].version == 2 and read_suite(GOOD).min_gap_mph == 1.0
    assert read_suite(with_change("scoring.min_gap_mph", 2.5)).min_gap_mph == 2.5
    with pytest.raises(ConfigError, match=r"version: the suite needs a version"):
        read_suite({"scenarios": GOOD["scenarios"]})
    with pytest.raises(ConfigError, match=r"name at least one scenario"):
        read_suite({"version": 0, "scenarios": {}})
    bad = tmp_path / "suite.yaml"
    bad.write_text("version: 0\nscenarios: [oops\n")
    with pytest.raises(ConfigError, match=r"suite\.yaml: not valid YAML"):
        load_suite(bad)
    good = tmp_path / "good.yaml"
    good.write_text(yaml.safe_dump(GOOD))
    assert load_suite(good).select("quick")[0].name == "fast"
    with pytest.raises(ConfigError, match=r"--suite: unknown suite 'slowest'; .* has all, quick"):
        load_suite(good).select("slowest")
    with pytest.raises(ConfigError, match=r"--scenario: unknown scenario 'nope'"):
        load_suite(good).select(scenarios=["nope"])


def test_each_scenario_config_resolves_like_an_env_config():
    for name, entry in SUITE.scenarios.items():
        assert scenario_config(name) == env_config(entry.config)


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_evaluate_suite_writes_one_summary_with_the_scenario_column(tmp_path, capsys):
    out = tmp_path / "suite"
    code = cli.main(["evaluate", "--suite", "presets", "--agents", "idm", "fsm", "--episodes", "2", "--seed", "30000",
                     "--jobs", "1", "--no-progress", "--out", str(out), "--env-config", "time_limit=4"])
    assert code == 0
    printed = capsys.readouterr().out
    for name in ("episodes.csv", "summary.md", "summary.json", "suite_speed.png", "normalised_scores.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert (out / "summary.md").read_text() in printed
    rows = _rows(out / "episodes.csv")
    assert list(rows[0])[:2] == ["scenario", "agent"]
    assert {(r["scenario"], r["agent"], r["seed"]) for r in rows} == {
        (s, a, str(seed)) for s in ("light", "medium", "heavy") for a in ("idm", "fsm") for seed in (30000, 30001)}
    for col in ("mean_speed_mph", "incidents", "overrides", "min_ttc", "min_tiv", "rms_jerk", "max_smoothed_accel",
                "max_smoothed_jerk", "follower_hard_brakes", "max_follower_brake"):
        assert col in rows[0], col
    data = json.loads((out / "summary.json").read_text())
    assert list(data["scenarios"]) == ["light", "medium", "heavy"]
    assert data["config"]["scenarios"]["heavy"]["env_id"] == "HighwayLoop-heavy-v0"
    assert data["env"]["heavy"]["traffic"] == "heavy" and data["env"]["light"]["time_limit"] == 4.0
    # the per-scenario means are those of the CSV's rows
    for name in ("light", "heavy"):
        mine = [float(r["mean_speed_mph"]) for r in rows if r["scenario"] == name and r["agent"] == "fsm"]
        assert data["scenarios"][name]["fsm"]["metrics"]["mean_speed_mph"]["mean"] == pytest.approx(np.mean(mine))
    scores = data["scores"]
    assert scores["reference_present"] is False           # no lookahead: the best driver present stands in
    assert "the reference is missing" in printed and "best driver present" in printed
    for name in ("light", "medium", "heavy"):
        assert scores["scenarios"][name]["low"] == "idm"


def test_evaluate_one_scenario(tmp_path):
    out = tmp_path / "one"
    assert cli.main(["evaluate", "--scenario", "latency", "--agents", "idm", "--episodes", "1", "--seed", "30000",
                     "--jobs", "1", "--no-progress", "--no-plots", "--out", str(out),
                     "--env-config", "time_limit=3"]) == 0
    rows = _rows(out / "episodes.csv")
    assert [(r["scenario"], r["agent"]) for r in rows] == [("latency", "idm")]
    data = json.loads((out / "summary.json").read_text())
    assert data["env"]["latency"]["latency_ticks"] == 25
    assert "only idm ran" in data["scores"]["scenarios"]["latency"]["reason"]


@pytest.mark.parametrize("args, named", [
    (["--suite", "nope"], "--suite: unknown suite 'nope'"),
    (["--scenario", "nope"], "--scenario: unknown scenario 'nope'"),
    (["--suite", "--scenario", "slow"], "--suite and --scenario"),
    (["--suite", "--traffic", "heavy"], "--traffic: every scenario sets its own traffic"),
    (["--suite", "--env", "highway-fast-v0"], "drop --env highway-fast-v0"),
    (["--scenario", "slow", "--env-config", "latency_ticks=99"], "scenario 'slow': latency_ticks: must be"),
])
def test_bad_suite_arguments_give_a_message_and_exit_2(tmp_path, capsys, args, named):
    with pytest.raises(SystemExit) as err:
        cli.main(["evaluate", "--agents", "idm", "--episodes", "1", "--no-progress", "--out", str(tmp_path / "x"), *args])
    assert err.value.code == 2
    assert named in capsys.readouterr().err


def test_the_preset_scenarios_are_evaluate_traffic_presets():
    from training.evaluation.evaluate import load_benchmark, resolve_env, suite_env_configs

    bench = load_benchmark()
    presets = SUITE.select("presets")
    assert [s.name for s in presets] == ["light", "medium", "heavy"]
    configs = suite_env_configs(bench, presets)
    for entry in presets:
        assert configs[entry.name] == resolve_env(bench, traffic=entry.name)
    assert gym.spec("HighwayLoop-medium-v0").kwargs == {"scenario": "medium"}
