"""Benchmark: the first step on a fresh machine, with numba's on-disk cache empty, then warm.

    python benchmarks/cold_start.py [--traffic medium] [--kernels 15] [--warm-only]

Runs a child process twice with one new, temporary ``NUMBA_CACHE_DIR``: the first time the cache
is empty (every kernel compiles, as on a new machine), the second time it holds what the first
run wrote (as on every later run). Each child times ``import envs``, ``gym.make``, ``reset`` and
the first ``step`` (wall time, and the CPU time of the whole run, which other load on the machine
does not inflate) and prints them; the parent prints both rows, their ratio, and whether the
compile notice went to stderr. ``--kernels N`` also lists the N kernels that took longest to
compile in the cold run (numba's compile events, each kernel's own time without the kernels it
calls, in wall time).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NOTICE = "compiling the simulator, once per machine"
PHASES = ("import", "make", "reset", "step")


def child(traffic: str, kernels: int) -> None:
    """Time the phases in this process and print them as one JSON line (the last line of stdout)."""
    own: dict[str, tuple[float, int]] = {}
    if kernels:
        from numba.core import event

        class Recorder(event.Listener):
            """Each dispatcher's compile time less the time of the compiles nested in it."""

            def __init__(self) -> None:
                self.stack: list[list] = []

            def on_start(self, ev: event.Event) -> None:
                self.stack.append([ev.data["dispatcher"], time.perf_counter(), 0.0])

            def on_end(self, ev: event.Event) -> None:
                dispatcher, start, nested = self.stack.pop()
                spent = time.perf_counter() - start
                name = f"{dispatcher.py_func.__module__}.{dispatcher.py_func.__qualname__}"
                total, count = own.get(name, (0.0, 0))
                own[name] = (total + spent - nested, count + 1)
                if self.stack:
                    self.stack[-1][2] += spent

        event.register("numba:compile", Recorder())
    times: dict[str, float] = {}
    start, cpu = time.perf_counter(), time.process_time()
    import gymnasium as gym

    import envs  # noqa: F401  (registers HighwayLoop-v0)
    times["import"] = time.perf_counter() - start
    mark = time.perf_counter()
    env = gym.make("HighwayLoop-v0", config={"traffic": traffic})
    times["make"] = time.perf_counter() - mark
    mark = time.perf_counter()
    env.reset(seed=0)
    times["reset"] = time.perf_counter() - mark
    mark = time.perf_counter()
    env.step(0)
    times["step"] = time.perf_counter() - mark
    times["total"] = time.perf_counter() - start
    times["cpu"] = time.process_time() - cpu
    top = sorted(own.items(), key=lambda kv: -kv[1][0])[:kernels]
    print(json.dumps({"times": times, "kernels": top, "compiled": sum(n for _, n in own.values())}))


def run_child(cache_dir: str | None, traffic: str, kernels: int) -> dict:
    """One child with ``cache_dir`` as numba's cache (None: the cache as it is); its figures."""
    environment = dict(os.environ, PYTHONPATH=str(ROOT))
    if cache_dir is not None:
        environment["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run([sys.executable, __file__, "--child", "--traffic", traffic, "--kernels", str(kernels)],
                         env=environment, cwd=ROOT, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"cold_start: the child failed:\n{out.stderr}")
    row = json.loads(out.stdout.strip().splitlines()[-1])
    row["notice"] = NOTICE in out.stderr
    return row


def print_row(label: str, row: dict) -> None:
    t = row["times"]
    print(f"{label:6s} " + " ".join(f"{t[p]:8.2f}" for p in PHASES) + f" {t['total']:8.2f} {t['cpu']:8.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--traffic", default="medium", help="the traffic preset of the env (default medium)")
    parser.add_argument("--kernels", type=int, default=0, help="list the N slowest kernels to compile (default 0)")
    parser.add_argument("--warm-only", action="store_true",
                        help="time one run on numba's cache as it is (a quick check that the script works)")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.kernels < 0:
        parser.error(f"--kernels must be >= 0, got {args.kernels}")
    if args.child:  # (before anything is imported: the child times the import)
        child(args.traffic, args.kernels)
        return
    from envs.sim.traffic_config import traffic_settings  # (no kernel compiles at import)
    try:
        traffic_settings(args.traffic)
    except ValueError as error:
        parser.error(f"--traffic: {error}")
    print(f"{'cache':6s} " + " ".join(f"{p:>8s}" for p in PHASES) + f" {'total':>8s} {'cpu':>8s}  [s]")
    if args.warm_only:
        print_row("as is", run_child(None, args.traffic, args.kernels))
        return
    with tempfile.TemporaryDirectory(prefix="numba-cold-") as cache_dir:
        cold = run_child(cache_dir, args.traffic, args.kernels)
        warm = run_child(cache_dir, args.traffic, 0)
    print_row("empty", cold)
    print_row("warm", warm)
    print(f"cold / warm: {cold['times']['total'] / warm['times']['total']:.1f}x; the compile notice printed: "
          f"{'yes' if cold['notice'] else 'NO'} with the cache empty, {'YES' if warm['notice'] else 'no'} warm")
    if args.kernels:
        print(f"slowest of the {cold['compiled']} compilations (own time, s; specialisations):")
        for name, (spent, count) in cold["kernels"]:
            print(f"  {spent:7.2f}  {count:3d}  {name}")


if __name__ == "__main__":
    main()
