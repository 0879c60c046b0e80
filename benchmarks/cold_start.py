"""Benchmark: the first step on a fresh machine, with numba's on-disk cache empty, then warm.

    python benchmarks/cold_start.py [--traffic medium] [--kernels 15] [--warm-only]

Runs a child process three times: twice with a new, empty, temporary ``NUMBA_CACHE_DIR`` (every
kernel compiles, as on a new machine), once as the env does it (the world's ticks compile in a
helper process meanwhile, ``envs/compile_ahead.py``) and once in one process (the peer,
``HIGHWAY_LOOP_COMPILE_AHEAD=1``); then again with the first run's cache (as on every later run).
Each child times ``import envs``, ``gym.make``, ``reset`` and the first ``step`` (wall time, and
the CPU time of the whole run, the helper's included, which other load on the machine does not
inflate) and prints them; the parent prints the rows, the ratios, and whether the compile notice
went to stderr. ``--kernels N`` also lists the N kernels that took longest to compile in the
one-process run (numba's compile events, each kernel's own time without the kernels it calls).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NOTICE = "compiling the simulator, once per machine"
HELPER_ENV = "HIGHWAY_LOOP_COMPILE_AHEAD"   # envs.compile_ahead.HELPER_ENV (not imported: the child times the import)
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
    from envs import compile_ahead
    if compile_ahead.helper is not None:   # its CPU time counts too: it compiled for this step
        compile_ahead.helper.wait()
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    times["cpu"] = time.process_time() - cpu + children.ru_utime + children.ru_stime
    top = sorted(own.items(), key=lambda kv: -kv[1][0])[:kernels]
    print(json.dumps({"times": times, "kernels": top, "compiled": sum(n for _, n in own.values())}))


def run_child(cache_dir: str | None, traffic: str, kernels: int, helper: bool = True) -> dict:
    """One child with ``cache_dir`` as numba's cache (None: the cache as it is), the world's ticks
    compiled ahead in a helper or not; its figures."""
    environment = dict(os.environ, PYTHONPATH=str(ROOT))
    environment.pop(HELPER_ENV, None)
    if not helper:
        environment[HELPER_ENV] = "1"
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
    with tempfile.TemporaryDirectory(prefix="numba-cold-") as cache_dir, \
            tempfile.TemporaryDirectory(prefix="numba-cold-") as alone_dir:
        cold = run_child(cache_dir, args.traffic, 0)
        alone = run_child(alone_dir, args.traffic, args.kernels, helper=False)
        warm = run_child(cache_dir, args.traffic, 0)
    print_row("empty", cold)
    print_row("1 proc", alone)
    print_row("warm", warm)
    first = cold["times"]["total"]
    print(f"empty: the first step {alone['times']['total'] / first:.2f}x sooner than compiling in one process, "
          f"at {cold['times']['cpu'] / alone['times']['cpu']:.2f}x its CPU time; "
          f"cold / warm: {first / warm['times']['total']:.1f}x; the compile notice printed: "
          f"{'yes' if cold['notice'] and alone['notice'] else 'NO'} with the cache empty, "
          f"{'YES' if warm['notice'] else 'no'} warm")
    if args.kernels:
        print(f"slowest of the {alone['compiled']} compilations in one process (own time, s; specialisations):")
        for name, (spent, count) in alone["kernels"]:
            print(f"  {spent:7.2f}  {count:3d}  {name}")


if __name__ == "__main__":
    main()
