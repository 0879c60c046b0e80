"""The local backend of ``highway-loop evaluate``: episodes in this process or in ``--jobs`` workers,
each one isolated, timed out, retried, and reported by name when it keeps failing.

With ``jobs == 1`` every episode runs here, one after the other; with more, each of ``jobs``
spawned worker processes is handed one episode at a time over its own pipe, so the parent always
knows which episode each worker holds:

* an episode that raises is tried again up to ``retries`` times, then recorded in
  :attr:`LocalBackend.failed` (agent, scenario, seed, the error on one line, the traceback) and
  the run goes on;
* an episode past ``timeout`` seconds is stopped from inside (``tasks.time_limit``, SIGALRM); one
  stuck where the signal cannot reach it (inside compiled code) is stopped by killing its worker
  a grace period later. Either way it is reported and not retried: an episode is deterministic,
  it would run just as long again;
* a worker that dies (SIGKILL from outside, the OOM killer, a crash in compiled code) costs only
  its own episode, which is retried like one that raised; a new worker takes its place;
* Ctrl-C (and SIGTERM, which the CLI turns into the same) reaches the parent only: it stops the
  workers and keeps every episode that finished.

The iterator protocol is the Ray backend's (``training.evaluation.ray_backend``): ``episodes``
yields each finished episode's result as it comes; the harness sorts them.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from typing import Any, Callable, Iterator, Sequence

from tqdm import tqdm

from envs.config import ConfigError
from training.processes import limit_threads
from training.evaluation.tasks import (EPISODE_TIMEOUT, TASK_RETRIES, EpisodeTimeout, check_timeout, describe_task,
                                       failure_record, format_traceback, one_line, report_failure, run_task,
                                       time_limit)

POLL = 0.5
"""How often [s] the parent looks at the clock while it waits for its workers."""


def hard_deadline(timeout: float) -> float:
    """When [s] a worker whose episode ignores its time limit is killed: 10 % and 10 s later."""
    return timeout * 1.1 + 10.0


def attempt(run: Callable[[Any], Any], task: Any, timeout: float | None) -> tuple:
    """One try of ``task``: ``("ok", result)``, or ``("error" | "timeout", one line, traceback)``."""
    try:
        with time_limit(timeout):
            return ("ok", run(task))
    except EpisodeTimeout as err:
        return ("timeout", one_line(err), format_traceback(err))
    except Exception as err:  # noqa: BLE001  (user code fails in every way; the run goes on)
        return ("error", one_line(err), format_traceback(err))


def _serve(conn: Connection, run: Callable[[Any], Any], timeout: float | None) -> None:
    """A worker: one thread for torch and numba, Ctrl-C left to the parent, the simulator
    imported; runs the tasks it is sent until ``None`` or until the parent is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    limit_threads()
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        conn.send(("begin",))   # the parent's clock for this episode starts now, not at a slow spawn
        outcome = attempt(run, task, timeout)
        try:
            conn.send(outcome)
        except Exception as err:  # noqa: BLE001  (a result that does not pickle)
            conn.send(("error", one_line(err), format_traceback(err)))


@dataclass(eq=False)
class _Worker:
    """A worker process, its end of the pipe, and the episode it holds (task number, tries, and
    when it began, None until the worker says so)."""

    process: Any
    conn: Connection
    job: tuple[int, int, float | None] | None = field(default=None)


def _death(process: Any) -> str:
    """Why a worker is gone, in words."""
    code = process.exitcode
    if code is not None and code < 0:
        try:
            return f"WorkerLost: the worker process was killed by {signal.Signals(-code).name}"
        except ValueError:
            pass
    return f"WorkerLost: the worker process died (exit code {code})"


class LocalBackend:
    """Episodes in this process (``jobs == 1``) or over ``jobs`` worker processes; see the module.

    :param jobs: processes; 1 runs here.
    :param retries: tries after the first for an episode that raises or whose worker dies.
    :param timeout: seconds of wall time an episode may take (None: no limit).
    :param run: what runs one task (``tasks.run_task``; the soak and the tests pass their own,
        a module-level function, since workers are spawned).
    :param describe: who a task is, for a failure (``tasks.describe_task``).
    """

    name = "local"

    def __init__(self, jobs: int = 1, retries: int = TASK_RETRIES, timeout: float | None = EPISODE_TIMEOUT,
                 run: Callable[[Any], Any] | None = None, describe: Callable[[Any], dict] | None = None,
                 quiet: bool = False) -> None:
        if retries < 0:
            raise ConfigError(f"--retries: must be >= 0, got {retries}")
        self.jobs = int(jobs)
        self.cpus = self.jobs
        self.retries = int(retries)
        self.timeout = None if timeout is None else check_timeout(timeout)
        self.run = run or run_task
        self.describe = describe or describe_task
        self.quiet = quiet
        self.failed: list[dict] = []
        self.lost_workers = 0

    def episodes(self, tasks: Sequence[Any]) -> Iterator[Any]:
        """Every task's result, in finishing order; a failed episode is noted in :attr:`failed`."""
        if self.jobs <= 1 or len(tasks) <= 1:
            self.cpus = 1
            yield from self._here(tasks)
        else:
            self.cpus = min(self.jobs, len(tasks))
            yield from self._pool(tasks)

    def _fail(self, task: Any, outcome: tuple, tries: int) -> None:
        failure = failure_record(self.describe(task), outcome[1], outcome[2], tries)
        self.failed.append(failure)
        if not self.quiet:
            report_failure(failure)

    def _settle(self, task: Any, outcome: tuple, tries: int) -> bool:
        """After a try that did not succeed: True to try again, else the failure is recorded."""
        if outcome[0] != "timeout" and tries <= self.retries:
            return True
        self._fail(task, outcome, tries)
        return False

    def _here(self, tasks: Sequence[Any]) -> Iterator[Any]:
        limit_threads()
        for task in tasks:
            tries = 0
            while True:
                outcome = attempt(self.run, task, self.timeout)
                if outcome[0] == "ok":
                    yield outcome[1]
                    break
                tries += 1
                if not self._settle(task, outcome, tries):
                    break

    def _spawn(self, ctx: Any) -> _Worker:
        parent, child = ctx.Pipe(duplex=True)
        process = ctx.Process(target=_serve, args=(child, self.run, self.timeout), daemon=True)
        process.start()
        child.close()
        return _Worker(process, parent)

    def _outcome(self, worker: _Worker, ready: list, now: float) -> tuple | None:
        """What the worker's episode came to, or None while it still runs."""
        if worker.conn in ready or worker.process.sentinel in ready:
            try:
                while worker.conn.poll():
                    message = worker.conn.recv()
                    if message[0] != "begin":
                        return message
                    worker.job = (*worker.job[:2], now)   # the episode began (the worker is up)
            except (EOFError, OSError):
                pass
            if worker.process.is_alive():
                return None
            worker.process.join(5)
            self.lost_workers += 1
            return ("lost", _death(worker.process), "")
        started = worker.job[2]
        if self.timeout is not None and started is not None and now - started > hard_deadline(self.timeout):
            worker.process.kill()
            worker.process.join(5)
            return ("timeout", f"EpisodeTimeout: the episode ran past its time limit of {self.timeout:g} s "
                               f"(--episode-timeout) and did not stop; its worker was killed after {now - started:.0f} s",
                    "")
        return None

    def _pool(self, tasks: Sequence[Any]) -> Iterator[Any]:
        ctx = mp.get_context("spawn")
        queue: deque[tuple[int, int]] = deque((k, 0) for k in range(len(tasks)))   # (task number, tries so far)
        workers = [self._spawn(ctx) for _ in range(self.cpus)]
        try:
            while queue or any(w.job for w in workers):
                for i, w in enumerate(workers):
                    if w.job is None and queue:
                        k, tries = queue.popleft()
                        try:
                            w.conn.send(tasks[k])
                        except OSError:   # the worker died while idle: a new one, the task not yet tried
                            queue.appendleft((k, tries))
                            w.conn.close()
                            workers[i] = self._spawn(ctx)
                            continue
                        w.job = (k, tries, None)   # the clock starts when the worker says it began
                busy = [w for w in workers if w.job is not None]
                ready = wait([w.conn for w in busy] + [w.process.sentinel for w in busy], timeout=POLL)
                now = time.monotonic()
                for i, w in enumerate(workers):
                    if w.job is None:
                        continue
                    outcome = self._outcome(w, ready, now)
                    if outcome is None:
                        continue
                    k, tries, _ = w.job
                    w.job = None
                    if not w.process.is_alive():
                        w.conn.close()
                        workers[i] = self._spawn(ctx)
                    if outcome[0] == "ok":
                        yield outcome[1]
                    elif self._settle(tasks[k], outcome, tries + 1):
                        queue.appendleft((k, tries + 1))
                        if outcome[0] == "lost" and not self.quiet:
                            who = self.describe(tasks[k])
                            tqdm.write(f"highway-loop evaluate: {outcome[1].partition(': ')[2]} while driving "
                                       f"{who.get('agent', who.get('driver'))}, seed {who['seed']}; "
                                       "that episode runs again", file=sys.stderr)
        finally:
            self._stop(workers)

    @staticmethod
    def _stop(workers: Sequence[_Worker]) -> None:
        """End every worker: those idle are told to, those busy (an interrupted run) are killed."""
        for w in workers:
            try:
                if w.job is None and w.process.is_alive():
                    w.conn.send(None)
                else:
                    w.process.kill()
            except (OSError, ValueError):
                w.process.kill()
        deadline = time.monotonic() + 5.0
        for w in workers:
            w.process.join(max(0.0, deadline - time.monotonic()))
            if w.process.is_alive():
                w.process.kill()
                w.process.join()
            w.conn.close()
