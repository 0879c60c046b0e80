"""A vector env that keeps both cores of the trainer's machine stepping envs: the trainer's
process steps its share of the envs while one worker process steps the rest, at the same time,
handing over through shared memory.

Why not SB3's SubprocVecEnv: on this VM a pipe message that wakes a sleeping process costs about
70 µs to send and as long again to wake the receiver, a sixth of an env step each way, and a
SubprocVecEnv pays it twice per worker per step while the trainer's process only waits. Here the
trainer's process writes the worker's actions into shared memory and steps its own envs; the
worker, which watches that memory (spinning for a moment, then polling in short sleeps while the
learner runs its gradient updates), steps its envs meanwhile and writes back their results; the
trainer's process finds them ready, or spins the few microseconds until they are. On 2 cores a
step of 2 envs then costs about one env step instead of two (``benchmarks/train_steps.py
--vec-envs split dummy``).

Each message (a pickled command, or its reply) goes into a shared buffer with its length; a
message larger than the buffer goes through a pipe instead (sent after its sequence number is
published, so the reader is there to empty the pipe). A lock taken and released between
writing a message and publishing its sequence number (and between reading the number and the
message) orders the two on every CPU. Errors in the worker come back as errors here, with the
worker's traceback; a worker that dies is reported with its exit code.

The waiting sides spin, so this is for a machine whose cores are the training's: trials of a
sweep that share the cores are better served by ``dummy``.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import signal
import time
import traceback
from typing import Any, Callable

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper, VecEnvIndices

from training.processes import process_alive
from training.vec_envs import SequentialVecEnv

BUFFER_BYTES = 1 << 20
"""Room for one message each way; a step's reply is about 2 kB per env."""
SPIN_SECONDS = 0.002
"""How long a waiting side spins before it polls in sleeps: longer than a step of the other
side, shorter than the learner's gradient updates between rollouts."""
POLL_SECONDS = 0.0002
"""The sleep between two looks once spinning is over (the worker's latency after an update)."""
IDLE_SECONDS = 0.05
"""After this long without news, the looks come every :data:`IDLE_POLL_SECONDS` instead (a
worker left waiting while the trainer does something else costs next to nothing)."""
IDLE_POLL_SECONDS = 0.002

# the shared header's slots
_COMMAND_SEQ, _REPLY_SEQ, _COMMAND_LEN, _REPLY_LEN = range(4)
_IN_PIPE = -1
"""A length slot's value for a message sent through the pipe (too large for the buffer)."""


class WorkerDied(RuntimeError):
    """The env worker process is gone (crashed or killed)."""


class _Handover:
    """Both ends of the shared-memory channel: one header of four int64 (command and reply
    sequence numbers and lengths), one buffer each way, a lock as the memory fence, and a pipe
    for messages the buffers cannot hold."""

    def __init__(self, ctx) -> None:
        self.header = ctx.RawArray("q", 4)
        self.commands = ctx.RawArray("B", BUFFER_BYTES)
        self.replies = ctx.RawArray("B", BUFFER_BYTES)
        self.fence = ctx.Lock()
        self.main_end, self.worker_end = ctx.Pipe()

    def post(self, seq_slot: int, len_slot: int, buffer, message: Any, pipe) -> None:
        data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
        in_pipe = len(data) > BUFFER_BYTES
        if in_pipe:
            self.header[len_slot] = _IN_PIPE
        else:
            memoryview(buffer).cast("B")[:len(data)] = data
            self.header[len_slot] = len(data)
        with self.fence:          # the message is visible before its sequence number
            pass
        self.header[seq_slot] += 1
        if in_pipe:               # after the number: the reader empties the pipe as it fills
            pipe.send_bytes(data)

    def take(self, len_slot: int, buffer, pipe) -> Any:
        with self.fence:          # read the message only after seeing its sequence number
            pass
        size = self.header[len_slot]
        if size == _IN_PIPE:
            return pickle.loads(pipe.recv_bytes())
        return pickle.loads(memoryview(buffer).cast("B")[:size])

    def wait(self, seq_slot: int, seen: int, still_there: Callable[[], bool]) -> None:
        """Until the sequence number in ``seq_slot`` passes ``seen``: spin, then poll in sleeps,
        checking now and then that the other side is still there."""
        header = self.header
        start = time.perf_counter()
        while header[seq_slot] == seen:
            if time.perf_counter() - start > SPIN_SECONDS:
                break
        looks, pause = 0, POLL_SECONDS
        while header[seq_slot] == seen:
            time.sleep(pause)
            looks += 1
            if looks % 64 == 0:
                if not still_there():
                    raise WorkerDied("the other end of the vector env is gone")
                if time.perf_counter() - start > IDLE_SECONDS:
                    pause = IDLE_POLL_SECONDS


def _serve(handover: _Handover, env_fns: CloudpickleWrapper, trainer: int) -> None:
    """The worker: builds its envs, then answers commands until ``close``, or until the process
    ``trainer`` is gone (under the forkserver the worker is the forkserver's child, not the
    trainer's: its parent outlives a trainer killed with SIGKILL)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # Ctrl-C is the trainer's to handle
    try:
        envs, failure = SequentialVecEnv(env_fns.var), None
    except BaseException:  # noqa: BLE001 - the trainer is told, in answer to its first command
        envs, failure = None, traceback.format_exc()
    seen = 0
    while True:
        try:
            handover.wait(_COMMAND_SEQ, seen, lambda: process_alive(trainer))
        except WorkerDied:   # the trainer is gone: nobody to answer
            return
        seen += 1
        command, data = handover.take(_COMMAND_LEN, handover.commands, handover.worker_end)
        if failure is not None:
            reply = ("error", failure)
        else:
            try:
                reply = ("ok", _answer(envs, command, data))
            except BaseException:  # noqa: BLE001 - every error goes back to the trainer
                reply = ("error", traceback.format_exc())
        handover.post(_REPLY_SEQ, _REPLY_LEN, handover.replies, reply, handover.worker_end)
        if command == "close" or failure is not None:
            return


def _answer(envs: SequentialVecEnv, command: str, data: Any) -> Any:
    if command == "step":
        obs, rewards, dones, infos = envs.step(data)
        return obs, rewards, dones, infos, envs.reset_infos
    if command == "reset":
        envs._seeds, envs._options = data
        return envs.reset(), envs.reset_infos
    if command == "spaces":
        return envs.observation_space, envs.action_space
    if command == "get_attr":
        return envs.get_attr(*data)
    if command == "has_attr":
        return envs.has_attr(data)
    if command == "set_attr":
        return envs.set_attr(*data)
    if command == "env_method":
        name, args, kwargs, indices = data
        return envs.env_method(name, *args, indices=indices, **kwargs)
    if command == "is_wrapped":
        return envs.env_is_wrapped(*data)
    if command == "get_images":
        return envs.get_images()
    if command == "close":
        return envs.close()
    raise ValueError(f"unknown vector env command {command!r}")


class SplitVecEnv(VecEnv):
    """The first ``len(local_fns)`` envs stepped one after the other in this process
    (:class:`training.vec_envs.SequentialVecEnv`), the others one after the other in one worker
    process started with ``start_method``; both parts at the same time. Env ``i`` is the
    ``i``-th of ``local_fns + remote_fns`` in every call (seeds, options, actions, attributes,
    methods), and its transitions are DummyVecEnv's.
    """

    def __init__(self, local_fns: list[Callable[[], gym.Env]], remote_fns: list[Callable[[], gym.Env]],
                 start_method: str | None = None) -> None:
        if not local_fns or not remote_fns:
            raise ValueError("SplitVecEnv needs at least one env in this process and one in the worker "
                             f"(got {len(local_fns)} and {len(remote_fns)}): use SequentialVecEnv instead")
        ctx = mp.get_context(start_method)
        self._handover = _Handover(ctx)
        self._worker = ctx.Process(target=_serve, args=(self._handover, CloudpickleWrapper(remote_fns), os.getpid()),
                                   daemon=True, name="env-worker")
        self._worker.start()
        self._replies = 0
        self._waiting = False
        self._closed = False
        self.split = len(local_fns)
        try:
            self.local = SequentialVecEnv(local_fns)
            remote_spaces = self._call("spaces", None)
        except BaseException:
            self._worker.terminate()
            raise
        if remote_spaces != (self.local.observation_space, self.local.action_space):
            self.close()
            raise ValueError(f"the worker's envs have other spaces than this process's: {remote_spaces}")
        super().__init__(self.split + len(remote_fns), self.local.observation_space, self.local.action_space)
        self._local_actions: np.ndarray | None = None

    @property
    def processes(self) -> list:
        """The worker process, as SubprocVecEnv names its own."""
        return [self._worker]

    # the channel
    def _send(self, command: str, data: Any) -> None:
        self._handover.post(_COMMAND_SEQ, _COMMAND_LEN, self._handover.commands, (command, data),
                            self._handover.main_end)

    def _receive(self) -> Any:
        self._handover.wait(_REPLY_SEQ, self._replies, self._worker.is_alive)
        self._replies += 1
        status, answer = self._handover.take(_REPLY_LEN, self._handover.replies, self._handover.main_end)
        if status == "error":
            raise RuntimeError(f"an env in the worker process failed:\n{answer}")
        return answer

    def _call(self, command: str, data: Any) -> Any:
        self._send(command, data)
        try:
            return self._receive()
        except WorkerDied:
            raise WorkerDied(f"the env worker process died (exit code {self._worker.exitcode}) "
                             f"while answering {command!r}") from None

    # VecEnv
    def reset(self):
        k = self.split
        self._send("reset", (self._seeds[k:], self._options[k:]))
        self.local._seeds, self.local._options = self._seeds[:k], self._options[:k]
        local_obs = self.local.reset()
        remote_obs, remote_infos = self._receive()
        self.reset_infos = list(self.local.reset_infos) + list(remote_infos)
        self._reset_seeds()
        self._reset_options()
        return _joined(local_obs, remote_obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._send("step", np.asarray(actions)[self.split:])   # the worker starts at once
        self._local_actions = np.asarray(actions)[:self.split]
        self._waiting = True

    def step_wait(self):
        self.local.step_async(self._local_actions)
        obs, rewards, dones, infos = self.local.step_wait()
        try:
            r_obs, r_rewards, r_dones, r_infos, r_reset_infos = self._receive()
        except WorkerDied:
            raise WorkerDied(f"the env worker process died (exit code {self._worker.exitcode}) "
                             "during a step") from None
        self._waiting = False
        self.reset_infos = list(self.local.reset_infos) + list(r_reset_infos)
        return (_joined(obs, r_obs), np.concatenate([rewards, r_rewards]), np.concatenate([dones, r_dones]),
                list(infos) + list(r_infos))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.local.close()
        if self._worker.is_alive():
            try:
                if self._waiting:
                    self._receive()
                self._call("close", None)
            except (WorkerDied, RuntimeError):
                pass
        self._worker.join(timeout=10)
        if self._worker.is_alive():
            self._worker.terminate()
        self._handover.main_end.close()

    def get_images(self):
        return list(self.local.get_images()) + list(self._call("get_images", None))

    def _by_part(self, indices: VecEnvIndices, local_call: Callable[[list[int]], list[Any]],
                 remote_call: Callable[[list[int]], list[Any]]) -> list[Any]:
        """The answers for ``indices``, in their order: the local envs' from ``local_call`` and
        the worker's from ``remote_call``, each given its part's own indices."""
        wanted = list(self._get_indices(indices))
        local = [i for i in wanted if i < self.split]
        remote = [i - self.split for i in wanted if i >= self.split]
        answers = dict(zip(local, local_call(local) if local else [], strict=True))
        answers.update(zip((i + self.split for i in remote), remote_call(remote) if remote else [], strict=True))
        return [answers[i] for i in wanted]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._by_part(indices, lambda idx: self.local.get_attr(attr_name, idx),
                             lambda idx: self._call("get_attr", (attr_name, idx)))

    def has_attr(self, attr_name: str) -> bool:
        # asked in the worker: its answer to get_attr of a method would be the pickled env
        return self.local.has_attr(attr_name) and self._call("has_attr", attr_name)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        def remote(idx):
            self._call("set_attr", (attr_name, value, idx))
            return [None] * len(idx)
        self._by_part(indices, lambda idx: self.local.set_attr(attr_name, value, idx) or [None] * len(idx), remote)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        return self._by_part(
            indices, lambda idx: self.local.env_method(method_name, *method_args, indices=idx, **method_kwargs),
            lambda idx: self._call("env_method", (method_name, method_args, method_kwargs, idx)))

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return self._by_part(indices, lambda idx: self.local.env_is_wrapped(wrapper_class, idx),
                             lambda idx: self._call("is_wrapped", (wrapper_class, idx)))


def _joined(first, second):
    """Two parts' observations as one batch (arrays, or dicts of arrays)."""
    if isinstance(first, dict):
        return {key: np.concatenate([first[key], second[key]]) for key in first}
    return np.concatenate([first, second])
