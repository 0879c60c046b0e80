"""Benchmark: what a copy of HighwayLoop-v0 costs, snapshot API against deepcopy and pickle.

    python benchmarks/copy_cost.py [--repeat 2000] [--traffic medium heavy]

For each traffic preset the env is reset (seed 0) and driven 20 random steps, then each way of
copying it is timed over ``--repeat`` calls (median of 5 batches, µs per call): the snapshot
round trip ``set_state(get_state())`` and each half, ``copy.deepcopy`` of the unwrapped env and
of the ``gymnasium.make`` wrapper stack, a pickle round trip and its size; one env step for
scale. A tree without ``get_state`` (before the snapshot API) prints "—" there, so the same
script times the code before and after a change.
"""

from __future__ import annotations

import argparse
import copy
import os
import pickle
import statistics
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402


def micros(call, repeat: int) -> float:
    """Median over 5 batches of ``repeat // 5`` calls, µs per call."""
    call()
    batch = max(repeat // 5, 1)
    times = []
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(batch):
            call()
        times.append((time.perf_counter() - start) / batch)
    return 1e6 * statistics.median(times)


def costs(traffic: str, repeat: int) -> dict[str, float | None]:
    env = gym.make("HighwayLoop-v0", config={"traffic": traffic})
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(20):
        env.step(int(rng.integers(5)))
    sim = env.unwrapped
    out: dict[str, float | None] = dict.fromkeys(("round trip", "get_state", "set_state"))
    if hasattr(sim, "get_state"):
        state = sim.get_state()
        out["round trip"] = micros(lambda: sim.set_state(sim.get_state()), repeat)
        out["get_state"] = micros(sim.get_state, repeat)
        out["set_state"] = micros(lambda: sim.set_state(state), repeat)
    few = max(repeat // 10, 5)
    out["deepcopy(env.unwrapped)"] = micros(lambda: copy.deepcopy(sim), few)
    out["deepcopy(env)"] = micros(lambda: copy.deepcopy(env), few)
    out["pickle round trip"] = micros(lambda: pickle.loads(pickle.dumps(sim)), few)
    out["pickle kB"] = len(pickle.dumps(sim)) / 1e3
    twin = copy.deepcopy(sim)
    out["one step"] = micros(lambda: twin.step(0), few)
    out["cars"] = float(sim.world.traffic.count)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=2000, help="calls per snapshot timing (default 2000)")
    parser.add_argument("--traffic", nargs="+", default=["medium", "heavy"], help="presets (default medium heavy)")
    args = parser.parse_args()

    import envs  # noqa: F401

    rows = [(traffic, costs(traffic, args.repeat)) for traffic in args.traffic]
    keys = [k for k in rows[0][1] if k != "cars"]
    print("cost of copying HighwayLoop-v0 after 20 steps, µs per call (median of 5 batches), one core\n")
    print("| traffic | cars | " + " | ".join(keys) + " |")
    print("|---|---:|" + "---:|" * len(keys))
    for traffic, c in rows:
        cells = ["—" if c[k] is None else f"{c[k]:,.0f}" for k in keys]
        print(f"| {traffic} | {c['cars']:.0f} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
