"""The Ray backend and the Ray Tune sweep, on one local Ray instance of 2 CPUs for the module.

``evaluate --backend ray`` writes the same episode table as the local pool for the same seeds
(rule-based drivers and a trained model, one preset and a suite); a task that raises is retried,
and one that keeps raising is reported by its seed, as is one past its time limit (a driver of
one's own, ``tests/faulty_drivers.py``, imported in the workers); a tiny sweep writes its run folders, its
evaluations and a summary computed from them, and resumes; the sweep config is checked before
anything runs; without Ray the error names the extra.
"""

from __future__ import annotations

import csv
import json
import logging
import shlex
import shutil
import sys
import time
import uuid
from pathlib import Path

import pytest
import ray
import yaml

from envs.config import ConfigError, load_yaml, schema_gaps
from envs.scenarios import load_suite
from faulty_drivers import marker
from training import cli
from training.evaluation.evaluate import (evaluate, evaluate_suite, load_benchmark, parse_agents, resolve_env,
                                          run_task, suite_env_configs)
from training.evaluation.ray_backend import EXTRA, RayBackend
from training.evaluation.stats import stratified_bootstrap_ci
from training.sweep import SWEEP_SCHEMA, load_sweep, plan_sweep, resolve_sweep
from training.train import resolve_config


MODEL = str(Path(__file__).resolve().parents[1] / "models" / "maskable_ppo_medium.zip")
QUIET = dict(progress=False, plots=False, echo=False, reps=200)


@pytest.fixture(scope="module", autouse=True)
def ray_instance():
    """One local Ray instance of 2 CPUs for every test here (the backend keeps one it did not start)."""
    ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.WARNING,
             _system_config={"worker_niceness": 0})
    yield
    ray.shutdown()


def _table(path: Path) -> list[dict]:
    with open(path / "episodes.csv", newline="") as f:
        return list(csv.DictReader(f))


# --- evaluate --backend ray ---------------------------------------------------------------------

def test_ray_backend_writes_the_local_backends_episode_table(tmp_path):
    specs = parse_agents(["idm", "random", f"maskable_ppo={MODEL}"], ["idm", "random"])
    env = resolve_env(load_benchmark(), env_sets=["time_limit=8"])
    local = evaluate(specs, env, episodes=2, seed=5, out=tmp_path / "local", jobs=1, **QUIET)
    remote = evaluate(specs, env, episodes=2, seed=5, out=tmp_path / "ray", backend="ray", **QUIET)
    assert (tmp_path / "ray" / "episodes.csv").read_bytes() == (tmp_path / "local" / "episodes.csv").read_bytes()
    rows = _table(tmp_path / "ray")
    assert {r["agent"] for r in rows} == {"idm", "random", "maskable_ppo"} and {r["seed"] for r in rows} == {"5", "6"}
    assert remote["groups"] == local["groups"] and remote["failed"] == []
    assert remote["config"]["backend"] == "ray" and remote["config"]["jobs"] == 2


def test_ray_backend_runs_a_suite_like_the_local_backend(tmp_path):
    suite = load_suite()
    scenarios = suite.select(scenarios=["light", "heavy"])
    env_cfgs = suite_env_configs(load_benchmark(), scenarios, env_sets=["time_limit=6"])
    specs = parse_agents(["idm", "mobil"], ["idm", "mobil"])
    kw = dict(episodes=1, seed=2, **QUIET)
    evaluate_suite(specs, scenarios, env_cfgs, out=tmp_path / "local", jobs=2, **kw)
    data = evaluate_suite(specs, scenarios, env_cfgs, out=tmp_path / "ray", backend="ray", **kw)
    assert (tmp_path / "ray" / "episodes.csv").read_bytes() == (tmp_path / "local" / "episodes.csv").read_bytes()
    assert {r["scenario"] for r in _table(tmp_path / "ray")} == {"light", "heavy"}
    assert data["interrupted"] is False and data["failed"] == []


def test_a_failing_episode_is_retried_then_reported_by_its_seed(tmp_path):
    flaky = tmp_path / "flaky-once"

    def run(task):   # pickled by value into the workers
        seed = task.seed
        if seed == 11:
            raise RuntimeError("this episode always breaks")
        if seed == 10 and not flaky.exists():
            flaky.touch()
            raise RuntimeError("this episode breaks the first time")
        return run_task(task)

    specs = parse_agents(["idm"], ["idm"])
    env = resolve_env(load_benchmark(), env_sets=["time_limit=5"])
    data = evaluate(specs, env, episodes=3, seed=9, out=tmp_path / "out", backend=RayBackend(retries=1, run=run),
                    **QUIET)
    assert flaky.exists()                                            # seed 10 failed once ...
    assert [r["seed"] for r in _table(tmp_path / "out")] == ["9", "10"]   # ... and ran again
    assert len(data["failed"]) == 1
    failed = data["failed"][0]
    assert (failed["seed"], failed["agent"], failed["tries"]) == (11, "idm", 2)
    assert "this episode always breaks" in failed["error"]
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["failed"] == data["failed"]


def test_a_driver_of_ones_own_that_raises_on_one_seed_and_hangs_on_another_costs_those_two_on_ray(tmp_path):
    specs = parse_agents(["faulty_drivers:faulty__raise_3__hang_6:faulty"], ["idm"])  # tests/faulty_drivers.py
    env = resolve_env(load_benchmark(), env_sets=["time_limit=5"])
    timeout = 20.0
    started = time.perf_counter()
    data = evaluate(specs, env, episodes=10, seed=0, out=tmp_path / "out", backend="ray", retries=1,
                    episode_timeout=timeout, **QUIET)
    assert time.perf_counter() - started < timeout + 60
    assert [int(r["seed"]) for r in _table(tmp_path / "out")] == [0, 1, 2, 4, 5, 7, 8, 9]
    failed = {f["seed"]: f for f in data["failed"]}
    assert sorted(failed) == [3, 6]
    assert failed[3]["error"] == "RuntimeError: faulty driver: seed 3 always raises" and failed[3]["tries"] == 2
    assert "faulty_drivers.py" in failed[3]["traceback"]
    assert failed[6]["error"].startswith("EpisodeTimeout") and failed[6]["tries"] == 1


def test_a_ray_worker_killed_with_sigkill_loses_no_other_episode(tmp_path):
    token = uuid.uuid4().hex
    env = resolve_env(load_benchmark(), env_sets=["time_limit=5"])
    clean = parse_agents(["faulty_drivers:faulty:faulty"], ["idm"])
    killed = parse_agents([f"faulty_drivers:faulty__kill_1__mark_{token}:faulty"], ["idm"])
    evaluate(clean, env, episodes=3, seed=0, out=tmp_path / "clean", jobs=1, **QUIET)
    data = evaluate(killed, env, episodes=3, seed=0, out=tmp_path / "ray", backend="ray", **QUIET)
    assert marker(token, "kill", 1).exists()                                    # the worker did die ...
    assert data["failed"] == [] and data["missing"] == []                        # ... and its episode ran again
    assert (tmp_path / "ray" / "episodes.csv").read_bytes() == (tmp_path / "clean" / "episodes.csv").read_bytes()
    marker(token, "kill", 1).unlink()


def test_ctrl_c_keeps_the_episodes_that_finished(tmp_path, monkeypatch):
    real_wait, waits = ray.wait, []

    def wait(refs, **kw):   # Ctrl-C while waiting for the second episode
        waits.append(len(refs))
        if len(waits) == 2:
            raise KeyboardInterrupt
        return real_wait(refs, **kw)

    monkeypatch.setattr(ray, "wait", wait)
    specs = parse_agents(["idm"], ["idm"])
    env = resolve_env(load_benchmark(), env_sets=["time_limit=5"])
    data = evaluate(specs, env, episodes=4, seed=0, out=tmp_path / "out", backend="ray", **QUIET)
    rows = _table(tmp_path / "out")
    assert data["interrupted"] is True and waits == [4, 3]
    assert len(rows) == 1 and rows[0]["seed"] in {"0", "1", "2", "3"}
    missing = sorted(m["seed"] for m in data["missing"])                 # the three not run, by seed
    assert missing == sorted({0, 1, 2, 3} - {int(rows[0]["seed"])})
    assert "**Interrupted**: 1 of 4 episodes finished" in (tmp_path / "out" / "summary.md").read_text()
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["interrupted"] is True


def test_the_cli_refuses_jobs_with_ray_and_an_address_without_it(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["evaluate", "--agents", "idm", "--backend", "ray", "--jobs", "2", "--out", str(tmp_path / "x")])
    assert stop.value.code == 2 and "--jobs" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:
        cli.main(["evaluate", "--agents", "idm", "--address", "auto", "--out", str(tmp_path / "y")])
    assert stop.value.code == 2 and "--backend ray" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:   # nothing listens on port 1: refused at once, not after Ray's retries
        cli.main(["evaluate", "--agents", "idm", "--backend", "ray", "--address", "127.0.0.1:1",
                  "--out", str(tmp_path / "z")])
    assert stop.value.code == 2 and "no Ray cluster answers" in capsys.readouterr().err


def test_without_ray_the_error_names_the_extra(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)    # `import ray` raises ImportError
    for argv in (["evaluate", "--agents", "idm", "--episodes", "1", "--backend", "ray", "--out", str(tmp_path / "e")],
                 ["sweep", "--out", str(tmp_path / "s")]):
        with pytest.raises(SystemExit) as stop:
            cli.main(argv)
        assert stop.value.code == 2
        assert EXTRA in capsys.readouterr().err
    assert not (tmp_path / "e").exists() and not (tmp_path / "s").exists()


# --- the sweep ------------------------------------------------------------------------------------

TINY = {
    "name": "tiny",
    "grid": {"algo": ["ppo"], "seed": [0, 1]},
    "training": {"timesteps": 128, "n_envs": 1, "eval_freq": 0, "checkpoint_freq": 0},
    "hyperparameters": {"n_steps": 64, "batch_size": 32, "n_epochs": 1},
    "env": {"time_limit": 10},
    "evaluation": {"scenarios": ["light", "medium"], "agents": ["idm"], "episodes": 1, "env": {"time_limit": 8},
                   "bootstrap_reps": 200},
}


def test_a_tiny_sweep_writes_its_runs_evaluations_and_summary_and_resumes(tmp_path, capsys):
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY))
    out = tmp_path / "sweep"
    assert cli.main(["sweep", "--config", str(config), "--out", str(out)]) == 0
    trials = ["ppo-c00-s0", "ppo-c00-s1"]
    for name in trials:
        run = out / "runs" / name
        assert {"config.yaml", "model.zip", "best.zip", "metrics.json"} <= {p.name for p in run.iterdir()}
        assert json.loads((run / "metrics.json").read_text())["timesteps"] >= 128
        saved = yaml.safe_load((run / "config.yaml").read_text().split("\n", 1)[1])
        assert saved["training"]["seed"] == int(name[-1]) and saved["env"]["time_limit"] == 10
        assert {r["scenario"] for r in _table(out / "evals" / name)} == {"light", "medium"}
    # the summary's IQM is the one of the (seeds x scenarios) matrix of the evaluations' episodes
    speed = {}
    for name in trials:
        for r in _table(out / "evals" / name):
            if r["agent"] == "model":
                speed[(name, r["scenario"])] = float(r["mean_speed_mph"])
    matrix = [[speed[(n, sc)] for sc in ("light", "medium")] for n in trials]
    point, low, high = stratified_bootstrap_ci(matrix, reps=200, confidence=0.95, seed=0)
    data = json.loads((out / "summary.json").read_text())
    got = data["configurations"]["ppo"]["metrics"]["mean_speed_mph"]
    assert got["iqm"] == pytest.approx(point) and (got["ci_low"], got["ci_high"]) == pytest.approx((low, high))
    assert got["runs"] == 2 and got["tasks"] == 2 and data["missing"] == []
    assert len(list(csv.DictReader(open(out / "summary.csv")))) == 4
    assert "| ppo | 2 |" in (out / "summary.md").read_text()
    assert data["trials"]["ppo-c00-s1"]["command"].startswith("highway-loop train --algo ppo --seed 1")

    # again: resumed, nothing trained again; without Tune's state, the finished runs are skipped
    stamps = {n: (out / "runs" / n / "model.zip").stat().st_mtime_ns for n in trials}
    capsys.readouterr()
    assert cli.main(["sweep", "--config", str(config), "--out", str(out)]) == 0
    assert "resuming" in capsys.readouterr().err
    shutil.rmtree(out / "tune")
    assert cli.main(["sweep", "--config", str(config), "--out", str(out)]) == 0
    assert {n: (out / "runs" / n / "model.zip").stat().st_mtime_ns for n in trials} == stamps
    assert json.loads((out / "summary.json").read_text())["configurations"] == data["configurations"]

    # another config into the same folder is refused before anything runs
    config.write_text(yaml.safe_dump({**TINY, "grid": {"algo": ["ppo"], "seed": [0, 2]}}))
    with pytest.raises(SystemExit) as stop:
        cli.main(["sweep", "--config", str(config), "--out", str(out)])
    assert stop.value.code == 2 and "holds another sweep" in capsys.readouterr().err


def test_the_shipped_sweep_config_is_complete_and_plans(tmp_path):
    assert schema_gaps(load_yaml("sweep.yaml"), SWEEP_SCHEMA) == ([], [])
    sweep = load_sweep()
    plan = plan_sweep(sweep, tmp_path / "plan")
    assert len(plan.trials) == len(sweep["grid"]["algo"]) * len(sweep["grid"]["seed"])
    assert not (tmp_path / "plan").exists()     # planning writes nothing


def test_each_trial_is_the_train_command_it_records(tmp_path):
    grid = {"algo": ["ppo"], "seed": [3], "scenario": [None, "heavy"], "hyperparameters": {"gamma": [0.9]},
            "env": {"time_limit": [20.0, 40.0]}}
    plan = plan_sweep(resolve_sweep({**TINY, "grid": grid}), tmp_path / "plan")
    assert len(plan.trials) == 4 and len({t.config for t in plan.trials.values()}) == 4
    parser = cli.build_parser()
    for trial in plan.trials.values():
        args = parser.parse_args(shlex.split(trial.command)[1:])
        again = resolve_config(args.algo, args.config, sets=args.sets, env_sets=args.env_sets,
                               training={"seed": args.seed})
        assert again == trial.cfg, trial.name
        assert trial.cfg["hyperparameters"]["gamma"] == 0.9 and trial.cfg["training"]["seed"] == 3
        assert trial.cfg["env"]["time_limit"] == trial.values["env"]["time_limit"]
    heavy = resolve_config("ppo", env_sets=["traffic=heavy"])["env"]["traffic"]
    for trial in plan.trials.values():
        assert (trial.cfg["env"]["traffic"] == heavy) == (trial.values["scenario"] == "heavy"), trial.name


@pytest.mark.parametrize("change, named", [
    ({"grid": {"algos": ["ppo"]}}, "sweep.grid.algos"),
    ({"grid": {"algo": ["sac"]}}, "sweep.grid.algo"),
    ({"grid": {"seed": [0, 0]}}, "sweep.grid.seed"),
    ({"grid": {"scenario": ["nowhere"]}}, "sweep.grid.scenario"),
    ({"grid": {"hyperparameters": {"learning_rate": 0.1}}}, "sweep.grid.hyperparameters"),
    ({"evaluation": {"episodes": 0}}, "sweep.evaluation.episodes"),
    ({"evaluation": {"scenarios": ["nowhere"]}}, "sweep.evaluation.scenarios"),
    ({"evaluation": {"model": "worst"}}, "sweep.evaluation.model"),
    ({"resources": {"gpus": 1}}, "sweep.resources.gpus"),
    ({"name": "a/b"}, "sweep.name"),
])
def test_a_bad_sweep_config_names_the_key(change, named):
    with pytest.raises(ConfigError, match=named.replace(".", r"\.")):
        resolve_sweep(change)


def test_a_bad_trial_config_is_named_before_anything_runs(tmp_path, capsys):
    sweep = resolve_sweep({**TINY, "grid": {"algo": ["ppo"], "seed": [0],
                                            "hyperparameters": {"learning_rate": [1e-3, -1.0]}}})
    with pytest.raises(ConfigError, match=r"ppo-c01-s0 .*hyperparameters\.learning_rate"):
        plan_sweep(sweep, tmp_path / "x")
    with pytest.raises(ConfigError, match=r"sweep\.evaluation\.agents"):
        plan_sweep(resolve_sweep({"evaluation": {"agents": ["nobody"]}}), tmp_path / "x")
    with pytest.raises(ConfigError, match=r"sweep\.evaluation\.agents: .*without act\(obs, info\)"):
        plan_sweep(resolve_sweep({"evaluation": {"agents": ["faulty_drivers:make_without_act"]}}), tmp_path / "x")
    assert plan_sweep(resolve_sweep({"evaluation": {"agents": ["faulty_drivers:faulty:mine"]}}),
                      tmp_path / "x").eval_agents == ["faulty_drivers:faulty:mine"]   # a driver of one's own
    config = tmp_path / "bad.yaml"
    config.write_text(yaml.safe_dump({**TINY, "training": {"n_envs": 0}}))
    with pytest.raises(SystemExit) as stop:
        cli.main(["sweep", "--config", str(config), "--out", str(tmp_path / "never")])
    assert stop.value.code == 2 and "training.n_envs" in capsys.readouterr().err
    assert not (tmp_path / "never").exists()
