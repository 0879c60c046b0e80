"""Evaluation: every artefact, paired seeds, the statistics on known data, and bad arguments."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from scipy import stats as st

from envs.config import ConfigError, load_yaml, schema_gaps
from training import cli
from training.evaluation.evaluate import (BENCHMARK_SCHEMA, AgentSpec, evaluate, load_benchmark, parse_agents,
                                          resolve_benchmark, resolve_env)
from training.evaluation.stats import iqm, mean_ci, stratified_bootstrap_ci

PNG = b"\x89PNG\r\n\x1a\n"
SHORT = ["--env-config", "time_limit=15"]
ARTEFACTS = ("episodes.csv", "summary.md", "summary.json", "speed.png", "lap_time.png",
             "speed_over_distance.png", "accel_jerk.png", "traces.npz")
WHO = ("agent", "member", "kind")


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_two_episodes_write_every_artefact_on_paired_seeds(tmp_path, capsys):
    out = tmp_path / "bench"
    code = cli.main(["evaluate", "--agents", "idm", "idm:twin", "random", "--episodes", "2", "--seed", "7",
                     "--jobs", "1", "--no-progress", "--out", str(out), *SHORT])
    assert code == 0
    printed = capsys.readouterr().out
    assert "| idm" in printed and "| twin" in printed and "Interquartile mean" in printed
    for name in ARTEFACTS:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
        if name.endswith(".png"):
            assert (out / name).read_bytes()[:8] == PNG, name
    assert (out / "summary.md").read_text() in printed

    rows = _rows(out / "episodes.csv")
    by_agent = {a: [r for r in rows if r["agent"] == a] for a in ("idm", "twin", "random")}
    for a, mine in by_agent.items():
        assert [r["seed"] for r in mine] == ["7", "8"], a          # the same seeds for every agent
    strip = lambda r: {k: v for k, v in r.items() if k not in WHO}  # noqa: E731
    # two agents that act identically give identical rows, episode by episode
    assert [strip(r) for r in by_agent["idm"]] == [strip(r) for r in by_agent["twin"]]
    assert [strip(r) for r in by_agent["idm"]] != [strip(r) for r in by_agent["random"]]
    for col in ("incidents", "collisions", "limit_violations", "off_road", "straddle_incidents", "laps_completed",
                "mean_speed_mph", "lap_time", "lane_changes_per_km", "overtakes", "overrides", "min_ttc", "min_tiv",
                "rms_jerk", "follower_hard_brakes", "task_success", "missed_exits", "time_to_goal", "closure_incidents"):
        assert col in rows[0], col
    # no task here: the task's columns say so, and the summary has no task section
    assert {(r["task_success"], r["missed_exits"], r["time_to_goal"], r["closure_incidents"]) for r in rows} == \
        {("", "0", "", "0")}
    assert "## Task" not in printed

    data = json.loads((out / "summary.json").read_text())
    assert data["config"]["seeds"] == [7, 8] and data["interrupted"] is False
    assert data["task"] == {}                                          # no task, no success rates
    idm = data["groups"]["idm"]["metrics"]
    # idm never changes lane: a constant column, whose interval has zero width
    lc = idm["lane_changes_per_km"]
    assert lc["mean"] == 0 and lc["ci_low"] == lc["ci_high"] == lc["mean"] and lc["n"] == 2
    assert "0.00 ± 0.00" in (out / "summary.md").read_text()
    speeds = [float(r["mean_speed_mph"]) for r in by_agent["random"]]
    rnd = data["groups"]["random"]["metrics"]["mean_speed_mph"]
    assert rnd["mean"] == pytest.approx(np.mean(speeds))
    if speeds[0] != speeds[1]:
        half = st.t.ppf(0.975, 1) * np.std(speeds, ddof=1) / math.sqrt(2)
        assert rnd["ci_high"] - rnd["mean"] == pytest.approx(half)
    with np.load(out / "traces.npz") as tr:
        assert {"idm/distance", "idm/speed_mph", "twin/jerk", "random/accel"} <= set(tr.files)
        assert tr["idm/speed_mph"].max() <= 50.0 and len(tr["idm/distance"]) == len(tr["idm/speed_mph"])


def test_parallel_episodes_match_sequential_ones(tmp_path):
    specs = parse_agents(["idm", "random"], ["idm", "random"])
    env = resolve_env(load_benchmark(), env_sets=["time_limit=8"])
    kw = dict(episodes=2, seed=3, confidence=0.95, reps=200, progress=False, plots=False, echo=False)
    one = evaluate(specs, env, out=tmp_path / "one", jobs=1, **kw)
    two = evaluate(specs, env, out=tmp_path / "two", jobs=2, **kw)
    assert one["episodes"] == two["episodes"]
    assert two["config"]["jobs"] == 2


def test_models_of_one_kind_form_one_group_with_an_iqm(tmp_path):
    import gymnasium as gym
    from stable_baselines3 import PPO

    import envs  # noqa: F401
    paths = []
    env = gym.make("HighwayLoop-v0", config={"time_limit": 8.0})
    for seed in (1, 2):
        model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, seed=seed, device="cpu",
                    policy_kwargs={"net_arch": [8]})
        paths.append(tmp_path / f"m{seed}.zip")
        model.save(paths[-1])
    env.close()
    specs = parse_agents([f"ppo={p}" for p in paths] + ["idm"], ["idm", "ppo"])
    assert [s.group for s in specs] == ["ppo", "ppo", "idm"]
    envcfg = resolve_env(load_benchmark(), env_sets=["time_limit=8"])
    data = evaluate(specs, envcfg, episodes=3, seed=0, out=tmp_path / "out", jobs=1, reps=500,
                    progress=False, plots=False, echo=False)
    ppo = data["groups"]["ppo"]
    assert ppo["members"] == [str(p) for p in paths] and ppo["episodes"] == 6
    assert ppo["metrics"]["mean_speed_mph"]["n"] == 2 and ppo["metrics"]["mean_speed_mph"]["over"] == "runs"
    q = ppo["iqm"]["mean_speed_mph"]
    assert (q["runs"], q["tasks"]) == (2, 3) and q["ci_low"] <= q["iqm"] <= q["ci_high"]
    scores = np.array([[r["mean_speed_mph"] for r in data["episodes"] if r["member"] == str(p)] for p in paths])
    assert q["iqm"] == pytest.approx(iqm(scores))
    assert data["groups"]["idm"]["iqm"]["mean_speed_mph"]["runs"] == 3   # one driver: over its episodes


# --- statistics on known data ---------------------------------------------------------------------

def test_mean_ci_known_values_and_constant_columns():
    mean, low, high, n = mean_ci([1.0, 2.0, 3.0])
    half = st.t.ppf(0.975, 2) * 1.0 / math.sqrt(3)
    assert (mean, n) == (2.0, 3) and low == pytest.approx(2 - half) and high == pytest.approx(2 + half)
    assert mean_ci([4.2] * 5) == (4.2, 4.2, 4.2, 5)
    assert mean_ci([0, 0, None, float("nan")]) == (0.0, 0.0, 0.0, 2)   # missing values are dropped
    m, lo, hi, n = mean_ci([5.0])
    assert m == 5.0 and math.isnan(lo) and math.isnan(hi) and n == 1
    assert math.isnan(mean_ci([])[0])
    x = np.random.default_rng(0).normal(size=40)
    m, lo, hi, _ = mean_ci(x, 0.9)
    ref = st.t.interval(0.9, 39, loc=x.mean(), scale=st.sem(x))
    assert (lo, hi) == pytest.approx(ref)


def test_iqm_matches_the_trimmed_mean():
    assert iqm(np.arange(1, 9)) == pytest.approx(4.5)                # 3, 4, 5, 6
    assert iqm([1, 2, 3]) == pytest.approx(2.0)                      # nothing cut below 4 values
    assert iqm([0, 0, 0, 100]) == pytest.approx(0.0)
    x = np.random.default_rng(1).exponential(size=(7, 9))
    assert iqm(x) == pytest.approx(st.trim_mean(x, 0.25, axis=None))
    assert iqm(x, axis=1) == pytest.approx(st.trim_mean(x, 0.25, axis=1))


def test_stratified_bootstrap_resamples_within_tasks():
    # each task's runs agree: resampling runs within a task changes nothing; pooling would
    scores = np.array([[1.0, 10.0], [1.0, 10.0], [1.0, 10.0]])
    point, low, high = stratified_bootstrap_ci(scores, reps=500)
    assert point == low == high == pytest.approx(5.5)
    assert stratified_bootstrap_ci(np.full((4, 3), 2.5), reps=100) == (2.5, 2.5, 2.5)
    # one task, the mean as the statistic: the percentile interval is close to the normal one
    x = np.random.default_rng(2).normal(size=400)
    p, lo, hi = stratified_bootstrap_ci(x, lambda b: b.mean(axis=(1, 2)), reps=4000, seed=3)
    assert p == pytest.approx(x.mean())
    assert hi - lo == pytest.approx(2 * 1.96 * x.std(ddof=1) / 20, rel=0.1)
    again = stratified_bootstrap_ci(x, lambda b: b.mean(axis=(1, 2)), reps=4000, seed=3)
    assert again == (p, lo, hi)                                       # seeded: reproducible
    with pytest.raises(ValueError):
        stratified_bootstrap_ci([[1.0, np.nan]])


# --- bad arguments ----------------------------------------------------------------------------------

@pytest.mark.parametrize("args, named", [
    (["--agents", "idm", "speedy"], "speedy"),
    (["--agents", "ppo=/no/such/model.zip"], "/no/such/model.zip"),
    (["--agents", "ppo"], "ppo=PATH"),
    (["--agents", "ppo=models/maskable_ppo_medium.zip"], "holds a maskable_ppo model"),  # not under the wrong label
    (["--agents", "idm=x.zip"], "takes no model"),
    (["--agents", "idm", "idm"], "twice"),
    (["--traffic", "gridlock"], "gridlock"),
    (["--episodes", "0"], "--episodes"),
    (["--jobs", "0"], "--jobs"),
    (["--env-config", "time_limt=5"], "time_limt"),
    (["--env-config", "laps=abc"], "laps"),               # before: a ValueError's traceback
])
def test_bad_arguments_give_a_message_and_exit_2(tmp_path, capsys, args, named):
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as exc:
        cli.main(["evaluate", "--out", str(out), "--no-progress", *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert named in err and "Traceback" not in err
    assert not out.exists()


def test_a_bug_keeps_its_traceback(tmp_path, monkeypatch):
    """Only the project's ConfigError becomes a one-line message; any other ValueError is a bug
    and propagates with its traceback."""
    def broken(*args, **kwargs):
        raise ValueError("a bug, not a bad argument")

    monkeypatch.setattr(cli, "evaluate", broken)   # where the command line calls it
    with pytest.raises(ValueError, match="a bug, not a bad argument"):
        cli.main(["evaluate", "--agents", "idm", "--episodes", "1", "--out", str(tmp_path / "o"), *SHORT])


def test_a_corrupt_model_file_is_named(tmp_path, capsys):
    bad = tmp_path / "broken.zip"
    bad.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(SystemExit) as exc:
        cli.main(["evaluate", "--agents", f"ppo={bad}", "--out", str(tmp_path / "o"), *SHORT])
    assert exc.value.code == 2 and "broken.zip" in capsys.readouterr().err


def test_agent_specs():
    specs = parse_agents(["fsm", "idm:twin", "ppo:big=a.zip", "maskable_ppo=b.zip"], ["fsm", "idm", "ppo"])
    assert specs[1] == AgentSpec("idm:twin", "idm", "twin", None)
    assert (specs[2].group, specs[2].path, specs[2].member) == ("big", "a.zip", "a.zip")
    assert (specs[3].kind, specs[3].group) == ("maskable_ppo", "maskable_ppo")


# --- the benchmark config ---------------------------------------------------------------------------

def test_every_benchmark_key_has_a_spec():
    assert schema_gaps(load_yaml("benchmark.yaml"), BENCHMARK_SCHEMA) == ([], [])


@pytest.mark.parametrize("given, message", [
    ({"agent": ["idm"]}, "unknown key 'benchmark.agent'; known keys here: agents, bootstrap_reps"),
    ({"episodes": 0}, "benchmark.episodes: must be an integer >= 1, got 0"),
    ({"seed": -1}, "benchmark.seed: must be an integer >= 0, got -1"),
    ({"traffic": "jammed"}, "benchmark.traffic: must be one of light, medium, heavy, got 'jammed'"),
    ({"jobs": 0}, "benchmark.jobs: must be null or an integer >= 1, got 0"),
    ({"confidence": 95}, r"benchmark.confidence: must be a finite number in \(0, 1\), got 95"),
    ({"bootstrap_reps": 1.5}, "benchmark.bootstrap_reps: must be an integer >= 1, got 1.5"),
    ({"bootstrap_seed": -3}, "benchmark.bootstrap_seed: must be an integer >= 0, got -3"),
    ({"time_limit_per_lap": 0}, "benchmark.time_limit_per_lap: must be a finite number > 0, got 0"),
    ({"agents": "idm"}, "benchmark.agents: must be a non-empty list of --agents entries"),
    ({"agents": []}, "benchmark.agents: must be a non-empty list of --agents entries"),
    ({"env": ["laps"]}, "benchmark.env: must be null or a mapping"),
])
def test_a_bad_benchmark_value_is_refused_naming_the_key(given, message):
    """Before, only unknown keys were refused; each of these values failed later, or not at all."""
    with pytest.raises(ConfigError, match=message):
        resolve_benchmark(given)


def test_a_benchmark_file_is_merged_over_the_defaults(tmp_path):
    path = tmp_path / "bench.yaml"
    path.write_text("episodes: 3\nenv: {laps: 2, traffic: light}\n")
    bench = load_benchmark(str(path))
    assert bench["episodes"] == 3 and bench["env"] == {"laps": 2, "traffic": "light"}   # env taken whole
    assert {k: v for k, v in bench.items() if k not in ("episodes", "env")} == \
        {k: v for k, v in load_yaml("benchmark.yaml").items() if k not in ("episodes", "env")}
    env = resolve_env(bench)
    assert env["laps"] == 2 and env["traffic"] == "light" and env["time_limit"] == 2 * bench["time_limit_per_lap"]
    with pytest.raises(ConfigError, match="benchmark config: cannot read"):
        load_benchmark(str(tmp_path / "missing.yaml"))
    path.write_text("episodes: 0\n")
    with pytest.raises(ConfigError, match="benchmark.episodes: must be an integer >= 1, got 0"):
        load_benchmark(str(path))
