"""``highway-loop train --resume RUN_DIR``: a run stopped by a kill goes on from its last checkpoint
(step count, learning curve, optimizer, env generators), bad folders are refused by name before
any env steps, ``--overwrite`` keeps checkpoints, and a lost env worker ends the run in one line
with the model saved."""

from __future__ import annotations

import json
import os
import shutil
import signal

import numpy as np
import pytest
from stable_baselines3.common.callbacks import BaseCallback

from envs.config import ConfigError
from training import cli
from training.checkpoints import check_resumable, complete_checkpoints, latest_checkpoint, read_state
from training.train import TrainingStopped, prepare_out, resolve_config, resume, train

TINY = ["n_steps=64", "batch_size=32", "n_epochs=2", "policy_kwargs.net_arch=[16, 16]"]
SHORT_ENV = ["time_limit=12"]


class Killed(BaseException):
    """Stands for a SIGKILL: nothing after it is saved (not an Exception, so no handler catches it)."""


class KillAt(BaseCallback):
    def __init__(self, timesteps: int) -> None:
        super().__init__()
        self.at = timesteps

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.at:
            raise Killed()
        return True


def _cfg(algo: str = "ppo", sets=(), env_sets=(), **training) -> dict:
    base = {"timesteps": 256, "n_envs": 1, "eval_freq": 128, "eval_episodes": 1, "checkpoint_freq": 64}
    return resolve_config(algo, sets=[*TINY, *sets], env_sets=[*SHORT_ENV, *env_sets],
                          training={**base, **training})


@pytest.fixture(scope="module")
def killed_run(tmp_path_factory):
    """A 256-step run killed at 160 steps: checkpoints at 64 and 128, no model.zip."""
    out = tmp_path_factory.mktemp("killed") / "run"
    with pytest.raises(Killed):
        train(_cfg(), out, progress=False, extra_callbacks=[KillAt(160)])
    assert not (out / "model.zip").exists()
    return out


def _params(path) -> list[np.ndarray]:
    from stable_baselines3 import PPO
    model = PPO.load(path, device="cpu")
    return [p.detach().numpy().copy() for p in model.policy.parameters()]


def test_a_killed_run_resumes_to_the_full_step_count_with_its_learning_curve(killed_run, tmp_path):
    run, twin = tmp_path / "run", tmp_path / "twin"
    shutil.copytree(killed_run, run)
    shutil.copytree(killed_run, twin)
    killed_run = run
    ckpt = latest_checkpoint(killed_run)
    assert ckpt.timesteps == 128
    at_kill = read_state(ckpt)
    assert at_kill["env_generators"] is not None and len(at_kill["env_generators"]) == 1

    metrics = resume(killed_run, resolve_config(config_file=str(killed_run / "config.yaml")), progress=False)
    assert metrics["timesteps"] == 256 and metrics["timesteps_requested"] == 256
    assert metrics["resumes"][0]["from_timesteps"] == 128
    history = [h["timesteps"] for h in metrics["eval_history"]]
    assert history == [0, 128, 256]                                   # continued, not restarted at 0
    assert metrics["eval_history"][:len(at_kill["eval_history"])] == at_kill["eval_history"]
    assert [c.timesteps for c in complete_checkpoints(killed_run)] == [64, 128, 192, 256]
    assert (killed_run / "model.zip").is_file() and (killed_run / "learning_curve.png").is_file()
    from stable_baselines3 import PPO
    model = PPO.load(killed_run / "model.zip", device="cpu")
    assert model.num_timesteps == 256
    # the optimizer came with the checkpoint: its step counts go on from the checkpoint's
    before = PPO.load(ckpt.model, device="cpu").policy.optimizer.state_dict()["state"]
    after = model.policy.optimizer.state_dict()["state"]
    assert after[0]["step"] > before[0]["step"] > 0

    # resuming the same checkpoint again learns the same policy
    resume(twin, resolve_config(config_file=str(twin / "config.yaml")), progress=False)
    for a, b in zip(_params(killed_run / "model.zip"), _params(twin / "model.zip"), strict=True):
        assert np.array_equal(a, b)


def test_the_envs_go_on_to_new_episodes_after_a_resume(killed_run):
    """The checkpoint's generator is where the env was, not where a seeded reset would put it."""
    from training.checkpoints import restore_env_generators
    from training.train import make_vec_env

    state = read_state(latest_checkpoint(killed_run))
    cfg = resolve_config(config_file=str(killed_run / "config.yaml"))
    fresh = make_vec_env(cfg["env"], 1, cfg["env_id"], vec_env="dummy")
    fresh.seed(cfg["training"]["seed"])
    first_episode = fresh.reset()
    resumed = make_vec_env(cfg["env"], 1, cfg["env_id"], vec_env="dummy")
    assert restore_env_generators(resumed, state["env_generators"], 0, 128)
    assert resumed.get_attr("np_random")[0].bit_generator.state == state["env_generators"][0]
    assert not np.array_equal(resumed.reset(), first_episode)
    fresh.close()
    resumed.close()


def _refused(argv, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    return err


def test_resume_refuses_what_is_not_a_run(tmp_path, capsys):
    assert "is not a folder" in _refused(["train", "--resume", str(tmp_path / "none")], capsys)
    assert "is not a run folder" in _refused(["train", "--resume", str(tmp_path)], capsys)
    out = tmp_path / "no_checkpoints"
    train(_cfg(timesteps=64, eval_freq=0, checkpoint_freq=0), out, progress=False)
    assert "holds no checkpoint" in _refused(["train", "--resume", str(out)], capsys)


def test_resume_refuses_another_algorithm_observation_or_step_count(killed_run, capsys):
    run = str(killed_run)
    before = sorted(p.name for p in (killed_run / "checkpoints").iterdir())
    assert "--algo a2c but" in _refused(["train", "--resume", run, "--algo", "a2c"], capsys)
    err = _refused(["train", "--resume", run, "--env-config", "observation.type=kinematics"], capsys)
    assert "was trained on another observation" in err and "shape" in err
    assert "training.timesteps: the checkpoint is at" in _refused(["train", "--resume", run, "--timesteps", "100"],
                                                                 capsys)
    assert "training.n_envs: the checkpoint was trained on 1 envs" in _refused(
        ["train", "--resume", run, "--n-envs", "2", "--set", "training.vec_env=dummy"], capsys)
    assert "--out: --resume goes on in the run's own folder" in _refused(
        ["train", "--resume", run, "--out", run], capsys)
    ckpt = latest_checkpoint(killed_run)
    with pytest.raises(ConfigError, match="holds a ppo model; the run's config asks for a2c"):
        check_resumable(ckpt, read_state(ckpt), {**_cfg(), "algo": "a2c"})
    assert sorted(p.name for p in (killed_run / "checkpoints").iterdir()) == before   # nothing ran


def test_overwrite_keeps_the_checkpoints_of_a_run(killed_run, tmp_path, capsys):
    copy = tmp_path / "run"
    shutil.copytree(killed_run, copy)
    err = _refused(["train", "--timesteps", "64", "--out", str(copy), "--overwrite"], capsys)
    assert "holds checkpoints of a run" in err and f"--resume {copy}" in err
    assert len(complete_checkpoints(copy)) == len(complete_checkpoints(killed_run))
    with pytest.raises(ConfigError, match="holds checkpoints of a run"):
        prepare_out(copy, overwrite=True, keep_checkpoints=True)
    prepare_out(copy, overwrite=True)       # the API's (a sweep re-trains an unfinished trial): all of it goes
    assert complete_checkpoints(copy) == [] and not (copy / "config.yaml").exists()


class KillWorkerAt(BaseCallback):
    def __init__(self, timesteps: int) -> None:
        super().__init__()
        self.at = timesteps

    def _on_step(self) -> bool:
        if self.num_timesteps == self.at:
            os.kill(self.model.get_env().processes[0].pid, signal.SIGKILL)
        return True


def test_a_killed_env_worker_ends_train_in_one_line_with_the_model_saved(tmp_path):
    out = tmp_path / "run"
    cfg = _cfg(sets=["training.vec_env=split"], timesteps=512, n_envs=2, eval_freq=0)
    with pytest.raises(TrainingStopped) as exc:
        train(cfg, out, progress=False, extra_callbacks=[KillWorkerAt(96)])
    message = str(exc.value)
    assert "\n" not in message and "env worker process was lost" in message and "exit code -9" in message
    assert f"--resume {out}" in message
    assert (out / "model.zip").is_file() and json.loads((out / "metrics.json").read_text())["interrupted"]
    # the last checkpoint is the one written when the worker was lost; it resumes
    ckpt = latest_checkpoint(out)
    assert ckpt.timesteps >= 96 and read_state(ckpt)["env_generators"] is None
    resumed = resume(out, {**cfg, "training": {**cfg["training"], "vec_env": "dummy", "timesteps": ckpt.timesteps + 64}},
                     progress=False)
    assert resumed["timesteps"] >= ckpt.timesteps + 64



def _children(pid: int) -> list[int]:
    kids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat", encoding="ascii") as stat:
                    if int(stat.read().rsplit(")", 1)[1].split()[1]) == pid:
                        kids.append(int(entry))
            except (OSError, ValueError, IndexError):
                pass
    return kids


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads the process tree from /proc")
def test_kill_9_of_the_trainer_then_resume_through_the_command_line(tmp_path):
    """A real SIGKILL of ``highway-loop train`` (split envs, evaluations in their own process): its
    helper processes end with it, and ``--resume`` reaches the full step count from the checkpoint."""
    import subprocess
    import sys
    import time

    from training.processes import process_alive

    out = tmp_path / "run"
    argv = [sys.executable, "-m", "training.cli", "train", "--algo", "ppo", "--timesteps", "384", "--n-envs", "2",
            "--eval-freq", "128", "--eval-episodes", "1", "--checkpoint-freq", "64", "--no-progress",
            *[a for s in TINY for a in ("--set", s)], "--env-config", "time_limit=12", "--out", str(out)]
    trainer = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300
        while not (out / "checkpoints" / "run_128_steps.json").is_file():
            assert trainer.poll() is None and time.monotonic() < deadline, "the run ended before its checkpoint"
            time.sleep(0.2)
        helpers = [p for kid in _children(trainer.pid) for p in [kid, *_children(kid)]]
    finally:
        trainer.kill()
        trainer.wait()
    assert helpers
    deadline = time.monotonic() + 15
    while any(process_alive(p) for p in helpers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not [p for p in helpers if process_alive(p)], "helper processes outlived the killed trainer"

    last = latest_checkpoint(out)
    assert last.timesteps >= 128 and not (out / "model.zip").exists()
    done = subprocess.run([sys.executable, "-m", "training.cli", "train", "--resume", str(out), "--no-progress"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert f"from model_{last.timesteps}_steps.zip at {last.timesteps} of 384 timesteps" in done.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    rollout = 64 * 2  # n_steps x n_envs: PPO stops at the end of the update that passes the target; a
    # checkpoint taken mid-rollout resumes into whole rollouts, so it may end one short rollout later
    assert 384 <= metrics["timesteps"] < 384 + rollout and metrics["resumes"][0]["from_timesteps"] == last.timesteps
    curve = [h["timesteps"] for h in metrics["eval_history"]]
    kept = [h["timesteps"] for h in read_state(last)["eval_history"]]
    assert curve[:len(kept)] == kept and curve[0] == 0 and curve[-1] == metrics["timesteps"] and curve == sorted(set(curve))


def test_a_dqn_run_resumes_with_its_replay_buffer(tmp_path):
    from stable_baselines3 import DQN

    out = tmp_path / "run"
    cfg = resolve_config("dqn", sets=["buffer_size=1000", "learning_starts=16", "batch_size=16",
                                      "policy_kwargs.net_arch=[16, 16]"], env_sets=SHORT_ENV,
                         training={"timesteps": 192, "n_envs": 1, "eval_freq": 0, "checkpoint_freq": 64})
    with pytest.raises(Killed):
        train(cfg, out, progress=False, extra_callbacks=[KillAt(100)])
    ckpt = latest_checkpoint(out)
    assert ckpt.timesteps == 64 and ckpt.replay_buffer.is_file()

    class BufferAtStart(BaseCallback):
        def _on_training_start(self) -> None:
            self.size, self.exploration = self.model.replay_buffer.size(), self.model.exploration_rate

        def _on_step(self) -> bool:
            return True

    seen = BufferAtStart()
    metrics = resume(out, cfg, progress=False, extra_callbacks=[seen])
    # the checkpoint's transitions, not an empty buffer: SB3 calls back at step 64 before it stores that step's
    assert seen.size == 63
    assert metrics["timesteps"] == 192 and DQN.load(out / "model.zip").num_timesteps == 192


def test_the_command_line_reports_a_lost_worker_in_one_line_with_exit_code_1(tmp_path, monkeypatch, capsys):
    def lost(cfg, out, **kwargs):
        raise TrainingStopped(f"an env worker process was lost at 96 timesteps (exit code -9); saved {out}/model.zip")

    monkeypatch.setattr(cli, "train", lost)
    code = cli.main(["train", "--timesteps", "64", "--out", str(tmp_path / "run"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 1 and err.count("\n") == 1
    assert err.startswith("highway-loop train: error: an env worker process was lost at 96 timesteps")
