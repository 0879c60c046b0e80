"""The worker processes of training and evaluation: one thread each for torch and numba
(:func:`limit_threads`), how they start (:func:`subprocess_start_method`), whether one still runs
(:func:`process_alive`), a helper that ends with its trainer (:func:`exit_with`) and a resource
tracker that keeps quiet about what a killed worker left (:func:`quiet_resource_tracker`).

Light on purpose: it imports numba and torch only when :func:`limit_threads` runs, so a process
can call it before either starts its thread pool.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
import threading
import time


RESOURCE_TRACKER_QUIET = "ignore::UserWarning:multiprocessing.resource_tracker"
"""The warning filter :func:`quiet_resource_tracker` gives the resource tracker process."""


def quiet_resource_tracker() -> None:
    """Keep multiprocessing's resource tracker from warning of a "leaked semaphore" at exit. Every
    env worker creates one (numba's lock of its thread pool); a worker killed with SIGKILL cannot
    release it, and the tracker releases it, with a two-line warning after the trainer's own
    one-line error. Only for a tracker not started yet (it takes the flags of the first process
    that needs it)."""
    if RESOURCE_TRACKER_QUIET not in sys.warnoptions:
        sys.warnoptions.append(RESOURCE_TRACKER_QUIET)


def limit_threads() -> None:
    """One thread for torch and numba in this process (the cores go to the parallel envs)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if "numba" not in sys.modules:
        # Only before numba is imported: once its thread pool runs, a changed NUMBA_NUM_THREADS
        # makes the next compilation (which re-reads the environment) raise RuntimeError.
        os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    # numba first: its first set_num_threads starts its OpenMP pool, which sets OpenMP's thread
    # count to the pool's size, and torch's count is OpenMP's (torch after numba stays at 1)
    try:
        import numba
        numba.set_num_threads(1)
    except (ImportError, ValueError):  # pragma: no cover
        pass
    try:
        import torch
        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` still runs (a zombie, killed but not yet reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:   # pragma: no cover - someone else's process of that number
        return True
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):   # no /proc: trust the signal
        return True


PARENT_POLL_SECONDS = 1.0
"""How often a helper process looks whether the trainer is still there."""


def exit_with(pid: int) -> None:
    """End this (helper) process once the process ``pid`` is gone: a daemon thread looks every
    :data:`PARENT_POLL_SECONDS`. A worker started by the forkserver is the forkserver's child, so
    a trainer killed with SIGKILL would otherwise leave it running for ever."""
    def watch() -> None:
        while process_alive(pid):
            time.sleep(PARENT_POLL_SECONDS)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-trainer", daemon=True).start()


WORKER_MODULES = ("torch", "stable_baselines3", "sb3_contrib", "envs", "training.bridges", "agents.ppo")
"""What the env workers and the evaluation process import: the forkserver imports it once, and
every process it forks starts with it (instead of each importing torch and the env again)."""


def subprocess_start_method() -> str:
    """How worker processes start: forkserver where there is one (its processes fork from a
    clean one that has imported ``WORKER_MODULES``, before it starts), else spawn; never fork
    (a forked copy of torch and numba thread pools can hang)."""
    if "forkserver" not in mp.get_all_start_methods():
        return "spawn"
    mp.set_forkserver_preload(list(WORKER_MODULES))   # no effect once the forkserver runs
    return "forkserver"
