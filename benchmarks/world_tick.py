"""Benchmark: the cost of one 0.02 s world tick (traffic IDM + MOBIL, ego, collision check).

    python benchmarks/world_tick.py [--ticks 3000] [--warmup 200] [--presets light medium heavy]
                                    [--cars 20 100 300 1000]   (see tick_cases.py)

Prints µs per tick at the density presets and for fixed car counts (medium drivers) on the
default loop, on one core, after a warm-up (numba compiles on first use), and the cost of a
1 s decision step of 50 ticks. ``--ticks 20 --warmup 5 --presets light --cars`` runs in seconds.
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


def time_ticks(road: Road, overrides: dict, ticks: int, warmup: int = 200,
               seed: int = 0) -> tuple[float, float, int]:
    """µs per world tick and per traffic step alone; the ego keeps lane 1 at 20 m/s."""
    cfg = env_config(overrides)
    world = World(road, cfg, np.random.default_rng(seed))
    s = world.s + 20.0 * world.dt * np.arange(1, ticks + warmup + 1)
    world.commit(s, np.full_like(s, world.d))
    for _ in range(warmup):  # JIT compile and let the traffic settle
        world.tick()
    start = time.perf_counter()
    for _ in range(ticks):
        world.tick()
    total = time.perf_counter() - start
    tr = world.traffic
    # compile / load the standalone traffic kernel on a copy, so the timing below excludes it
    copy.deepcopy(tr, {id(tr.road): tr.road}).step(world.dt, world.s, world.d, world.speed, world.ego_length,
                                                   world.ego_width)
    start = time.perf_counter()
    for _ in range(ticks):
        tr.step(world.dt, world.s, world.d, world.speed, world.ego_length, world.ego_width)
    traffic_only = time.perf_counter() - start
    return total / ticks * 1e6, traffic_only / ticks * 1e6, tr.count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args, cases = parse_cases(parser, ticks=3000, warmup=200)
    road = Road.default()
    rows = [(f"preset {name}", {"traffic": name}) if count is None else
            (f"{count} cars", {"traffic": name, "vehicles_count": count}) for name, count in cases]
    print(f"world tick on the default loop ({road.length:.0f} m), {args.ticks} ticks each, one core\n")
    print("| traffic | cars | world tick [µs] | traffic step alone [µs] | 50-tick decision step [ms] |")
    print("|---|---:|---:|---:|---:|")
    for label, overrides in rows:
        world_us, traffic_us, cars = time_ticks(road, overrides, args.ticks, args.warmup)
        print(f"| {label} | {cars} | {world_us:.1f} | {traffic_us:.1f} | {world_us * 50 / 1000:.2f} |")


if __name__ == "__main__":
    main()
