"""``highway-loop train --env highway-fast-v0`` and ``evaluate --env highway-fast-v0``: PPO on
highway-env's own observation and meta-actions, our drivers through the bridge, on paired seeds."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

import agents
from training import cli
from training.bridges.highway_env import make_highway_env
from training.train import resolve_config

PNG = b"\x89PNG\r\n\x1a\n"
TINY = ["--set", "n_steps=64", "--set", "batch_size=32", "--set", "n_epochs=2",
        "--set", "policy_kwargs.net_arch=[16, 16]"]
SHORT = ["--env-config", "duration=8"]
LOOP_PPO_CONFIG = str(Path(__file__).resolve().parents[1] / "configs" / "ppo.yaml")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("hw") / "run"
    code = cli.main(["train", "--env", "highway-fast-v0", "--timesteps", "192", "--n-envs", "1", "--eval-freq", "128",
                     "--eval-episodes", "2", "--checkpoint-freq", "0", "--no-progress", "--out", str(out), *TINY,
                     *SHORT])
    assert code == 0
    return out


def test_train_writes_a_complete_run_folder_and_the_policy_drives_highway_env(run):
    for name in ("config.yaml", "model.zip", "best.zip", "metrics.json", "learning_curve.png"):
        assert (run / name).is_file() and (run / name).stat().st_size > 0, name
    assert (run / "learning_curve.png").read_bytes()[:8] == PNG
    m = json.loads((run / "metrics.json").read_text())
    assert m["env_id"] == "highway-fast-v0" and m["algo"] == "ppo" and m["timesteps"] == 192
    assert m["eval_seeds"] == [10000, 10001]
    assert [h["timesteps"] for h in m["eval_history"]] == [0, 128, 192]
    for h in m["eval_history"]:
        assert 0 < h["mean_speed_mph"] < 80 and 0 <= h["collisions"] <= 1 and np.isfinite(h["reward"])
        assert h["incidents"] == h["collisions"] and "lap_time" not in h
    assert m["best"] in m["eval_history"]

    cfg = yaml.safe_load((run / "config.yaml").read_text())
    assert cfg["env_id"] == "highway-fast-v0" and cfg["env"]["duration"] == 8
    assert cfg["env"]["observation"] == {"type": "Kinematics"}          # highway-env's own observation
    assert resolve_config(config_file=str(run / "config.yaml")) == cfg  # it re-runs as it was

    env = make_highway_env("highway-fast-v0", cfg["env"])
    obs, info = env.reset(seed=3)
    for name in ("model.zip", "best.zip"):
        agent = agents.make("ppo", path=str(run / name))
        agent.check_env(env.observation_space, env.action_space, "highway-fast-v0")
        action = agent.action(obs, info)
        assert 0 <= action < 5 and action == agent.action(obs, info)   # a meta-action, deterministic
    env.step(action)
    env.close()


def test_evaluate_idm_and_the_model_on_paired_seeds(run, tmp_path, capsys):
    out = tmp_path / "bench"
    code = cli.main(["evaluate", "--env", "highway-fast-v0", "--agents", "idm", f"ppo={run / 'best.zip'}",
                     "--episodes", "2", "--seed", "5", "--jobs", "1", "--no-progress", "--bootstrap-reps", "200",
                     "--out", str(out), *SHORT])
    assert code == 0
    printed = capsys.readouterr().out
    assert "highway-fast-v0" in printed and "| idm" in printed and "| ppo" in printed
    for name in ("episodes.csv", "summary.md", "summary.json", "speed.png", "reward.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    for name in ("lap_time.png", "accel_jerk.png", "traces.npz"):
        assert not (out / name).exists(), name                  # highway-env measures no lap, no trace
    md = (out / "summary.md").read_text()
    assert md in printed and "highway-env return" in md and "IQM collisions" in md
    assert "jerk" not in md.split("## Safety")[1] and "lap time" not in md

    with open(out / "episodes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    for who in ("idm", "ppo"):
        mine = [r for r in rows if r["agent"] == who]
        assert [r["seed"] for r in mine] == ["5", "6"], who      # the same seeds for every agent
        assert all(r["env"] == "highway-fast-v0" and 0 < float(r["time"]) <= 8 for r in mine)
    assert "rms_jerk" not in rows[0] and "lap_time" not in rows[0]
    data = json.loads((out / "summary.json").read_text())
    assert data["config"]["env_id"] == "highway-fast-v0" and data["config"]["seeds"] == [5, 6]
    assert set(data["groups"]["ppo"]["iqm"]) == {"mean_speed_mph", "collisions", "reward", "lane_changes"}


def _loop_model(path):
    import gymnasium as gym
    from stable_baselines3 import PPO

    import envs  # noqa: F401
    env = gym.make("HighwayLoop-v0", config={"time_limit": 8.0})
    PPO("MlpPolicy", env, n_steps=64, batch_size=32, device="cpu", policy_kwargs={"net_arch": [8]}).save(path)
    env.close()
    return path


def test_a_model_of_the_other_simulator_is_refused(run, tmp_path, capsys):
    loop = _loop_model(tmp_path / "loop.zip")
    for args, named in (
            (["--env", "highway-fast-v0", "--agents", f"ppo={loop}"], "trained on HighwayLoop-v0"),
            (["--agents", f"ppo={run / 'best.zip'}", "--env-config", "time_limit=8"], "trained on highway-env")):
        with pytest.raises(SystemExit) as exc:
            cli.main(["evaluate", "--episodes", "1", "--no-progress", "--out", str(tmp_path / "never"), *args])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert named in err and "observations" in err and "Traceback" not in err
        assert not (tmp_path / "never").exists()


@pytest.mark.parametrize("command", ["train", "evaluate"])
def test_bad_env_value_exits_2_naming_the_choices(command, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main([command, "--env", "racetrack-v0", "--out", str(tmp_path / "never")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "racetrack-v0" in err and "highway-fast-v0" in err
    assert not (tmp_path / "never").exists()


def test_maskable_ppo_is_refused_on_highway_env(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["train", "--env", "highway-fast-v0", "--algo", "maskable_ppo", "--out", str(tmp_path / "never")])
    assert exc.value.code == 2
    assert "action masks" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        cli.main(["evaluate", "--env", "highway-fast-v0", "--agents", "maskable_ppo=any.zip",
                  "--out", str(tmp_path / "never")])
    assert exc.value.code == 2
    assert "action masks" in capsys.readouterr().err
    assert not (tmp_path / "never").exists()


@pytest.mark.parametrize("args, named", [
    (["evaluate", "--env", "highway-fast-v0", "--traffic", "heavy"], "--traffic"),
    (["evaluate", "--env", "highway-fast-v0", "--env-config", "time_limit=8"], "time_limit"),
    (["train", "--env", "highway-fast-v0", "--env-config", "traffic=heavy"], "traffic"),
    (["train", "--env", "highway-fast-v0", "--config", LOOP_PPO_CONFIG], "HighwayLoop-v0"),
])
def test_options_of_the_other_simulator_are_named(args, named, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main([*args, "--out", str(tmp_path / "never")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert named in err and "Traceback" not in err
    assert not (tmp_path / "never").exists()
