"""The task's metrics in the evaluation: the episode table's columns, the success rate with its
Wilson interval in the summaries (one run, a suite, the Ray backend), closure incursions apart
from collisions."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from scipy import stats as st

from envs.scenarios import Scenario
from training.evaluation.evaluate import (evaluate, evaluate_suite, parse_agents, resolve_benchmark, resolve_env,
                                          suite_env_configs, task_summary)
from training.evaluation.rollout import FollowerBraking, TaskTally, _passes
from training.evaluation.stats import wilson_ci

QUIET = dict(jobs=1, reps=200, progress=False, plots=False, echo=False)


def route(lanes: list[int]) -> dict:
    """An exit at s = 600 m on the right (lane 2), the ego starting 300-400 m before it in ``lanes``;
    one miss ends the episode."""
    return {"task": {"exits": [{"s": 600.0}], "start": {"distance": [300, 400], "lanes": lanes}, "max_misses": 1},
            "traffic": "light", "time_limit": 120.0}


WORK_ZONE = {"task": {"closures": [{"lane": 1, "s": [300.0, 500.0]}]}, "traffic": "light", "time_limit": 60.0,
             "ego": {"initial_lane": 1}}
"""Lane 1 closed over 300-500 m ahead of an ego that starts in lane 1."""


def _rows(path) -> list[dict]:
    with open(path / "episodes.csv", newline="") as f:
        return list(csv.DictReader(f))


def _run(tmp_path, name: str, env: dict, agents=("idm",), *, safety_filter: bool = True, **kw) -> tuple[list, dict]:
    """``evaluate`` of ``agents`` on the env overrides ``env``, two episodes: (CSV rows, JSON summary)."""
    cfg = resolve_env(resolve_benchmark({"env": env}), safety_filter=safety_filter)
    data = evaluate(parse_agents(list(agents), list(agents)), cfg, episodes=2, seed=0, out=tmp_path / name,
                    **{**QUIET, **kw})
    return _rows(tmp_path / name), data


# --- the Wilson score interval ------------------------------------------------------------------------

def test_wilson_interval_matches_the_hand_computed_one():
    # 8 of 10, z = 1.95996: (0.8 + z²/20 ± z·√(0.016 + z²/400)) / (1 + z²/10) = [0.4902, 0.9433]
    rate, low, high = wilson_ci(8, 10)
    assert rate == 0.8 and low == pytest.approx(0.4902, abs=5e-5) and high == pytest.approx(0.9433, abs=5e-5)
    for k, n, conf in ((0, 10, 0.95), (10, 10, 0.95), (3, 7, 0.9), (1, 1, 0.95), (37, 120, 0.99)):
        ref = st.binomtest(k, n).proportion_ci(confidence_level=conf, method="wilson")
        assert wilson_ci(k, n, conf)[1:] == pytest.approx((ref.low, ref.high), abs=1e-12)
    assert wilson_ci(0, 10)[1] == 0.0 and wilson_ci(10, 10)[2] == 1.0   # exact at the ends
    assert all(math.isnan(x) for x in wilson_ci(0, 0))
    with pytest.raises(ValueError):
        wilson_ci(11, 10)


def test_task_summary_pools_a_groups_episodes_and_skips_those_without_a_task():
    rows = [{"agent": "a", "task_success": s, "time_to_goal": t, "missed_exits": m, "closure_incidents": 0}
            for s, t, m in ((1, 20.0, 0), (1, 22.0, 0), (0, None, 1), (1, 24.0, 0))]
    rows += [{"agent": "b", "task_success": None, "time_to_goal": None, "missed_exits": 0, "closure_incidents": 0}]
    stats = task_summary(rows)
    assert list(stats) == ["a"]                                  # b's scenario has no task
    a = stats["a"]
    assert (a["episodes"], a["successes"]) == (4, 3)
    assert (a["success_rate"]["rate"], a["success_rate"]["ci_low"], a["success_rate"]["ci_high"]) == wilson_ci(3, 4)
    assert a["time_to_goal"]["mean"] == pytest.approx(22.0) and a["time_to_goal"]["n"] == 3
    assert a["missed_exits"]["mean"] == pytest.approx(0.25)


def test_closure_incidents_come_from_the_env_without_a_judged_trace():
    tally = TaskTally()
    for incursion, last in ((False, False), (True, True)):
        tally.feed({"task_success": False if last else None, "missed_exits": 0, "time_to_goal": None,
                    "closure_incursion": incursion})
    assert tally.fields(None) == {"task_success": 0, "missed_exits": 0, "time_to_goal": None, "closure_incidents": 1}
    assert tally.fields(2)["closure_incidents"] == 2                # the judge's count when it judged a trace


def test_a_closures_blocks_are_neither_cars_passed_nor_followers():
    t = np.arange(50) * 0.02
    ego = 100.0 + 20.0 * t                                  # passes the block at 105 m after 0.25 s
    cars_s = np.column_stack([np.full_like(t, 105.0), 60.0 + 20.0 * t])   # a block, a car 40 m behind
    trace = {"t": t, "s": ego, "d": np.full_like(t, 6.0), "x": ego, "y": np.full_like(t, -6.0),
             "others": {"s": cars_s, "d": np.full_like(cars_s, 6.0), "x": cars_s, "y": np.full_like(cars_s, -6.0)}}
    cars = np.array([False, True])
    assert _passes(trace, 10_000.0) == 1 and _passes(trace, 10_000.0, cars=cars) == 0
    meter = FollowerBraking(0.02, 10_000.0, reach=150.0)
    assert 0 in meter.followers(trace, 1.9, np.full(2, 1.9))                 # unmarked: the block "follows"
    assert set(meter.followers(trace, 1.9, np.full(2, 1.9), cars)) == {1}


# --- episodes of a task -------------------------------------------------------------------------------

def test_an_idm_driver_starting_in_the_exit_lane_takes_the_exit(tmp_path):
    rows, data = _run(tmp_path, "exit", route([2]))
    assert len(rows) == 2
    for r in rows:
        assert r["task_success"] == "1" and r["missed_exits"] == "0" and float(r["time_to_goal"]) > 0
        assert r["closure_incidents"] == "0" and r["incidents"] == "0"
        assert float(r["time_to_goal"]) == pytest.approx(float(r["time"]))    # the episode ends at the exit
    task = data["task"]["idm"]
    assert (task["episodes"], task["successes"]) == (2, 2)
    assert task["success_rate"]["ci_high"] == 1.0 and task["success_rate"]["ci_low"] == pytest.approx(wilson_ci(2, 2)[1])
    assert task["time_to_goal"]["n"] == 2
    markdown = (tmp_path / "exit" / "summary.md").read_text()
    assert "## Task" in markdown and "95 % Wilson" in markdown and "1.00 [0.34, 1.00] (2/2)" in markdown


def test_a_suite_reports_the_task_only_for_its_scenarios_with_a_task(tmp_path):
    scenarios = [Scenario("exit-lane", 1, "starts in the exit lane", route([2])),
                 Scenario("far-lane", 1, "starts two lanes from the exit", route([0])),
                 Scenario("plain", 1, "no task", {"traffic": "light", "time_limit": 8.0})]
    cfgs = suite_env_configs(resolve_benchmark(None), scenarios)
    data = evaluate_suite(parse_agents(["idm"], ["idm"]), scenarios, cfgs, episodes=2, seed=0, out=tmp_path / "s",
                          **QUIET)
    rows = _rows(tmp_path / "s")
    by = {name: [r for r in rows if r["scenario"] == name] for name in ("exit-lane", "far-lane", "plain")}
    assert all(r["task_success"] == "1" for r in by["exit-lane"])
    for r in by["far-lane"]:   # idm keeps its lane: the exit passes by, once is all max_misses allows
        assert r["task_success"] == "0" and r["missed_exits"] == "1" and r["time_to_goal"] == ""
        assert r["incidents"] == "0"                                          # a missed exit is no incident
    for r in by["plain"]:
        assert r["task_success"] == "" and r["missed_exits"] == "0" and r["time_to_goal"] == ""
    assert list(data["task"]) == ["exit-lane", "far-lane"]
    assert data["task"]["far-lane"]["idm"]["successes"] == 0
    markdown = (tmp_path / "s" / "summary.md").read_text()
    task_table = markdown.split("## Task")[1].split("## ")[0]
    assert "| exit-lane" in task_table and "| far-lane" in task_table and "plain" not in task_table
    assert "0.00 [0.00, 0.66] (0/2)" in task_table


def test_driving_into_a_closure_is_a_closure_incident_not_a_collision(tmp_path):
    rows, data = _run(tmp_path, "zone", WORK_ZONE, safety_filter=False)   # unfiltered, idm runs into the blocks
    for r in rows:
        assert r["closure_incidents"] == "1" and r["collisions"] == "0" and int(r["incidents"]) >= 1
        assert r["task_success"] == "0" and r["terminated"] == "True" and r["time_to_goal"] == ""
        assert r["overtakes"] == "0"                                          # blocks are not cars passed
    assert data["task"]["idm"]["closure_incidents"]["mean"] == 1.0


def test_the_ray_backend_writes_the_same_task_columns(tmp_path):
    pytest.importorskip("ray")
    _run(tmp_path, "local", route([0, 2]), agents=("idm", "mobil"))
    _, remote = _run(tmp_path, "ray", route([0, 2]), agents=("idm", "mobil"), backend="ray")
    assert (tmp_path / "ray" / "episodes.csv").read_bytes() == (tmp_path / "local" / "episodes.csv").read_bytes()
    assert remote["config"]["backend"] == "ray" and remote["failed"] == []
    local = json.loads((tmp_path / "local" / "summary.json").read_text())
    assert remote["task"] == local["task"] and set(remote["task"]) == {"idm", "mobil"}
    assert {r["task_success"] for r in _rows(tmp_path / "ray")} <= {"0", "1"}
