"""Benchmark: environment steps per second, HighwayLoop-v0 against highway-env, in one run.

    python benchmarks/env_steps.py [--seconds 20] [--envs loop-medium highway-fast-20 ...]

Random behaviours, one decision per second, the full 0.02 s tick underneath; highway-env's
``highway-v0`` (50 and 20 cars) and ``highway-fast-v0`` (20 cars) with random meta-actions.
One core, one process; each env is warmed up (numba compiles on first use) and then timed for
about ``--seconds`` seconds of wall time. Prints steps/s and the ratio of the first run
(HighwayLoop-v0 medium by default) to each run. ``--envs`` times a subset (the keys of ``RUNS``),
e.g. for a quick check: ``--seconds 0.2 --envs loop-medium highway-fast-20``.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402


def steps_per_second(env: gym.Env, seconds: float, seed: int = 0) -> tuple[float, int]:
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    for _ in range(5):  # warm-up
        _, _, term, trunc, _ = env.step(int(rng.integers(env.action_space.n)))
        if term or trunc:
            env.reset(seed=seed)
    steps, episodes = 0, 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        _, _, term, trunc, _ = env.step(int(rng.integers(env.action_space.n)))
        steps += 1
        if term or trunc:
            episodes += 1
            env.reset(seed=seed + episodes)
    return steps / (time.perf_counter() - start), steps


# key -> (label, env id, config, what the ratio column calls it when it is the first run)
RUNS = {
    "loop-medium": ("HighwayLoop-v0, medium (167 cars), safety filter on", "HighwayLoop-v0", {"traffic": "medium"},
                    "HighwayLoop-v0 medium"),
    "loop-heavy": ("HighwayLoop-v0, heavy (292 cars), safety filter on", "HighwayLoop-v0", {"traffic": "heavy"},
                   "HighwayLoop-v0 heavy"),
    "loop-medium-unfiltered": ("HighwayLoop-v0, medium, safety filter off", "HighwayLoop-v0",
                               {"traffic": "medium", "safety_filter": False}, "HighwayLoop-v0 unfiltered"),
    "task-work-zone": ("HighwayLoop-work-zone-v0 (a route and two closures, 50 blocks), filter on",
                       "HighwayLoop-work-zone-v0", {}, "HighwayLoop-v0 work-zone"),
    "task-exit-heavy": ("HighwayLoop-exit-heavy-v0 (a route in heavy traffic), filter on", "HighwayLoop-exit-heavy-v0",
                        {}, "HighwayLoop-v0 exit-heavy"),
    "task-ramp-exit": ("HighwayLoop-ramp-exit-v0 (a route past two on-ramps and an off-ramp), filter on",
                       "HighwayLoop-ramp-exit-v0", {}, "HighwayLoop-v0 ramp-exit"),
    "highway-50": ("highway-v0, 50 cars", "highway-v0", {"vehicles_count": 50}, "highway-v0 50 cars"),
    "highway-20": ("highway-v0, 20 cars", "highway-v0", {"vehicles_count": 20}, "highway-v0 20 cars"),
    "highway-fast-20": ("highway-fast-v0, 20 cars", "highway-fast-v0", {"vehicles_count": 20},
                        "highway-fast-v0 20 cars"),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="wall time per env (default 20)")
    parser.add_argument("--envs", nargs="+", choices=list(RUNS), default=list(RUNS), metavar="KEY",
                        help=f"the runs to time, in order (default all: {' '.join(RUNS)})")
    args = parser.parse_args()

    import envs  # noqa: F401
    import highway_env  # noqa: F401

    results = []
    for key in args.envs:
        label, env_id, config, _ = RUNS[key]
        env = gym.make(env_id, config=config)
        rate, steps = steps_per_second(env, args.seconds)
        results.append((label, rate, steps))
        env.close()
    reference = results[0][1]
    print(f"env steps per second, one core, {args.seconds:g} s each (1 step = 1 decision)\n")
    print(f"| env | steps/s | steps timed | {RUNS[args.envs[0]][3]} ÷ this |")
    print("|---|---:|---:|---:|")
    for label, rate, steps in results:
        print(f"| {label} | {rate:,.0f} | {steps:,} | {reference / rate:.1f}× |")


if __name__ == "__main__":
    main()
