"""The Ray backend of ``highway-loop evaluate``: every episode a Ray task, on one machine or a cluster.

``highway-loop evaluate ... --backend ray [--address ADDR] [--retries N]`` runs the same tasks as
the local backend (``training.evaluation.tasks.run_task``, one per agent, episode seed and
scenario) as Ray tasks instead, and the harness writes the same files from them: the rows of an
episode depend only on its task, so a seed gives the same row on either backend.

* Without ``--address`` a local Ray instance is started, sized to the machine
  (``ray.init(num_cpus=os.cpu_count())``) and stopped at the end; with it (``auto``, or the
  ``HOST:PORT`` that ``ray start --head`` printed) the run joins that cluster, whose every node
  must have the project installed (``pip install -e ".[ray]"``). A caller that started Ray itself
  (a test, a notebook) keeps its instance.
* Each env config and each model file goes into the object store once (``ray.put``); a task
  carries references to them, and a worker loads a model from its bytes once (a cluster's nodes
  need not share a disk with the driver).
* Results come back as they finish, into the same progress bar. A task that raises, or whose
  worker is lost (SIGKILL, a dead node), is tried again up to ``retries`` times (Ray's
  ``max_retries`` with ``retry_exceptions``); an episode that still fails is reported by its
  agent, scenario and seed, with its error and traceback (a line on stderr and
  :attr:`RayBackend.failed`), and the run goes on without it. An episode past ``timeout`` seconds
  is stopped inside its worker (``tasks.time_limit``) and reported the same way, not retried.
  Ctrl-C cancels what is still running and keeps what finished.
* A driver of the user's own (``MODULE:FACTORY``) is imported in each worker: on this machine
  from the folder the run found it in; on a cluster every node must be able to import it
  (install it there, or start the cluster with ``ray start`` from a shell whose ``PYTHONPATH``
  holds its folder).
* One thread for torch and numba in every task (``training.processes.limit_threads``), as in the pool.

Ray is an optional extra: without it, :class:`RayBackend` raises ConfigError naming
``pip install -e ".[ray]"``.
"""

from __future__ import annotations

import hashlib
import logging
import os
import socket
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from envs.config import ConfigError
from training.processes import limit_threads
from training.evaluation.tasks import (EPISODE_TIMEOUT, MODEL_KINDS, TASK_RETRIES, AgentSpec, EpisodeTask,
                                       EpisodeTimeout, check_timeout, describe_task, failure_record,
                                       format_traceback, make_agent, one_line, report_failure, run_task, time_limit,
                                       use_model)

EXTRA = 'pip install -e ".[ray]"'
"""How to install the optional Ray dependency (``pyproject.toml``'s ``ray`` extra)."""


# the models this worker process has loaded from their bytes (the original path -> loaded)
_LOADED_MODELS: set[str] = set()


def import_ray(option: str = "--backend ray"):
    """The ``ray`` module; ConfigError naming the extra when it is not installed."""
    try:
        import ray
    except ImportError:
        raise ConfigError(f"{option} needs Ray, which is not installed; install the extra: {EXTRA}") from None
    return ray


def check_address(address: str) -> None:
    """A ``HOST:PORT`` address must have something listening (Ray itself retries for minutes
    before it gives up on a wrong one); ``auto`` and ``ray://`` addresses are left to Ray."""
    host, sep, port = address.rpartition(":")
    if address == "auto" or "://" in address or not sep or not port.isdigit():
        return
    try:
        socket.create_connection((host, int(port)), timeout=5.0).close()
    except OSError as err:
        raise ConfigError(f"--address {address}: no Ray cluster answers there ({err.strerror or err}); "
                          "start one with `ray start --head`, or drop --address for a local instance") from None


def connect(address: str | None, option: str = "--backend ray") -> bool:
    """Join the Ray cluster at ``address``, or start a local instance on every core; True when this
    call started it (the caller then shuts it down), False when Ray was already running here."""
    ray = import_ray(option)
    if ray.is_initialized():
        return False
    # the workers start from this process's environment: one thread each (limit_threads repeats it)
    runtime_env = {"env_vars": {"OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}}
    try:
        if address is None:
            # Ray renices its workers by 15 by default: on a shared machine they would then get a
            # fraction of the CPU the local pool's processes get; here they run as this process does
            ray.init(num_cpus=os.cpu_count(), include_dashboard=False, logging_level=logging.WARNING,
                     runtime_env=runtime_env, _system_config={"worker_niceness": 0})
        else:
            check_address(address)
            ray.init(address=address, logging_level=logging.WARNING, runtime_env=runtime_env)
    except ConnectionError as err:
        raise ConfigError(f"--address {address}: cannot connect to a Ray cluster there ({err})") from None
    return True


def cluster_cpus() -> int:
    """The CPUs of the connected Ray cluster (how many episodes run at once)."""
    import ray

    return int(ray.cluster_resources().get("CPU", 1))


def _load_model(spec, data: bytes) -> None:
    """Load the model ``spec`` names from its file's ``data`` into this worker's agent cache, once."""
    if spec.path in _LOADED_MODELS:
        return
    folder = Path(tempfile.mkdtemp(prefix="highway-loop-ray-"))
    local = folder / f"{hashlib.sha1(spec.path.encode()).hexdigest()[:12]}.zip"
    local.write_bytes(data)
    use_model(spec, make_agent(AgentSpec(text=spec.text, kind=spec.kind, group=spec.group, path=str(local))))
    _LOADED_MODELS.add(spec.path)


def run_episode_task(task: EpisodeTask, env_cfg: dict, model: bytes | None, run: Callable[[EpisodeTask], Any],
                     timeout: float | None = None) -> tuple:
    """One episode in a Ray worker: the task (its env config sent apart, by reference) with the
    model loaded from ``model``'s bytes, driven by ``run`` (``tasks.run_task``) within ``timeout``
    seconds: ``("ok", result)``, or ``("timeout", one line, traceback)`` for one stopped. What
    ``run`` raises goes to Ray, which tries the task again."""
    limit_threads()
    if model is not None:
        _load_model(task.spec, model)
    try:
        with time_limit(timeout):
            return ("ok", run(task._replace(env_cfg=env_cfg)))
    except EpisodeTimeout as err:
        return ("timeout", one_line(err), format_traceback(err))


def _reason(err: Exception) -> str:
    """One line for a task's error: the exception the task raised, else Ray's (a lost worker)."""
    cause = getattr(err, "cause", None)
    return one_line(cause if isinstance(cause, BaseException) else err)


class RayBackend:
    """Runs episode tasks (``tasks.EpisodeTask``) as Ray tasks; see the module docstring.

    :param address: the cluster to join; None starts a local instance on every core.
    :param retries: tries after the first for a task that raises (Ray's ``max_retries``).
    :param timeout: seconds of wall time an episode may take (None: no limit).
    :param run: what a worker runs for one task (``tasks.run_task``; a test may wrap it).
    """

    name = "ray"

    def __init__(self, address: str | None = None, retries: int = TASK_RETRIES,
                 run: Callable[[EpisodeTask], Any] | None = None,
                 timeout: float | None = EPISODE_TIMEOUT) -> None:
        import_ray()
        if retries < 0:
            raise ConfigError(f"--retries: must be >= 0, got {retries}")
        self.timeout = None if timeout is None else check_timeout(timeout)
        if address is not None:
            check_address(address)   # before any episode is set up
        self.address, self.retries, self.run = address, retries, run
        self.cpus = 0
        self.failed: list[dict] = []

    def episodes(self, tasks: Sequence[EpisodeTask]) -> Iterator[Any]:
        """Every task's result, in finishing order; a failed episode is noted in :attr:`failed`
        instead. Closing the iterator (Ctrl-C) cancels the tasks still pending."""
        import ray

        started = connect(self.address)
        pending: dict[Any, EpisodeTask] = {}
        try:
            self.cpus = cluster_cpus()
            remote = ray.remote(num_cpus=1, max_retries=self.retries, retry_exceptions=True)(run_episode_task)
            run_ref = ray.put(self.run or run_task)
            configs: dict[int, Any] = {}   # id of an env config -> its object (each put once)
            models: dict[str, Any] = {}    # model path -> its bytes' object
            for task in tasks:
                spec, env_cfg = task.spec, task.env_cfg
                if id(env_cfg) not in configs:
                    configs[id(env_cfg)] = ray.put(env_cfg)
                if spec.kind in MODEL_KINDS and spec.path not in models:
                    models[spec.path] = ray.put(Path(spec.path).read_bytes())
                light = task._replace(env_cfg=None)   # the config travels by reference
                ref = remote.remote(light, configs[id(env_cfg)], models.get(spec.path), run_ref, self.timeout)
                pending[ref] = task
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                task = pending.pop(ready[0])
                try:
                    outcome = ray.get(ready[0])
                except ray.exceptions.RayError as err:
                    self._fail(failure_record(describe_task(task), _reason(err), str(err), self.retries + 1))
                    continue
                if outcome[0] == "ok":
                    yield outcome[1]
                else:
                    self._fail(failure_record(describe_task(task), outcome[1], outcome[2], 1))
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
            if started:
                ray.shutdown()

    def _fail(self, failure: dict) -> None:
        self.failed.append(failure)
        report_failure(failure)
