"""Every script in benchmarks/ runs: each with tiny arguments, in its own process, must exit 0 and
print its table, so a benchmark broken by a change to the code it measures fails here."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from training import cli

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"
NUMBER = r"[\d,.]+"

# script -> (tiny arguments, patterns the output must contain: the table's header and one row)
RUNS: dict[str, tuple[list[str], list[str]]] = {
    "cold_start.py": (["--warm-only", "--traffic", "light"],
                      [r"cache\s+import\s+make\s+reset\s+step\s+total\s+cpu", rf"as is\s+{NUMBER}\s+{NUMBER}"]),
    "world_tick.py": (["--ticks", "20", "--warmup", "5", "--presets", "light", "--cars", "20"], [r"µs", rf"\| preset light \| {NUMBER} \| {NUMBER} \|"]),
    "traffic_tick.py": (["--ticks", "20", "--warmup", "5", "--presets", "light", "--cars", "20"], [r"µs/tick", rf"light\s+\d+\s+{NUMBER}\s+{NUMBER}"]),
    "env_steps.py": (["--seconds", "0.2", "--envs", "loop-medium", "highway-fast-20"],
                     [r"\| env \| steps/s \| steps timed \| HighwayLoop-v0 medium ÷ this \|",
                      rf"\| HighwayLoop-v0, medium \(167 cars\), safety filter on \| {NUMBER} \| {NUMBER} \| 1\.0× \|",
                      rf"\| highway-fast-v0, 20 cars \| {NUMBER} \| {NUMBER} \| {NUMBER}× \|"]),
    "candidates.py": (["--repeat", "1", "--seconds", "0.01", "--counts", "60", "--ticks", "50"],
                      [r"mix\s+K\s+ticks\s+feasible", rf"mixed\s+60\s+50\s+\d+%\s+{NUMBER}",
                       r"aggressive\s+60\s+50\s+\d+%", r"all feasible\s+60\s+50\s+100%"]),
    "fingerprint.py": (["--steps", "2", "--seeds", "0", "--drivers", "idm", "--traffic", "light"],
                       [r"idm\s+light\s+seed\s+0\s+[0-9a-f]{16}"]),
    "soak.py": (["--drivers", "idm", "random", "--laps", "1", "--traffic", "light", "--env-config", "time_limit=5",
                 "--jobs", "1"],
                [r"\|\s*driver\s*\|\s*laps\s*\|\s*laps driven\s*\|\s*collision\s*\|\s*at-fault collision\s*\|"
                 r"\s*per-tick limit\s*\|\s*smoothed limit\s*\|\s*off-road\s*\|\s*straddle > 3 s\s*\|\s*closure\s*\|"
                 r"\s*not completed\s*\|\s*crash\s*\|\s*laps with incidents\s*\|\s*tasks failed\s*\|"
                 r"\s*wall \[s\]\s*\|\s*laps/s\s*\|",  # the columns widen with their numbers (a fast machine's laps/s)
                 rf"\| idm\s+\|\s+1 \|\s+0 \|(\s+\d+ \|){{10}}\s+\d+ \|\s+{NUMBER} \|\s+{NUMBER} \|",
                 r"\| random\s+\|\s+1 \|", r"- idm, seed 20000: not completed: 0 of 1 laps, time limit at 5 s",
                 rf"2 laps \(0 driven to the end\) in {NUMBER} s wall over 1 process"]),
    "learning_curves.py": ([], [r"wrote \S+\.png"]),   # run folders and --out added by the test
    # evaluation folders written by the test (_fake_suite): learned is 1, 1 and 1.5 mph faster than the fsm
    "learned_vs_fsm.py": (["on", "--off", "off"],
                          [r"\| scenario \| agent \| laps \| speed − fsm \[mph\] \| above 0 \|",
                           r"\| light \| learned \| 3 \| \+1\.17 \[\+0\.45, \+1\.88\] \| yes \| 0\.67 \(2\.00\) \| 0 \| 33% \(0%\) \|",
                           r"\| learned \| 1 \| \+1\.17 \| \+0\.45 \| 0\.67 \| 0 \| 33\.3% vs 0\.0% \|"]),
    "lookahead_gain.py": (["--scenarios", "light", "--seeds", "0", "--time-limit", "3", "--set", "horizon=5"],
                          [r"\| scenario \| seeds \| fsm \[mph\] \| lookahead \[mph\] \| lookahead − fsm \[mph\] \|",
                           rf"\| light \| 1 \| {NUMBER} \| {NUMBER} \| [+-]{NUMBER} ± nan \|"]),
    "train_steps.py": (["--steps", "64", "--n-envs", "2", "--vec-envs", "split", "dummy", "--set", "n_steps=32",
                        "--set", "batch_size=16", "--set", "n_epochs=1", "--set", "eval_episodes=1",
                        "--env-config", "time_limit=5"],
                       [r"\| run \| vec env \| torch threads \| steps \| wall \[s\] \| steps/s \|",
                        rf"\| highway-loop train: MaskablePPO, HighwayLoop-v0 medium \| SplitVecEnv \| 1 \| 64 \| {NUMBER} \|",
                        rf"\| highway-loop train: MaskablePPO, HighwayLoop-v0 medium \| SequentialVecEnv \| 1 \| 64 \| {NUMBER} \|",
                        rf"\| SB3 PPO, CartPole-v1 \| DummyVecEnv \| 1 \| 64 \| {NUMBER} \|",
                        rf"highway-loop \(SplitVecEnv\) ÷ SB3: {NUMBER} \(target >= 0\.6\)",
                        rf"highway-loop \(SequentialVecEnv\) ÷ SB3: {NUMBER} \(target >= 0\.6\)"]),
    "copy_cost.py": (["--repeat", "5", "--traffic", "light"],
                     [r"\| traffic \| cars \| round trip \| get_state \| set_state \|",
                      rf"\| light \| \d+ \| {NUMBER} \| {NUMBER} \| {NUMBER} \|"]),
    "memory.py": (["--num-envs", "2", "--steps", "2", "--traffic", "light", "--evaluate-episodes", "2", "--jobs", "2",
                   "--drivers", "idm", "--time-limit", "3"],
                  [r"\| traffic \| setup \| processes \| RSS \| over imports \| RSS summed \| PSS summed \|",
                   r"\| worker \| episodes \| after the first \| halfway \| after the last \| most \| last − first \|",
                   rf"\| 1 \| [12] \| {NUMBER} \| {NUMBER} \| {NUMBER} \| {NUMBER} \| [+-]{NUMBER} \([+-]{NUMBER} %\) \|",
                   rf"\| light \| 1 env \| 1 \| {NUMBER} \| -?{NUMBER} \| {NUMBER} \|",
                   rf"\| light \| 2 envs, sync \| 1 \| {NUMBER} \|", rf"\| light \| 2 envs, async \| 3 \| {NUMBER} \|"]),
    "vector_steps.py": (["--seconds", "0.05", "--sync", "2", "--async", "2", "--traffic", "light"],
                        [r"\| setup \| env steps/s \| env steps timed \| µs per env step \| ÷ 1 env \|",
                         rf"\| 1 env, plain loop \| {NUMBER} \| {NUMBER} \| {NUMBER} \| 1\.00× \| — \| — \|",
                         rf"\| sync, 2 envs \| {NUMBER} \| {NUMBER} \| {NUMBER} \| {NUMBER}× \| -?{NUMBER} \| -?{NUMBER}% \|",
                         rf"\| async, 2 envs \| {NUMBER} \|"]),
    "paired_steps.py": ([str(ROOT), "--blocks", "2", "--steps", "2", "--traffic", "light", "--record-trace"],
                        [r"HighwayLoop-v0 light, trace recorded, random behaviours, 2 interleaved blocks of 2 steps",
                         r"\| checkout \| µs per step: median \[quartiles\] \| steps/s at the median \|",
                         rf"\| {re.escape(str(ROOT))} \| {NUMBER} \[{NUMBER}, {NUMBER}\] \| {NUMBER} \|",
                         rf"other ÷ base, µs per step, per block: median {NUMBER} \[{NUMBER}, {NUMBER}\]"]),
    "collision_soak.py": (["soak", "--sample", "1", "--seed", "3"],   # soak: four episodes of random, filter off
                          [r"1 episodes with a collision in", r"random   filter off at fault\s+1",
                           r"cut-ins\s+random\s+seed\s+10003: lateral\s+at fault"]),
    "teacher_cost.py": (["--episodes", "1", "--decisions", "2", "--jobs", "1", "--set", "horizon=3"],
                        [r"\| seed \| scenario \| decisions \| peer ms / decision \| teacher ms / decision \| ratio \|",
                         rf"\| 500 \| [a-z-]+ \| 2 \| {NUMBER} \| {NUMBER} \| {NUMBER} \| {NUMBER} \| {NUMBER} \| (yes|no) \|",
                         rf"all: peer {NUMBER} ms / decision, teacher {NUMBER} ms / decision: {NUMBER}x cheaper"]),
    "udacity_lanes.py": (["--map", str(ROOT / "configs" / "maps" / "bends.txt"), "--laps", "1", "--traffic", "light"],
                         [r"lane 2 centre 10: simulator's d from [\d.]+ to [\d.]+ m", r"'sim_outside': 0, 'sim_straddles': 0"]),
    "serve_latency.py": (["--seconds", "1", "--agents", "idm", "--traffic", "light"],
                         [r"\| driver \| traffic \| telemetries \| planned \| reply p50 \| p99 \| max \|",
                          rf"\| idm \| light \| \d+ \| \d+ \| {NUMBER} \| {NUMBER} \| {NUMBER} \|.* \| 0 \| 0 \|"]),
}


def _scripts() -> list[str]:
    """The runnable scripts (modules they share, like tick_cases.py, have no ``__main__``)."""
    return sorted(p.name for p in BENCHMARKS.glob("*.py") if '__name__ == "__main__"' in p.read_text(encoding="utf-8"))


def test_every_benchmark_script_is_run_here():
    assert _scripts() == sorted(RUNS)


def _fake_run(folder: Path, algo: str) -> Path:
    """A run folder as ``highway-loop train`` leaves it, as far as the plot reads it."""
    folder.mkdir()
    history = [{"timesteps": t, "mean_speed_mph": 40.0 + t / 100, "incidents": 1.0 / (1 + t)} for t in (0, 64, 128)]
    (folder / "metrics.json").write_text(json.dumps({"algo": algo, "eval_history": history}))
    return folder


def _fake_suite(folder: Path, collisions: dict[str, list[int]]) -> None:
    """An evaluation folder as ``highway-loop evaluate --suite`` leaves it, as far as the report reads it."""
    folder.mkdir()
    speeds = {"fsm": [40.0, 41.0, 42.0], "learned": [41.0, 42.0, 43.5]}
    overrides = {"fsm": [2, 2, 2], "learned": [0, 1, 1]}
    lines = ["scenario,agent,seed,traffic,mean_speed_mph,overrides,incidents,collisions,rms_jerk,follower_hard_brakes"]
    for agent in speeds:
        for k in range(3):
            lines.append(f"light,{agent},{31000 + k},light,{speeds[agent][k]},{overrides[agent][k]},0,"
                         f"{collisions[agent][k]},1.0,0")
    (folder / "episodes.csv").write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("script", sorted(RUNS))
def test_benchmark_runs_with_tiny_arguments_and_prints_its_table(script, tmp_path):
    args, patterns = RUNS[script]
    if script == "learning_curves.py":
        out = tmp_path / "curves.png"
        args = [str(_fake_run(tmp_path / "a", "ppo")), str(_fake_run(tmp_path / "b", "maskable_ppo")),
                "--out", str(out)]
    if script == "learned_vs_fsm.py":
        _fake_suite(tmp_path / "on", {"fsm": [0, 0, 0], "learned": [0, 0, 0]})
        _fake_suite(tmp_path / "off", {"fsm": [0, 0, 0], "learned": [0, 2, 0]})
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    if script == "collision_soak.py":  # a soak of its own, with one collision of the random driver in it
        assert cli.main(["evaluate", "--scenario", "cut-ins", "--split", "validation", "--agents", "random",
                         "--episodes", "4", "--no-safety-filter", "--env-config", "time_limit=60", "--jobs", "1",
                         "--no-progress", "--out", str(tmp_path / "soak")]) == 0
    proc = subprocess.run([sys.executable, str(BENCHMARKS / script), *args], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    for pattern in patterns:
        assert re.search(pattern, proc.stdout), f"{script}: no {pattern!r} in\n{proc.stdout}"
    if script == "learning_curves.py":
        assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_learning_curves_stop_at_max_timesteps(tmp_path):
    """``--max-timesteps`` cuts every curve there: the last point printed is the last evaluation
    at or before it (64 of 0, 64, 128), at that evaluation's speed."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, str(BENCHMARKS / "learning_curves.py"), f"a={_fake_run(tmp_path / 'a', 'ppo')}",
                           "--max-timesteps", "100", "--out", str(tmp_path / "c.png")],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert re.search(r"^a: 1 runs, at 64 timesteps 40\.64 mph", proc.stdout, re.M), proc.stdout
    bad = subprocess.run([sys.executable, str(BENCHMARKS / "learning_curves.py"), str(tmp_path / "a"),
                          "--max-timesteps", "-1"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "--max-timesteps must be >= 0" in bad.stderr
