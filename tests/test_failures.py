"""Failures are results: an episode that raises, hangs or loses its worker in the local backend.

The drivers are the user's own (``--agents MODULE:FACTORY``, ``tests/faulty_drivers.py``): idm
except on the seeds their factory's name spells. What is measured is what the run wrote: the
rows of ``episodes.csv``, ``summary.json``'s ``failed`` and ``missing``, the exit status, the
wall time, and the marker files the drivers leave when a fault happened.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from envs.config import ConfigError
from faulty_drivers import marker
from training import cli
from training.evaluation.evaluate import evaluate, load_benchmark, parse_agents, resolve_env
from training.evaluation.local_backend import LocalBackend, hard_deadline

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--env-config", "time_limit=5", "--no-progress", "--no-plots", "--bootstrap-reps", "100"]
QUIET = dict(progress=False, plots=False, echo=False, reps=100)


def _rows(out: Path) -> list[dict]:
    with open(out / "episodes.csv", newline="") as f:
        return list(csv.DictReader(f))


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_a_driver_that_raises_on_one_seed_and_hangs_on_another_costs_those_two_only(tmp_path, capsys, jobs):
    out = tmp_path / "run"
    timeout = 20.0   # generous: a loaded machine's first episode in a new worker loads the kernels
    started = time.perf_counter()
    code = cli.main(["evaluate", "--agents", "faulty_drivers:faulty__raise_3__hang_6:faulty", "--episodes", "10",
                     "--seed", "0", "--jobs", jobs, "--episode-timeout", str(timeout), "--retries", "1",
                     "--out", str(out), *SHORT])
    wall = time.perf_counter() - started
    assert code == 1
    assert [int(r["seed"]) for r in _rows(out)] == [0, 1, 2, 4, 5, 7, 8, 9]
    failed = {f["seed"]: f for f in _summary(out)["failed"]}
    assert sorted(failed) == [3, 6]
    raised, hung = failed[3], failed[6]
    assert raised["agent"] == "faulty" and raised["scenario"] is None and raised["tries"] == 2   # retried once
    assert "RuntimeError: faulty driver: seed 3 always raises" == raised["error"]
    assert "Traceback (most recent call last)" in raised["traceback"] and "faulty_drivers.py" in raised["traceback"]
    assert hung["error"].startswith("EpisodeTimeout") and hung["tries"] == 1                  # not retried
    assert wall < timeout + 60
    summary_md = (out / "summary.md").read_text()
    assert "**Failed** (2 episodes" in summary_md and "faulty, seed 6: EpisodeTimeout" in summary_md
    assert "seed 3" in capsys.readouterr().err


def test_a_worker_killed_with_sigkill_loses_no_other_episode(tmp_path):
    token = uuid.uuid4().hex
    env = resolve_env(load_benchmark(), env_sets=["time_limit=5"])
    clean = parse_agents(["faulty_drivers:faulty:faulty", "idm"], ["idm"])
    killed = parse_agents([f"faulty_drivers:faulty__kill_2__mark_{token}:faulty", "idm"], ["idm"])
    evaluate(clean, env, episodes=4, seed=0, out=tmp_path / "clean", jobs=2, **QUIET)
    data = evaluate(killed, env, episodes=4, seed=0, out=tmp_path / "killed", jobs=2, **QUIET)
    assert marker(token, "kill", 2).exists()                                    # the worker did die
    assert data["failed"] == [] and data["missing"] == [] and data["workers_lost"] == 1
    assert (tmp_path / "killed" / "episodes.csv").read_bytes() == (tmp_path / "clean" / "episodes.csv").read_bytes()
    assert "1 worker process was lost" in (tmp_path / "killed" / "summary.md").read_text()
    marker(token, "kill", 2).unlink()


def test_a_killed_worker_whose_retries_are_spent_is_reported_by_its_seed(tmp_path):
    token = uuid.uuid4().hex
    env = resolve_env(load_benchmark(), env_sets=["time_limit=5"])
    specs = parse_agents([f"faulty_drivers:faulty__kill_1__mark_{token}:faulty"], ["idm"])
    data = evaluate(specs, env, episodes=3, seed=0, out=tmp_path / "out", jobs=2, retries=0, **QUIET)
    assert [f["seed"] for f in data["failed"]] == [1]
    assert data["failed"][0]["error"] == "WorkerLost: the worker process was killed by SIGKILL"
    assert [int(r["seed"]) for r in _rows(tmp_path / "out")] == [0, 2]
    marker(token, "kill", 1).unlink()


def test_an_episode_that_ignores_its_time_limit_is_stopped_by_killing_its_worker(tmp_path):
    env = resolve_env(load_benchmark(), env_sets=["time_limit=5"])
    specs = parse_agents(["faulty_drivers:faulty__stubborn_1:faulty"], ["idm"])
    started = time.perf_counter()
    data = evaluate(specs, env, episodes=3, seed=0, out=tmp_path / "out", jobs=2, episode_timeout=15.0, **QUIET)
    wall = time.perf_counter() - started
    assert [f["seed"] for f in data["failed"]] == [1]
    assert "did not stop; its worker was killed" in data["failed"][0]["error"]
    assert [int(r["seed"]) for r in _rows(tmp_path / "out")] == [0, 2]
    assert hard_deadline(15.0) < wall < hard_deadline(15.0) + 60


@pytest.mark.parametrize("how, code, jobs", [(signal.SIGTERM, 143, "1"), (signal.SIGINT, 130, "2")])
def test_sigterm_and_ctrl_c_keep_every_finished_episode_and_name_the_missing_ones(tmp_path, how, code, jobs):
    token = uuid.uuid4().hex
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests")]))
    proc = subprocess.Popen([sys.executable, "-m", "training.cli", "evaluate", "--agents",
                             f"faulty_drivers:faulty__hang_2__mark_{token}:faulty", "--episodes", "4", "--seed", "0",
                             "--jobs", jobs, "--out", str(out), *SHORT], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 240
        while not marker(token, "hang", 2).exists():
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.2)
        time.sleep(2.0 if jobs == "2" else 0.0)   # the other worker's episodes
        proc.send_signal(how)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
        marker(token, "hang", 2).unlink(missing_ok=True)
    assert proc.returncode == code, err
    data = _summary(out)
    done = [int(r["seed"]) for r in _rows(out)]
    missing = [m["seed"] for m in data["missing"]]
    assert data["interrupted"] is True and 2 in missing and sorted(done + missing) == [0, 1, 2, 3]
    assert {0, 1} <= set(done)
    text = (out / "summary.md").read_text()
    assert "**Interrupted**" in text and f"{len(done)} of 4 episodes finished" in text
    assert f"- faulty: seed{'s' if len(missing) > 1 else ''} {', '.join(map(str, sorted(missing)))}" in text


# --- the user's own driver ------------------------------------------------------------------------

def test_the_documented_example_driver_runs_through_the_cli_in_workers(tmp_path, monkeypatch):
    text = (ROOT / "docs" / "drivers.md").read_text()
    block = text.split("```python\n", 1)[1].split("```", 1)[0]
    assert len(block.strip().splitlines()) <= 30
    (tmp_path / "keep_left.py").write_text(block)
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "run"
    assert cli.main(["evaluate", "--agents", "keep_left:make_driver:keep_left", "idm", "--episodes", "2",
                     "--jobs", "2", "--out", str(out), "--env-config", "time_limit=40", "--no-progress",
                     "--no-plots", "--bootstrap-reps", "100"]) == 0
    rows = _rows(out)
    mine = [r for r in rows if r["agent"] == "keep_left"]
    assert [r["seed"] for r in mine] == ["0", "1"] and {r["kind"] for r in mine} == {"factory"}
    assert all(float(r["mean_speed_mph"]) > 10 for r in mine)


def test_module_factory_entries_parse_beside_the_project_names():
    specs = parse_agents(["idm:twin", "faulty_drivers:faulty", "faulty_drivers:faulty:mine", "fsm"], ["idm", "fsm"])
    assert [(s.kind, s.group, s.factory) for s in specs] == [
        ("idm", "twin", None), ("factory", "faulty_drivers:faulty", "faulty_drivers:faulty"),
        ("factory", "mine", "faulty_drivers:faulty"), ("fsm", "fsm", None)]
    assert specs[1].search_path == str(ROOT / "tests")


@pytest.mark.parametrize("entry, message", [
    ("no_such_module_here:make", "cannot import module 'no_such_module_here' (is its folder on PYTHONPATH?)"),
    ("faulty_drivers:no_such_factory", "module 'faulty_drivers' has no 'no_such_factory'"),
    ("faulty_drivers:NOT_CALLABLE", "'NOT_CALLABLE' in 'faulty_drivers' is not callable"),
    ("faulty_drivers:make_raising", "calling faulty_drivers:make_raising() raised ValueError: this factory cannot"),
    ("faulty_drivers:make_without_act", "returned a _NoAct without act(obs, info)"),
    ("faulty_drivers:make:", "expected MODULE:FACTORY or MODULE:FACTORY:LABEL"),
    ("faulty_drivers:faulty=x.zip", "a MODULE:FACTORY driver takes no model file"),
])
def test_a_bad_module_factory_is_one_line_naming_it_before_any_episode(tmp_path, capsys, entry, message):
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as exit_:
        cli.main(["evaluate", "--agents", entry, "--episodes", "1", "--out", str(out), *SHORT])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and entry.split("=")[0] in err
    assert not out.exists()                                            # nothing ran, nothing written


@pytest.mark.parametrize("value", ["-1", "0", "nan", "soon"])
def test_a_timeout_that_is_not_a_positive_number_is_refused(tmp_path, capsys, value):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["evaluate", "--agents", "idm", "--episode-timeout", value, "--out", str(tmp_path / "x")])
    assert exit_.value.code == 2 and "--episode-timeout" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="--episode-timeout"):
        LocalBackend(timeout=-5)


def test_evaluate_into_an_old_run_folder_keeps_none_of_the_old_runs_files(tmp_path):
    out = tmp_path / "run"
    args = ["evaluate", "--agents", "idm", "--episodes", "1", "--jobs", "1", "--out", str(out),
            "--env-config", "time_limit=5", "--no-progress", "--bootstrap-reps", "100"]
    assert cli.main(args) == 0
    assert (out / "speed.png").is_file() and (out / "traces.npz").is_file()
    (out / "notes.txt").write_text("mine")
    assert cli.main([*args, "--no-plots"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["episodes.csv", "notes.txt", "summary.json", "summary.md"]
