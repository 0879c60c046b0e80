"""Benchmark: the env step of two checkouts of the project, timed in interleaved blocks.

    python benchmarks/paired_steps.py BASE [OTHER] [--traffic medium] [--record-trace] [--blocks 30] [--steps 150]

On a shared or virtual machine the speed of the same code drifts by 10-50 % within minutes, so
two runs of ``env_steps.py`` one after the other cannot tell a 5 % change. This runs one worker
process per checkout (``BASE`` and ``OTHER``, default this one: folders holding ``envs/``, e.g. a
``git worktree add /tmp/base <commit>``), each with its own env, and asks them in turn, alternating
who goes first, for ``--steps`` random behaviours at a time. Both see the same drift, so the
per-block ratio OTHER ÷ BASE of the µs per step is steady where the absolute numbers are not.
Prints the median and the quartiles of both and of the ratio; each checkout's numba cache is
its own (a first run there compiles the kernels, before the timing starts). ``--record-trace``
times the step as every evaluation runs it (``record_trace`` on: the map pose of every car at
every tick, and ``info["trace"]``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
from pathlib import Path

WORKER = """
import sys, time
import numpy as np, gymnasium as gym
import envs  # registers HighwayLoop-v0 from this checkout
env = gym.make("HighwayLoop-v0", config={"traffic": sys.argv[1], "record_trace": sys.argv[2] == "1"})
rng = np.random.default_rng(0)
env.reset(seed=0)
episodes = 0
for _ in range(100):  # warm-up: numba loads (or compiles) the kernels
    env.step(int(rng.integers(5)))
print(envs.__file__, flush=True)
for line in sys.stdin:
    n = int(line)
    start = time.perf_counter()
    for _ in range(n):
        _, _, terminated, truncated, _ = env.step(int(rng.integers(5)))
        if terminated or truncated:
            episodes += 1
            env.reset(seed=episodes)
    print((time.perf_counter() - start) / n * 1e6, flush=True)
"""


def checkout(path: str) -> Path:
    folder = Path(path).resolve()
    if not (folder / "envs" / "__init__.py").is_file():
        sys.exit(f"paired_steps.py: {path} is not a checkout of the project (no envs/__init__.py in it)")
    return folder


def start_worker(folder: Path, traffic: str, record_trace: bool) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(folder), NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-c", WORKER, traffic, "1" if record_trace else "0"], cwd=folder,
                            env=env, text=True, stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    loaded = proc.stdout.readline().strip()
    if not loaded.startswith(str(folder)):
        proc.kill()
        sys.exit(f"paired_steps.py: the worker for {folder} imported envs from {loaded or '(nothing: it failed)'}")
    return proc


def quartiles(values: list[float]) -> tuple[float, float, float]:
    q1, q2, q3 = statistics.quantiles(values, n=4)
    return q1, q2, q3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("base", help="the checkout to compare against (a folder with envs/)")
    parser.add_argument("other", nargs="?", default=str(Path(__file__).resolve().parents[1]),
                        help="the checkout measured against it (default: this one)")
    parser.add_argument("--traffic", default="medium", choices=("light", "medium", "heavy"))
    parser.add_argument("--record-trace", action="store_true", help="record the trace, as evaluations do")
    parser.add_argument("--blocks", type=int, default=30, help="blocks per checkout (default 30)")
    parser.add_argument("--steps", type=int, default=150, help="env steps per block (default 150)")
    args = parser.parse_args()
    if args.blocks < 2 or args.steps < 1:
        parser.error("--blocks must be >= 2 and --steps >= 1")
    folders = [checkout(args.base), checkout(args.other)]
    workers = [start_worker(folder, args.traffic, args.record_trace) for folder in folders]
    times: list[list[float]] = [[], []]
    try:
        for block in range(args.blocks):
            for i in ((0, 1) if block % 2 == 0 else (1, 0)):
                workers[i].stdin.write(f"{args.steps}\n")
                workers[i].stdin.flush()
                times[i].append(float(workers[i].stdout.readline()))
    finally:
        for worker in workers:
            worker.stdin.close()
            worker.wait()
    ratios = [b / a for a, b in zip(*times, strict=True)]
    traced = ", trace recorded" if args.record_trace else ""
    print(f"HighwayLoop-v0 {args.traffic}{traced}, random behaviours, {args.blocks} interleaved blocks of {args.steps} "
          "steps\n")
    print("| checkout | µs per step: median [quartiles] | steps/s at the median |")
    print("|---|---:|---:|")
    for folder, measured in zip(folders, times, strict=True):
        q1, q2, q3 = quartiles(measured)
        print(f"| {folder} | {q2:.0f} [{q1:.0f}, {q3:.0f}] | {1e6 / q2:,.0f} |")
    q1, q2, q3 = quartiles(ratios)
    print(f"\nother ÷ base, µs per step, per block: median {q2:.3f} [{q1:.3f}, {q3:.3f}] "
          f"(the other checkout {1 / q2:.2f}× as fast)")


if __name__ == "__main__":
    main()
