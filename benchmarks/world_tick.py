"""Benchmark: the cost of one 0.02 s world tick (traffic IDM + MOBIL, ego, collision check).

    python benchmarks/world_tick.py [--ticks 3000] [--warmup 200] [--presets light medium heavy]
                                    [--cars 20 100 300 1000]   (see tick_cases.py)

Prints µs per tick at the density presets and for fixed car counts (medium drivers) on the
default loop, on one core, after a warm-up (numba compiles on first use): inside 50-tick
``World.advance`` calls (as the env runs a 1 s decision), as single ``World.tick`` calls (each
pays the Python call), the traffic step alone, and the 50-tick decision step. Each figure is the
median over its calls, so that other jobs on the machine move it little.
``--ticks 20 --warmup 5 --presets light --cars`` runs in seconds.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from envs.config import env_config  # noqa: E402
from envs.sim.road import Road  # noqa: E402
from envs.sim.world import World  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tick_cases import parse_cases  # noqa: E402

DECISION_TICKS = 50
"""Ticks of one 1 s decision step, run by one ``World.advance`` call."""


def median_per_tick(call, calls: int) -> float:
    """Median µs per tick over ``calls`` calls of ``call()``, which returns the ticks it ran."""
    per_tick = np.empty(calls)
    for k in range(calls):
        start = time.perf_counter_ns()
        ticks = call()
        per_tick[k] = (time.perf_counter_ns() - start) * 1e-3 / max(ticks, 1)
    return float(np.median(per_tick))


def time_ticks(road: Road, overrides: dict, ticks: int, warmup: int = 200,
               seed: int = 0) -> tuple[float, float, float, int]:
    """µs per world tick inside 50-tick advance calls, per single tick call, and per traffic step
    alone (medians); the ego keeps lane 1 at 20 m/s."""
    cfg = env_config(overrides)
    world = World(road, cfg, np.random.default_rng(seed))
    decisions = max(1, ticks // DECISION_TICKS)
    s = world.s + 20.0 * world.dt * np.arange(1, warmup + ticks + decisions * DECISION_TICKS + 1)
    world.commit(s, np.full_like(s, world.d))
    for _ in range(warmup):  # JIT compile and let the traffic settle
        world.tick()
    single = median_per_tick(lambda: world.tick().ticks, ticks)
    # a collision (the ego drives through the traffic) ends a call early: its ticks still count
    in_advance = median_per_tick(lambda: world.advance(DECISION_TICKS).ticks, decisions)
    tr = world.traffic
    # compile / load the standalone traffic kernel on a copy, so the timing below excludes it
    copy.deepcopy(tr, {id(tr.road): tr.road}).step(world.dt, world.s, world.d, world.speed, world.ego_length,
                                                   world.ego_width)

    def traffic_step() -> int:
        tr.step(world.dt, world.s, world.d, world.speed, world.ego_length, world.ego_width)
        return 1

    return in_advance, single, median_per_tick(traffic_step, ticks), tr.count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args, cases = parse_cases(parser, ticks=3000, warmup=200)
    road = Road.default()
    rows = [(f"preset {name}", {"traffic": name}) if count is None else
            (f"{count} cars", {"traffic": name, "vehicles_count": count}) for name, count in cases]
    print(f"world tick on the default loop ({road.length:.0f} m), {args.ticks} ticks each, one core, "
          "medians per call\n")
    print(f"| traffic | cars | tick in a {DECISION_TICKS}-tick advance [µs] | single tick() call [µs] "
          f"| traffic step alone [µs] | {DECISION_TICKS}-tick decision step [ms] |")
    print("|---|---:|---:|---:|---:|---:|")
    for label, overrides in rows:
        in_advance, single, traffic_us, cars = time_ticks(road, overrides, args.ticks, args.warmup)
        print(f"| {label} | {cars} | {in_advance:.1f} | {single:.1f} | {traffic_us:.1f} "
              f"| {in_advance * DECISION_TICKS / 1000:.2f} |")

if __name__ == "__main__":
    main()
