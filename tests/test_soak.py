"""The soak benchmark (benchmarks/soak.py): an exception inside an episode is caught and reported
with its seed while the soak drives on, in this process and over workers; Ctrl-C keeps what
finished; the judge's split of the limit violations adds up to the episode loop's count; bad
arguments are refused in one line before the first lap; a suite soak drives every scenario
(tasks too) and reports per scenario; the same folder again resumes and appends seeds without
driving an episode twice."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

import agents
from envs import Behaviour

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))   # spawned workers inherit sys.path, so they import soak too
import soak  # noqa: E402

SHORT = ["--traffic", "light", "--env-config", "time_limit=5"]


class DriverThatRaises:
    """Keeps its lane, then raises on its third decision (a bug in a driver)."""

    name = "raises"

    def reset(self, seed=None):
        self.decisions = 0

    def act(self, obs, info):
        self.decisions += 1
        if self.decisions == 3:
            raise RuntimeError("the driver broke\nsecond line of the message")
        return Behaviour.ACC


class DriverWithBadAction(DriverThatRaises):
    """Asks the env for behaviour 7 on its second decision: the env raises."""

    name = "bad_action"

    def act(self, obs, info):
        self.decisions += 1
        return 7 if self.decisions == 2 else Behaviour.ACC


class DriverThatIsInterrupted(DriverThatRaises):
    """Ctrl-C while it drives (KeyboardInterrupt is no crash: it stops the soak)."""

    def act(self, obs, info):
        raise KeyboardInterrupt


def _plan(*args: str) -> soak.Plan:
    return soak.plan(soak.build_parser().parse_args(list(args)))


def _with(plan: soak.Plan, drivers: list[soak.Driver]) -> list[soak.Task]:
    return [soak.Task(i, e, seed, d, plan.env_cfg) for e, seed in enumerate(plan.seeds) for i, d in enumerate(drivers)]


@pytest.mark.parametrize("jobs", [1, 2])
def test_an_exception_inside_an_episode_is_a_crash_with_its_seed_and_the_soak_drives_on(jobs):
    plan = _plan("--drivers", "idm", "--laps", "2", *SHORT)
    drivers = [soak.Driver("raises", DriverThatRaises), soak.Driver("bad_action", DriverWithBadAction),
               *plan.drivers]
    rows, _, interrupted = soak.soak(_with(plan, drivers), jobs=jobs)
    assert not interrupted
    assert [(r["driver"], r["seed"]) for r in rows] == [(d.label, s) for d in drivers for s in (20000, 20001)]
    by = {(r["driver"], r["seed"]): r for r in rows}
    for seed in (20000, 20001):
        raised, refused, idm = by["raises", seed], by["bad_action", seed], by["idm", seed]
        assert raised["crash"].startswith("RuntimeError: the driver broke (tests/test_soak.py:")
        assert "second line" not in raised["crash"]
        assert raised["crash_time"] == pytest.approx(2.0)   # two decisions of 1 s were driven
        assert refused["crash"].startswith("ValueError: action must be an integer in 0..4")
        assert refused["crash_time"] == pytest.approx(1.0)
        assert idm["crash"] is None and idm["truncated"] and idm["steps"] == 5
    text = soak.report(rows, drivers, plan.seeds, plan.env_cfg, wall=1.0, jobs=jobs)
    crash_column = soak.KINDS.index("crash") + 3
    cells = {line.split("|")[1].strip(): line.split("|")[crash_column + 1].strip()
             for line in text.splitlines() if line.startswith("| ")}
    assert cells == {"driver": "crash", "raises": "2", "bad_action": "2", "idm": "0", "all": "4"}
    assert "- raises, seed 20001: crash: RuntimeError: the driver broke (tests/test_soak.py:" in text
    assert "- bad_action, seed 20000: crash: ValueError: action must be an integer" in text


def test_ctrl_c_stops_the_soak_and_keeps_the_episodes_that_finished():
    plan = _plan("--drivers", "idm", "--laps", "3", *SHORT)
    drivers = [*plan.drivers, soak.Driver("interrupted", DriverThatIsInterrupted)]
    rows, _, interrupted = soak.soak(_with(plan, drivers), jobs=1)
    assert interrupted
    assert [(r["driver"], r["seed"]) for r in rows] == [("idm", 20000)]
    text = soak.report(rows, drivers, plan.seeds, plan.env_cfg, wall=1.0, jobs=1, interrupted=True)
    assert "**Interrupted**: 1 of 6 episodes finished." in text


def test_the_judges_split_of_limit_violations_adds_up_to_the_episode_loops_count(monkeypatch):
    from training.evaluation import judge, rollout

    def strict(config):   # both judges (the episode loop's and the split's) see limits the executor does not keep
        return {**judge.limits_from_config(config), "speed_limit": 12.0, "max_accel": 1.5, "max_jerk": 3.0,
                "smoothed_accel": 1.0, "smoothed_jerk": 0.5}

    monkeypatch.setattr(rollout, "limits_from_config", strict)
    monkeypatch.setattr(soak, "limits_from_config", strict)
    plan = _plan("--drivers", "random", "fsm", "--laps", "2", "--traffic", "medium", "--env-config", "time_limit=15")
    rows, _, _ = soak.soak(plan.tasks, jobs=1)
    for r in rows:
        assert r["crash"] is None
        assert r["per_tick_violations"] == r["speed_violations"] + r["accel_violations"] + r["jerk_violations"]
        assert r["smoothed_violations"] == r["smoothed_accel_violations"] + r["smoothed_jerk_violations"]
        assert r["per_tick_violations"] + r["smoothed_violations"] == r["limit_violations"]
        assert r["speed_violations"] > 0 and r["jerk_violations"] > 0 and r["smoothed_violations"] > 0
        assert set(soak.incidents_of(r)) >= {"per-tick limit", "smoothed limit"}


def test_drivers_are_paired_on_the_seeds_given():
    assert [t.seed for t in _plan("--drivers", "idm", "random", "--laps", "3", "--seeds", "500", *SHORT).tasks] \
        == [500, 500, 501, 501, 502, 502]
    listed = _plan("--drivers", "idm", "--seeds", "5205", "75", "47", *SHORT)
    assert [t.seed for t in listed.tasks] == [5205, 75, 47]
    assert [t.seed for t in _plan("--drivers", "idm", "--laps", "4", "--laps-per-episode", "2", *SHORT).tasks] \
        == [20000, 20001]
    assert _plan("--drivers", "idm", "--laps", "4", "--laps-per-episode", "2", *SHORT).env_cfg["laps"] == 2


@pytest.mark.parametrize("args, message", [
    (["--laps", "0"], "--laps"),
    (["--laps", "3", "--laps-per-episode", "2"], "--laps: 3 laps are not whole episodes"),
    (["--laps-per-episode", "0"], "--laps-per-episode"),
    (["--seeds", "-1"], "--seeds"),
    (["--seeds", "4", "4"], "--seeds: a seed is given twice"),
    (["--seeds", "1", "2", "--laps", "5"], "--laps 5: 2 seeds"),
    (["--jobs", "0"], "--jobs"),
    (["--drivers", "teleport"], "unknown agent 'teleport'"),
    (["--drivers", "ppo"], "ppo needs a model file"),
    (["--drivers", "ppo=missing.zip"], "missing.zip"),
    (["--drivers", "ppo:a=m.zip", "ppo:a=n.zip"], "'a' names several drivers"),
    (["--traffic", "jammed"], "jammed"),
    (["--env-config", "laps=x"], "laps"),
    (["--out", "/proc/soak"], "--out"),
])
def test_bad_arguments_are_refused_in_one_line_before_the_first_lap(args, message, capsys, monkeypatch):
    monkeypatch.setattr(soak, "soak", lambda *a, **k: pytest.fail("the soak started"))
    with pytest.raises(SystemExit) as stop:
        soak.main(["--drivers", "idm", *SHORT, *args])
    err = capsys.readouterr().err
    assert stop.value.code == 2
    assert err.startswith("soak.py: error: ") and err.count("\n") == 1 and message in err, err


def test_an_existing_file_as_out_is_refused_and_a_folder_receives_the_csv_and_the_report(tmp_path, capsys):
    taken = tmp_path / "taken"
    taken.write_text("")
    with pytest.raises(SystemExit) as stop:
        soak.main(["--drivers", "idm", "--laps", "1", *SHORT, "--out", str(taken)])
    assert stop.value.code == 2 and "is not a folder" in capsys.readouterr().err
    out = tmp_path / "soak"
    assert soak.main(["--drivers", "idm", "--laps", "2", *SHORT, "--jobs", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    lines = (out / "laps.csv").read_text(encoding="utf-8").splitlines()
    assert lines[0].startswith("driver,kind,model,scenario,episode,seed,") and len(lines) == 3
    assert (out / "soak.md").read_text(encoding="utf-8") in printed


def test_the_default_drivers_are_the_five_of_the_issue_with_the_shipped_policy():
    kinds = [text.partition("=")[0] for text in soak.DEFAULT_DRIVERS]
    assert kinds == ["fsm", "mobil", "idm", "random", "maskable_ppo"]
    assert set(kinds) <= set(agents.available())
    assert Path(soak.DEFAULT_DRIVERS[-1].partition("=")[2]).is_file()


def test_a_suite_soak_drives_every_scenario_and_the_same_folder_again_resumes_and_appends(tmp_path, capsys):
    out = tmp_path / "soak"
    args = ["--drivers", "idm", "faulty_drivers:faulty:mine", "--scenario", "light", "--scenario", "exit-heavy",
            "--env-config", "time_limit=4", "--jobs", "2", "--out", str(out)]
    assert soak.main([*args, "--laps", "1"]) == 0
    first = [json.loads(line) for line in (out / "laps.jsonl").read_text().splitlines()]
    assert sorted((r["driver"], r["scenario"], r["seed"]) for r in first) == [
        ("idm", "exit-heavy", 20000), ("idm", "light", 20000), ("mine", "exit-heavy", 20000), ("mine", "light", 20000)]
    assert all(r["crash"] is None and r["at_fault_collisions"] == 0 for r in first)
    assert {r["task_success"] is None for r in first if r["scenario"] == "light"} == {True}
    assert {r["task_success"] in (0, 1) for r in first if r["scenario"] == "exit-heavy"} == {True}
    capsys.readouterr()
    assert soak.main([*args, "--laps", "2"]) == 0           # appends seed 20001, drives 20000 not again
    printed = capsys.readouterr()
    assert "4 episodes already in" in printed.err
    rows = [json.loads(line) for line in (out / "laps.jsonl").read_text().splitlines()]
    assert len(rows) == 8 and sorted({r["seed"] for r in rows}) == [20000, 20001]
    assert len((out / "laps.csv").read_text().splitlines()) == 9
    text = (out / "soak.md").read_text()
    assert "2 scenarios (light, exit-heavy)" in text and "| idm in exit-heavy " in text
    assert "at-fault collision" in text and "tasks failed" in text and "Interrupted" not in text
    with pytest.raises(SystemExit) as stop:                   # another soak in the same folder
        soak.main([*args[:2], *args[3:], "--laps", "2"])
    assert stop.value.code == 2 and "holds a soak with other drivers" in capsys.readouterr().err
