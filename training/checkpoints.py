"""A training run's checkpoints, and what ``highway-loop train --resume RUN_DIR`` restores from them.

Every ``training.checkpoint_freq`` timesteps (and when Ctrl-C or a lost env worker stops the
run) the run folder's ``checkpoints/`` gains, for ``N`` the step count:

==============================  ================================================================
``model_N_steps.zip``           the model: policy, optimizer state, step count (SB3's ``save``)
``replay_buffer_N_steps.pkl``   DQN's replay buffer (the on-policy algorithms have none to keep)
``best_N_steps.zip``            ``best.zip`` as it was then (the best evaluation up to N)
``run_N_steps.json``            the bookkeeping: the evaluation history up to N (the learning
                                curve), the best evaluation, the warm start's report, the wall
                                times, and each training env's random generator state
==============================  ================================================================

``run_N_steps.json`` is written last, by a rename: a checkpoint without it (the run was killed
while saving) is not one, and :func:`latest_checkpoint` skips it.

A resumed run starts from the latest checkpoint: the model and its optimizer, DQN's replay
buffer, the step count (the learner counts on from N to ``training.timesteps``, its schedules
where they were), the learning curve (later evaluations are added to the same history) and the
training envs' generators, so the envs go on to the episodes they would have drawn next instead
of the first ones again. What cannot be restored, and is said when resuming: the episodes that
were under way (the envs start new ones), the steps since the checkpoint (trained again), the
evaluation that was running, and the learner's own random draws (seeded afresh from
``training.seed`` and N, so that two resumes of one checkpoint learn alike).
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from agents.ppo import saved_algorithm, space_difference
from envs.config import ConfigError

FOLDER = "checkpoints"
_STATE = re.compile(r"^run_(\d+)_steps\.json$")


class Checkpoint(NamedTuple):
    """One complete checkpoint of a run folder: its step count and files."""

    timesteps: int
    model: Path
    state: Path
    replay_buffer: Path
    best: Path


def checkpoint_files(run_dir: Path, timesteps: int) -> Checkpoint:
    """The paths of the checkpoint at ``timesteps`` in ``run_dir`` (present or not)."""
    folder = Path(run_dir) / FOLDER
    return Checkpoint(timesteps, folder / f"model_{timesteps}_steps.zip", folder / f"run_{timesteps}_steps.json",
                      folder / f"replay_buffer_{timesteps}_steps.pkl", folder / f"best_{timesteps}_steps.zip")


def complete_checkpoints(run_dir: Path) -> list[Checkpoint]:
    """The run folder's complete checkpoints (model and state both there), oldest first."""
    folder = Path(run_dir) / FOLDER
    if not folder.is_dir():
        return []
    found = []
    for path in folder.iterdir():
        match = _STATE.match(path.name)
        if match:
            ckpt = checkpoint_files(run_dir, int(match.group(1)))
            if ckpt.model.is_file():
                found.append(ckpt)
    return sorted(found)


def latest_checkpoint(run_dir: str | os.PathLike, what: str = "--resume") -> Checkpoint:
    """The last complete checkpoint of the run folder ``run_dir``; ConfigError naming the folder
    when it is not a run folder, or holds no checkpoint to resume from."""
    path = Path(run_dir)
    if not path.is_dir():
        raise ConfigError(f"{what}: {str(path)!r} is not a folder (the run folder of highway-loop train)")
    if not (path / "config.yaml").is_file():
        raise ConfigError(f"{what}: {str(path)!r} is not a run folder of highway-loop train (it has no config.yaml)")
    found = complete_checkpoints(path)
    if not found:
        raise ConfigError(f"{what}: {str(path)!r} holds no checkpoint to resume from (checkpoints/model_N_steps.zip "
                          "with its run_N_steps.json); was it trained with training.checkpoint_freq 0?")
    return found[-1]


def read_state(ckpt: Checkpoint, what: str = "--resume") -> dict:
    """The bookkeeping of ``ckpt`` (its ``run_N_steps.json``); ConfigError naming the file when unreadable."""
    try:
        state = json.loads(ckpt.state.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ConfigError(f"{what}: cannot read {str(ckpt.state)!r} ({type(err).__name__}: {err})") from None
    if not isinstance(state, dict) or state.get("timesteps") != ckpt.timesteps:
        raise ConfigError(f"{what}: {str(ckpt.state)!r} is not the state of the checkpoint at {ckpt.timesteps} steps")
    return state


def env_generators(vec_env: Any) -> list[dict] | None:
    """Each training env's random generator state (``np_random``), or None when the envs cannot
    be asked (a worker process is gone)."""
    try:
        return [rng.bit_generator.state for rng in vec_env.get_attr("np_random")]
    except Exception:  # noqa: BLE001 - a dead worker answers with any of EOFError, BrokenPipeError, WorkerDied...
        return None


def restore_env_generators(vec_env: Any, states: list[dict] | None, seed: int, timesteps: int) -> bool:
    """Give every training env the generator of the checkpoint (True), or, without one, a
    generator seeded from ``seed``, ``timesteps`` and the env's index (False): either way the
    envs' next (unseeded) resets draw new episodes, not the run's first ones again."""
    restored = states is not None and len(states) == vec_env.num_envs
    for i in range(vec_env.num_envs):
        if restored:
            rng = np.random.Generator(getattr(np.random, states[i]["bit_generator"])())
            rng.bit_generator.state = states[i]
        else:
            rng = np.random.Generator(np.random.PCG64([seed, timesteps, i]))
        vec_env.set_attr("np_random", rng, indices=[i])
    return restored


def save_checkpoint(model: Any, run: Any, with_envs: bool = True) -> Checkpoint:
    """Write the checkpoint of ``model`` at its step count, with ``run``'s bookkeeping
    (a :class:`training.train.Run`): model, replay buffer, best, then the state by a rename.
    ``with_envs``: ask the training envs for their generators (only between two steps: a run
    stopped inside a step has a reply of its workers still to come, so it saves none)."""
    ckpt = checkpoint_files(run.out, int(model.num_timesteps))
    ckpt.model.parent.mkdir(parents=True, exist_ok=True)
    model.save(ckpt.model)
    if hasattr(model, "replay_buffer") and model.replay_buffer is not None:
        model.save_replay_buffer(ckpt.replay_buffer)
    if (run.out / "best.zip").is_file() and run.best is not None:
        shutil.copyfile(run.out / "best.zip", ckpt.best)
    generators = env_generators(model.get_env()) if with_envs else None
    state = {**run.bookkeeping(), "timesteps": ckpt.timesteps, "algo": run.cfg["algo"],
             "n_envs": run.cfg["training"]["n_envs"], "env_generators": generators}
    partial = ckpt.state.with_suffix(".json.partial")
    partial.write_text(json.dumps(state) + "\n", encoding="utf-8")
    os.replace(partial, ckpt.state)
    return ckpt


def checkpoint_callback(run: Any, every: int, first: int):
    """The SB3 callback that saves a checkpoint (:func:`save_checkpoint`) at every multiple of
    ``every`` timesteps after ``first`` (the step count it starts from)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Checkpoints(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next_at = (first // every + 1) * every

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_at:
                while self.next_at <= self.num_timesteps:
                    self.next_at += every
                save_checkpoint(self.model, run)
            return True

    return Checkpoints()


def check_resumable(ckpt: Checkpoint, state: dict, cfg: dict, what: str = "--resume") -> None:
    """ConfigError naming the checkpoint unless it is of ``cfg``'s algorithm and number of envs,
    with steps left to train."""
    algo = cfg["algo"]
    found = saved_algorithm(str(ckpt.model), kind=what)
    if found != algo or state.get("algo", algo) != algo:
        raise ConfigError(f"{what}: {str(ckpt.model)!r} holds a {found} model; the run's config asks for {algo} "
                          f"(a run goes on with the algorithm it was trained with)")
    n_envs = cfg["training"]["n_envs"]
    if state.get("n_envs", n_envs) != n_envs:
        raise ConfigError(f"training.n_envs: the checkpoint was trained on {state['n_envs']} envs, not {n_envs}; "
                          "resume with the run's own number")
    if cfg["training"]["timesteps"] <= ckpt.timesteps:
        raise ConfigError(f"training.timesteps: the checkpoint is at {ckpt.timesteps} timesteps already, the run asks "
                          f"for {cfg['training']['timesteps']}; give --timesteps above {ckpt.timesteps} to train on")


def check_observations(model: Any, vec_env: Any, ckpt: Checkpoint, what: str = "--resume") -> None:
    """ConfigError saying what differs unless the checkpoint's model was trained on the
    training envs' observation and action spaces."""
    differs = "; ".join(d for d in (space_difference("observations", model.observation_space, vec_env.observation_space),
                                    space_difference("actions", model.action_space, vec_env.action_space)) if d)
    if differs:
        raise ConfigError(f"{what}: {str(ckpt.model)!r} was trained on another observation than the run's env config "
                          f"gives ({differs}); resume with the env config it was trained with")
