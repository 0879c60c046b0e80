"""What the training envs hand the learner: the action masks read from their infos, and infos
cut down to what the learner reads.

MaskablePPO asks its vector env for ``env_method("action_masks")`` before every step; over a
SubprocVecEnv that is one more round trip to every worker process per step (as costly as the
step's own under load: each wakes a process). HighwayLoop-v0 already returns the mask of every
observation in ``info["action_mask"]`` (of ``reset`` and of ``step``), so
:class:`ActionMasksFromInfo` keeps the masks of the latest observations and answers that call
from them: the same masks, with no message to the workers.

The env's ``info`` is made for evaluation and for the rule-based drivers: the whole scene, the
behaviours, the step's measurements. The learner reads only the mask (and SB3 its own episode
and time-limit keys), but it pays for the rest on every step: a DummyVecEnv deep-copies every
info (about 0.4 ms for this one, as long as the env's step takes), a SubprocVecEnv pickles it
through a pipe. :class:`TrainingInfo` keeps :data:`TRAINING_INFO_KEYS` only, in a fresh dict
every step, so :class:`SequentialVecEnv` (the ``dummy`` kind) copies the infos dict by dict
instead of deep-copying them.

:class:`ThreadVecEnv` steps the envs of one process at the same time, one per thread. The env's
compiled kernels (the world's ticks, the plan) release the GIL, and they are about two thirds of
its step, so two envs on two cores overlap there, with no process to wake and nothing pickled.
Importing this module imports stable-baselines3 (and torch).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper

MASK_METHOD = "action_masks"
"""The env method MaskablePPO calls for the masks (sb3-contrib's convention)."""
MASK_KEY = "action_mask"
"""The ``info`` key holding the mask of the observation returned with it."""


TRAINING_INFO_KEYS = ("action_mask", "overridden", "collision", "off_road", "lap_complete", "speed",
                      "termination_reason", "scenario", "density_scale", "is_success")
"""The ``info`` keys a training env passes on: the mask, and a few small facts a callback may
log; SB3 adds its own (``episode``, ``TimeLimit.truncated``, ``terminal_observation``) outside."""


class TrainingInfo(gym.Wrapper):
    """An env whose ``info`` (of ``reset`` and ``step``) holds only :data:`TRAINING_INFO_KEYS`;
    the observations, rewards and episode ends are the env's own."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return obs, _kept(info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, _kept(info)


def _kept(info: dict[str, Any]) -> dict[str, Any]:
    return {key: info[key] for key in TRAINING_INFO_KEYS if key in info}


def masks_of(infos: Sequence[dict[str, Any]]) -> np.ndarray | None:
    """The masks in ``infos``, one row per env; None unless every info holds one."""
    if not all(MASK_KEY in info for info in infos):
        return None
    return np.stack([np.asarray(info[MASK_KEY], dtype=bool) for info in infos])


class ActionMasksFromInfo(VecEnvWrapper):
    """A vector env whose ``env_method("action_masks")`` answers from the masks its envs returned
    with their latest observations (``info["action_mask"]``; after an episode's end, the info of
    the automatic reset), with no call into the envs. Envs whose info has no mask are asked
    as before. Everything else passes through to ``venv``.
    """

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.masks: np.ndarray | None = None

    def reset(self):
        obs = self.venv.reset()
        self.masks = masks_of(self.venv.reset_infos)
        return obs

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        # a finished env was reset: its next observation is the reset's, and so is its mask
        latest = [reset if done else info for done, info, reset in zip(dones, infos, self.venv.reset_infos, strict=True)]
        self.masks = masks_of(latest)
        return obs, rewards, dones, infos

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        if method_name == MASK_METHOD and self.masks is not None and not method_args and not method_kwargs:
            return list(self.masks[self._get_indices(indices)])
        return self.venv.env_method(method_name, *method_args, indices=indices, **method_kwargs)


class SequentialVecEnv(DummyVecEnv):
    """SB3's DummyVecEnv (the envs one after the other, in this process) whose infos are copied
    dict by dict rather than deep-copied: the envs here return a fresh info every step
    (:class:`TrainingInfo`), so the deep copy (about 25 µs an env step, the longest of the
    vector env's own costs) protects nothing. The same transitions as DummyVecEnv."""

    def _step_env(self, index: int) -> None:
        env = self.envs[index]
        obs, self.buf_rews[index], terminated, truncated, info = env.step(self.actions[index])
        self.buf_dones[index] = terminated or truncated
        info["TimeLimit.truncated"] = truncated and not terminated
        if self.buf_dones[index]:
            info["terminal_observation"] = obs
            obs, self.reset_infos[index] = env.reset()
        self.buf_infos[index] = info
        self._save_obs(index, obs)

    def _obs_from_buf(self):
        # DummyVecEnv deep-copies its dict of buffers (about 40 µs); one array's copy is the same
        if self.keys == [None]:
            return self.buf_obs[None].copy()
        return super()._obs_from_buf()

    def _results(self):
        return (self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones),
                [dict(info) for info in self.buf_infos])

    def step_wait(self):
        for index in range(self.num_envs):
            self._step_env(index)
        return self._results()


class ThreadVecEnv(SequentialVecEnv):
    """:class:`SequentialVecEnv` whose ``step`` runs the envs concurrently: env 0 in the caller's
    thread, each other env in a thread of its own (kept for the vector env's life). The same
    transitions, env by env (each env is stepped by one thread at a time, and shares nothing
    mutable with the others).
    """

    def __init__(self, env_fns: list[Callable[[], gym.Env]]) -> None:
        super().__init__(env_fns)
        self._pool = ThreadPoolExecutor(max(self.num_envs - 1, 1), thread_name_prefix="env")

    def step_wait(self):
        others = [self._pool.submit(self._step_env, i) for i in range(1, self.num_envs)]
        self._step_env(0)
        for future in others:
            future.result()   # re-raises an env's error here
        return self._results()

    def close(self) -> None:
        self._pool.shutdown(wait=True)
        super().close()
