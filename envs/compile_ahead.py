"""On a machine whose numba cache is empty, the world's ticks compile in a second process.

An env's first reset compiles about 230 kernels inside one call, the decision period's
(``envs.planning.period.run_ticks``): the planner's first, then the world's ticks
(``envs.sim.world.advance_ticks`` and the traffic model under it), each written to numba's
on-disk cache as it is done. :func:`start_if_cold` starts a helper process (``python -m
envs.compile_ahead``) that builds a world and compiles ``advance_ticks`` for its argument types
while this process compiles the planner; when this process's compile reaches the world's ticks it
loads them from the cache the helper wrote (if the helper is not done by then, it compiles them
itself, as it would have anyway). On two cores the first step comes 1.6 times as soon, for the
same CPU time (``benchmarks/cold_start.py``); on one core no helper is started.

At most one helper runs per cache (a lock file in the temp folder), it prints nothing, it ends when
the process that started it ends, and whatever it does, the env process never waits for it.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numba
import numpy as np

from envs.config import env_config
from envs.planning.period import run_ticks
from envs.sim.compile_notice import cached
from envs.sim.road import load_road
from envs.sim.traffic_config import resolve_traffic_config
from envs.sim.world import Watch, World, advance_ticks

HELPER_ENV = "HIGHWAY_LOOP_COMPILE_AHEAD"
"""Set in the helper's environment, so that a helper never starts another (set it to 1 to compile
in one process)."""
LOCK_SECONDS = 120.0
"""s after which a helper's lock is taken for stale (the helper compiles in about 15 s)."""


def _lock_path() -> Path:
    where = os.environ.get("NUMBA_CACHE_DIR") or str(Path(__file__).resolve().parent)
    return Path(tempfile.gettempdir()) / f"highway-loop-compile-ahead-{hashlib.sha1(where.encode()).hexdigest()[:12]}"


def _take_lock() -> bool:
    """Whether this process may start the helper: no other did within :data:`LOCK_SECONDS`."""
    lock = _lock_path()
    try:
        if time.time() - lock.stat().st_mtime > LOCK_SECONDS:
            lock.unlink()
    except OSError:
        pass
    try:
        os.close(os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except OSError:
        return False
    return True


helper: subprocess.Popen | None = None
"""The helper this process started, if any (``benchmarks/cold_start.py`` waits for it to count its CPU time)."""
_looked = False


def _cores() -> int:
    """The cores this process may run on (all of the machine's where the OS cannot say)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def start_if_cold() -> subprocess.Popen | None:
    """Start the helper if the world's ticks and the decision period both have nothing cached,
    there are two cores or more, no helper started for this cache lately and the environment
    does not set :data:`HELPER_ENV`; the helper's process, or None. Only the first call in a
    process looks (an env is made many times, the kernels compile once)."""
    global helper, _looked
    if _looked or os.environ.get(HELPER_ENV) or _cores() < 2:
        return None
    _looked = True
    if cached(advance_ticks) is not False or cached(run_ticks) is not False or not _take_lock():
        return None
    helper = subprocess.Popen([sys.executable, "-m", "envs.compile_ahead"], env={**os.environ, HELPER_ENV: "1"},
                              stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return helper


def advance_signature(world: World) -> tuple:
    """The numba types ``advance_ticks`` is called with on ``world`` (the period's call, and
    ``World.advance``'s)."""
    ego, committed, rules, events, pieces, cars, drivers, geometry, model, scratch = world.kernel_groups()
    args = (np.int64(1), ego, committed, rules, Watch(True, np.int64(0), 0.0, 0.0), events, world.trace_rows(1),
            pieces, cars, drivers, geometry, model, scratch, np.int64(0))
    return tuple(numba.typeof(a) for a in args)


def compile_world_ticks() -> None:
    """Compile ``advance_ticks`` for the default env's world (numba caches it, and every kernel
    under it)."""
    cfg = env_config(None)
    road_cfg = cfg["road"]
    road = load_road(cfg["map"], road_cfg["lanes"], float(road_cfg["lane_width"]), float(road_cfg["reference_step"]))
    traffic = resolve_traffic_config(cfg["traffic"], cfg["vehicles_count"], road.length, road.lanes)
    world = World(road, cfg, np.random.default_rng(0), traffic)
    advance_ticks.compile(advance_signature(world))


def _end_with(parent: int) -> None:
    """End this helper once the process that started it is gone (it has no use for it then)."""
    while os.getppid() == parent:
        time.sleep(0.5)
    _lock_path().unlink(missing_ok=True)
    os._exit(0)


if __name__ == "__main__":
    threading.Thread(target=_end_with, args=(os.getppid(),), daemon=True).start()
    try:
        compile_world_ticks()
    finally:
        _lock_path().unlink(missing_ok=True)
