"""Benchmark: the cost of one 0.02 s world tick (traffic IDM + MOBIL, ego, collision check).

    python benchmarks/world_tick.py [--ticks 3000]

Prints µs per tick at the light / medium / heavy presets and for 20, 100, 300, 1000 cars on the
default loop, on one core, after a warm-up (numba compiles on first use), and the cost of a
1 s decision step of 50 ticks.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from envs.config import env_config  # noqa: E402
from envs.sim.road import Road  # noqa: E402
from envs.sim.world import World  # noqa: E402


def time_ticks(road: Road, overrides: dict, ticks: int, seed: int = 0) -> tuple[float, float, int]:
    """µs per world tick and per traffic step alone; the ego keeps lane 1 at 20 m/s."""
    cfg = env_config(overrides)
    world = World(road, cfg, np.random.default_rng(seed))
    s = world.s + 20.0 * world.dt * np.arange(1, ticks + 201)
    world.commit(s, np.full_like(s, world.d))
    for _ in range(200):  # warm-up: JIT compile and let traffic settle
        world.tick()
    start = time.perf_counter()
    for _ in range(ticks):
        world.tick()
    total = time.perf_counter() - start
    tr = world.traffic
    start = time.perf_counter()
    for _ in range(ticks):
        tr.step(world.dt, world.s, world.d, world.speed, world.ego_length, world.ego_width)
    traffic_only = time.perf_counter() - start
    return total / ticks * 1e6, traffic_only / ticks * 1e6, tr.count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=3000)
    args = parser.parse_args()
    road = Road.default()
    rows = [(f"preset {name}", {"traffic": name}) for name in ("light", "medium", "heavy")]
    rows += [(f"{n} cars", {"traffic": "medium", "vehicles_count": n}) for n in (20, 100, 300, 1000)]
    print(f"world tick on the default loop ({road.length:.0f} m), {args.ticks} ticks each, one core\n")
    print("| traffic | cars | world tick [µs] | traffic step alone [µs] | 50-tick decision step [ms] |")
    print("|---|---:|---:|---:|---:|")
    for label, overrides in rows:
        world_us, traffic_us, cars = time_ticks(road, overrides, args.ticks)
        print(f"| {label} | {cars} | {world_us:.1f} | {traffic_us:.1f} | {world_us * 50 / 1000:.2f} |")


if __name__ == "__main__":
    main()
