"""Bad input refused up front with a message naming it: output folders, videos, models, maps.

Each case checks the message (the option, file or key, and what is allowed) and that no work
was started: the functions that would drive, train or evaluate are replaced by ones that fail.
"""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import agents
import envs  # noqa: F401  (registers HighwayLoop-v0)
from envs.config import ConfigError, env_config
from envs.sim.road import Road, write_udacity_map
from training import cli

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "models" / "maskable_ppo_medium.zip"


def _no_work(*args, **kwargs):
    raise AssertionError("work started before the input was checked")


def _exit_message(argv: list[str], capsys) -> str:
    """Run the CLI; it must exit with status 2 and one line on stderr, which is returned."""
    with pytest.raises(SystemExit) as stop:
        cli.main(argv)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.fixture(scope="module")
def ring(tmp_path_factory) -> Path:
    """A Udacity-format map of an 80 m circle: a lap is about 25 s, so drives are quick."""
    a = np.linspace(0.0, 2 * math.pi, 40, endpoint=False)
    path = tmp_path_factory.mktemp("maps") / "ring.txt"
    write_udacity_map(Road(np.column_stack([80.0 * np.cos(a), 80.0 * np.sin(a)])), path, spacing=10.0)
    return path


class _SpacesOnly(gym.Env):
    """An env with the given spaces and nothing else: enough to build and save a PPO model."""

    def __init__(self, observation_space: spaces.Box) -> None:
        self.observation_space = observation_space
        self.action_space = spaces.Discrete(5)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, True, False, {}


@pytest.fixture(scope="module")
def other_bounds(tmp_path_factory) -> Path:
    """A PPO model whose observations have HighwayLoop-v0's shape and dtype but the bounds [0, 1]."""
    from stable_baselines3 import PPO

    shape = gym.make("HighwayLoop-v0").observation_space.shape
    model = PPO("MlpPolicy", _SpacesOnly(spaces.Box(0.0, 1.0, shape, np.float32)), n_steps=8, batch_size=8,
                device="cpu", seed=0)
    path = tmp_path_factory.mktemp("models") / "unit_box.zip"
    model.save(path)
    return path


# --- output folders, before any work ----------------------------------------------------------

# the command, and the functions that would start its work
COMMANDS = {"evaluate": (["evaluate", "--agents", "idm"], ("resolve_env", "evaluate")),
            "train": (["train", "--timesteps", "64"], ("resolve_config", "train"))}
"""A command's arguments and the functions of its work, stubbed where the command line calls them."""


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize("out, message", [
    ("/proc/x", "--out: cannot create '/proc/x': '/proc' takes no new folder"),
    ("FILE", "--out: '{file}' exists and is not a folder"),
    ("FILE/sub", "--out: cannot create the folder '{file}/sub': '{file}' is a file"),
])
def test_out_is_checked_before_any_work(command, out, message, tmp_path, monkeypatch, capsys):
    argv, work = COMMANDS[command]
    for name in work:
        monkeypatch.setattr(cli, name, _no_work)
    existing = tmp_path / "results.csv"
    existing.write_text("x\n")
    err = _exit_message([*argv, "--out", out.replace("FILE", str(existing))], capsys)
    assert message.format(file=existing) in err


def test_evaluate_api_checks_out_before_loading_models(tmp_path, monkeypatch):
    import training.evaluation.evaluate as ev
    existing = tmp_path / "results.csv"
    existing.write_text("x\n")
    monkeypatch.setattr(ev, "_check_agents", _no_work)
    for out in ("/proc/x", existing):
        with pytest.raises(ConfigError, match="^--out: "):
            ev.evaluate(ev.parse_agents(["idm"], agents.available()), {}, episodes=1, seed=0, out=out)


def test_train_api_checks_out_before_building_envs(monkeypatch):
    import training.train as tr
    cfg = tr.resolve_config("ppo")
    monkeypatch.setattr(tr, "make_vec_env", _no_work)
    with pytest.raises(ConfigError, match="^--out: cannot create '/proc/x'"):
        tr.train(cfg, "/proc/x", progress=False)


# --- drive --video ----------------------------------------------------------------------------

@pytest.mark.parametrize("video, message", [
    ("/proc/lap.gif", "--video: cannot create '/proc/lap.gif': '/proc' takes no new file"),
    ("/no/such/folder/lap.mp4", "--video: the folder of '/no/such/folder/lap.mp4' does not exist"),
    ("DIR.gif", "is a folder; name a file"),
    ("lap.avi", "--video: the file must end in .gif or .mp4"),
])
def test_video_path_is_checked_before_driving(video, message, tmp_path, monkeypatch, capsys):
    import training.evaluation.rollout as rollout
    (tmp_path / "DIR.gif").mkdir()
    monkeypatch.setattr(rollout, "run_episode", _no_work)
    monkeypatch.setattr(gym, "make", _no_work)
    err = _exit_message(["drive", "--video", str(tmp_path / video) if video.startswith("DIR") else video], capsys)
    assert message in err


@pytest.mark.parametrize("suffix, missing", [(".gif", "needs imageio, which is not installed (pip install imageio)"),
                                             (".mp4", "needs imageio, imageio_ffmpeg, which is not installed "
                                                      "(pip install imageio imageio-ffmpeg)")])
def test_a_missing_video_writer_is_named_before_driving(suffix, missing, tmp_path, monkeypatch, capsys):
    import importlib.util

    import training.evaluation.rollout as rollout
    import training.outputs as outputs
    real = importlib.util.find_spec
    monkeypatch.setattr(outputs.importlib.util, "find_spec",
                        lambda name, *a: None if name.startswith("imageio") else real(name, *a))
    monkeypatch.setattr(rollout, "run_episode", _no_work)
    err = _exit_message(["drive", "--video", str(tmp_path / f"lap{suffix}")], capsys)
    assert f"--video: writing {suffix} {missing}" in err


def test_the_video_writers_are_declared_dependencies():
    import tomllib
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    names = {d.split(">")[0].split("=")[0].split("<")[0].strip() for d in deps}
    assert {"imageio", "imageio-ffmpeg"} <= names


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_drive_writes_the_video_it_reports(suffix, ring, tmp_path, capsys):
    path = tmp_path / f"lap{suffix}"
    assert cli.main(["drive", "--agent", "idm", "--map", str(ring), "--vehicles", "2", "--video", str(path)]) == 0
    rows = dict(line.split("  ", 1) for line in capsys.readouterr().out.strip().splitlines())
    reported = int(rows["video"].split("(")[1].split()[0])
    if suffix == ".gif":
        from PIL import Image
        with Image.open(path) as image:
            frames, duration = image.n_frames, image.info["duration"]
        assert duration == 200   # 5 frames per simulated second
    else:
        import imageio_ffmpeg
        frames, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
    assert frames == reported > 100   # a lap of the 80 m ring is over 20 s


# --- drive --agent ppo --model, and the model's spaces --------------------------------------

@pytest.mark.parametrize("argv, message", [
    (["--agent", "ppo"], "--agent ppo needs --model PATH.zip"),
    (["--agent", "maskable_ppo"], "--agent maskable_ppo needs --model PATH.zip"),
    (["--agent", "idm", "--model", str(SHIPPED)], "--model: only --agent ppo or maskable_ppo or dqn or a2c takes a model"),
    (["--agent", "ppo", "--model", "/no/such/model.zip"], "model file '/no/such/model.zip' does not exist"),
])
def test_drive_model_arguments(argv, message, monkeypatch, capsys):
    import training.evaluation.rollout as rollout
    monkeypatch.setattr(rollout, "run_episode", _no_work)
    assert message in _exit_message(["drive", *argv], capsys)


def test_drive_a_trained_policy_from_its_file(ring, capsys):
    argv = ["drive", "--agent", "maskable_ppo", "--model", str(SHIPPED), "--map", str(ring), "--vehicles", "2"]
    assert cli.main(argv) == 0
    rows = {k.strip(): v.strip() for k, v in (line.split("  ", 1) for line in
                                               capsys.readouterr().out.strip().splitlines())}
    assert rows["agent"] == "maskable_ppo (safety filter on)" and rows["laps completed"] == "1 of 1"


def test_drive_refuses_a_model_of_other_bounds_before_driving(other_bounds, ring, monkeypatch, capsys):
    import training.evaluation.rollout as rollout
    monkeypatch.setattr(rollout, "run_episode", _no_work)
    err = _exit_message(["drive", "--agent", "ppo", "--model", str(other_bounds), "--map", str(ring)], capsys)
    assert "the low bound differs at 55 of 55 entries, e.g. entry 0: -1 in the env, 0 in the model" in err


def test_make_checks_the_model_against_the_env_it_is_given(other_bounds):
    env = gym.make("HighwayLoop-v0")
    with pytest.raises(ConfigError, match=r"observations: the low bound differs at 55 of 55 entries"):
        agents.make("ppo", path=other_bounds, env=env)
    agents.make("maskable_ppo", path=SHIPPED, env=env)   # the shipped policy's spaces are the env's


def test_a_model_of_other_bounds_is_refused_at_its_first_observation(other_bounds, ring):
    """Without ``env=``, the agent meets the env at its first observation: an entry outside the
    model's bounds is refused, naming the entry and the bounds."""
    env = gym.make("HighwayLoop-v0", config={"map": str(ring), "vehicles_count": 2})
    agent = agents.make("ppo", path=other_bounds)
    obs, info = env.reset(seed=0)
    agent.reset(0)
    assert obs.min() < 0.0
    with pytest.raises(ConfigError, match=r"observation entry \d+ is -?[\d.e-]+, outside the model's bounds "
                                          r"\[0, 1\] \(\d+ of 55 entries are\)"):
        agent.act(obs, info)


def test_make_names_the_argument_or_algorithm_it_refuses(other_bounds):
    with pytest.raises(ConfigError, match=r"agents\.make\('idm'\): got an unexpected keyword argument 'path'"):
        agents.make("idm", path=str(SHIPPED))
    with pytest.raises(ConfigError, match="holds a ppo model, not a maskable_ppo one"):
        agents.make("maskable_ppo", path=other_bounds)
    with pytest.raises(ConfigError, match="unknown agent 'teleport'; choose one of a2c, dqn, fsm, idm, lookahead, maskable_ppo, mobil"):
        agents.make("teleport")


def test_evaluate_lists_each_model_kind_once():
    from training.evaluation.evaluate import parse_agents
    with pytest.raises(ConfigError) as err:
        parse_agents(["teleport"], agents.available())
    names = str(err.value).split("choose one of ")[1].split(" (")[0].split(", ")
    assert sorted(names) == sorted(set(names)) == ["a2c", "dqn", "fsm", "idm", "lookahead", "maskable_ppo", "mobil",
                                                      "ppo", "random"]


# --- maps and config through the env and the CLI ----------------------------------------------

def test_the_env_takes_a_pathlib_map(ring):
    env = gym.make("HighwayLoop-v0", config={"map": ring, "vehicles_count": 2})
    assert env.unwrapped.road.length == pytest.approx(2 * math.pi * 80.0, rel=2e-3)


@pytest.mark.parametrize("content, message", [
    (bytes(range(256)), ":1: a binary file (a NUL byte)"),
    (b"1 2 3 4\n", ":1: expected 5 columns"),
])
def test_drive_names_a_bad_map_file(content, message, tmp_path, capsys):
    path = tmp_path / "map.csv"
    path.write_bytes(content)
    assert f"{path}{message}" in _exit_message(["drive", "--map", str(path)], capsys)


def test_a_dt_that_would_take_minutes_per_step_is_refused():
    with pytest.raises(ConfigError, match=r"^dt: must be >= decision_period / 10000 = 0\.0001 s"):
        env_config({"dt": 1e-300})
    assert env_config({"dt": 1e-4})["dt"] == 1e-4
