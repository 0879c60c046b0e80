"""Benchmark: env steps per second of HighwayLoop-v0 in Gymnasium's vector envs against one env.

    python benchmarks/vector_steps.py [--seconds 10] [--sync 1 4 8] [--async 2 4 8] [--traffic medium]

Random behaviours, seed 0, autoreset at episode ends. One env is stepped in a plain loop; the
vector envs come from ``gymnasium.make_vec(..., vectorization_mode="sync" | "async")``. Each
setup is warmed up and then timed for about ``--seconds`` of wall time. Prints env steps/s (a
vector step of N envs is N env steps), µs per env step, and for the sync vector env its
overhead: the wall time less the time spent inside the envs' own ``step`` and ``reset`` (the
info merge, the observation batching, the loop over the envs), per env step and as a share.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

WARMUP = 5  # steps before timing (numba loads its kernels on first use)


class TimedEnv(gym.Wrapper):
    """Adds up the wall time spent inside the wrapped env's ``step`` and ``reset`` [s]."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.inside = 0.0

    def step(self, action):
        start = time.perf_counter()
        out = self.env.step(action)
        self.inside += time.perf_counter() - start
        return out

    def reset(self, **kwargs):
        start = time.perf_counter()
        out = self.env.reset(**kwargs)
        self.inside += time.perf_counter() - start
        return out


def timed_calls(call, seconds: float, on_start=None) -> tuple[int, float]:
    """``call()`` WARMUP times, then ``on_start()`` and ``call()`` again for about ``seconds``:
    (calls timed, their wall time [s])."""
    for _ in range(WARMUP):
        call()
    if on_start is not None:
        on_start()
    calls, start = 0, time.perf_counter()
    while calls == 0 or time.perf_counter() - start < seconds:
        call()
        calls += 1
    return calls, time.perf_counter() - start


def single_env_rate(config: dict, seconds: float) -> tuple[float, int]:
    """(env steps/s, steps timed) of one env in a plain loop."""
    env = gym.make("HighwayLoop-v0", config=config)
    rng = np.random.default_rng(0)
    env.reset(seed=0)

    def step() -> None:
        _, _, terminated, truncated, _ = env.step(int(rng.integers(5)))
        if terminated or truncated:
            env.reset()

    steps, wall = timed_calls(step, seconds)
    env.close()
    return steps / wall, steps


def vector_rate(mode: str, num_envs: int, config: dict, seconds: float) -> tuple[float, int, float | None]:
    """(env steps/s, env steps timed, share of the wall time spent inside the envs) of a vector
    env; the share only for ``sync`` (the async envs run in other processes)."""
    timed = mode == "sync"
    envs_ = gym.make_vec("HighwayLoop-v0", num_envs=num_envs, vectorization_mode=mode,
                         wrappers=[TimedEnv] if timed else [], config=config)
    rng = np.random.default_rng(0)
    envs_.reset(seed=0)

    def restart_clocks() -> None:
        for e in envs_.envs:
            e.inside = 0.0

    steps, wall = timed_calls(lambda: envs_.step(rng.integers(5, size=num_envs)), seconds,
                              restart_clocks if timed else None)
    inside = sum(e.inside for e in envs_.envs) / wall if timed else None
    envs_.close()
    return steps * num_envs / wall, steps * num_envs, inside


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="wall time per setup (default 10)")
    parser.add_argument("--sync", nargs="*", type=int, default=[1, 4, 8], help="sync vector env sizes (default 1 4 8)")
    parser.add_argument("--async", dest="async_", nargs="*", type=int, default=[2, 4, 8],
                        help="async vector env sizes (default 2 4 8)")
    parser.add_argument("--traffic", default="medium", help="traffic preset (default medium)")
    args = parser.parse_args()

    import envs  # noqa: F401  (registers HighwayLoop-v0)

    config = {"traffic": args.traffic}
    reference, steps = single_env_rate(config, args.seconds)
    rows = [("1 env, plain loop", reference, steps, None)]
    rows += [(f"sync, {n} env{'s' * (n > 1)}", *vector_rate("sync", n, config, args.seconds)) for n in args.sync]
    rows += [(f"async, {n} env{'s' * (n > 1)}", *vector_rate("async", n, config, args.seconds)) for n in args.async_]
    print(f"HighwayLoop-v0 {args.traffic}, random behaviours, {os.cpu_count()} cores, {args.seconds:g} s each\n")
    print("| setup | env steps/s | env steps timed | µs per env step | ÷ 1 env | sync overhead µs per env step | "
          "sync overhead share |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for label, rate, timed, inside in rows:
        overhead = ("—", "—") if inside is None else (f"{1e6 * (1.0 - inside) / rate:,.0f}", f"{1.0 - inside:.1%}")
        print(f"| {label} | {rate:,.0f} | {timed:,} | {1e6 / rate:,.0f} | {rate / reference:.2f}× | "
              f"{overhead[0]} | {overhead[1]} |")


if __name__ == "__main__":
    main()
