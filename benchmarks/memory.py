"""Benchmark: the memory of HighwayLoop-v0 — one env, 8 envs in sync and async vector envs, and
the worker processes of a long evaluation.

    python benchmarks/memory.py [--num-envs 8] [--steps 50] [--traffic medium heavy]
    python benchmarks/memory.py --setups none --evaluate-episodes 300 --jobs 2 --drivers idm fsm random

``--evaluate-episodes N`` drives N short episodes per driver (``--time-limit`` simulated seconds,
seeds 0, 1, ...) over ``--jobs`` workers of ``highway-loop evaluate``'s local backend
(``training.evaluation.local_backend``), each worker reading its own RSS after every episode:
the table gives each worker's RSS after its first episode (the stack imported, the kernels
loaded: its start), halfway, after its last, the most, and the last against the start and
against halfway. A worker whose
memory is flat ends within a few per cent of its start however many episodes it drove.

Each setup is measured in a fresh Python process (so one setup's memory never counts in the
next): it imports the stack, notes its resident set size (RSS, "imports"), builds the env(s),
resets them (seed 0) and drives ``--steps`` random steps (numba kernels loaded, traces and
caches allocated), then reads its RSS again. An async vector env also counts its worker
processes: their RSS summed is an upper bound (forked workers share the parent's pages until
they write them), their proportional set size (PSS, each shared page split among the processes
that map it) summed is the fair total. Linux only (``/proc``). Prints MB (10⁶ bytes).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

MB = 1e6  # bytes


def _proc_kib(pid: int, file: str, field: str) -> float | None:
    """A ``field:  N kB`` line of ``/proc/<pid>/<file>``, in bytes (None where the kernel lacks it)."""
    try:
        for line in Path(f"/proc/{pid}/{file}").read_text().splitlines():
            if line.startswith(field + ":"):
                return 1024.0 * float(line.split()[1])
    except OSError:
        return None
    return None


def rss(pid: int) -> float:
    """Resident set size of a process [bytes]."""
    return _proc_kib(pid, "status", "VmRSS")


def pss(pid: int) -> float | None:
    """Proportional set size of a process [bytes]: its private pages plus its share of shared ones."""
    return _proc_kib(pid, "smaps_rollup", "Pss")


def measure(setup: str, num_envs: int, steps: int, traffic: str) -> dict:
    """Run one setup in this process (``one``, ``sync`` or ``async``): memory in bytes."""
    import gymnasium as gym
    import numpy as np

    import envs  # noqa: F401  (registers HighwayLoop-v0)
    import envs.env  # noqa: F401  (the whole stack, so that "imports" holds every module)

    me = os.getpid()
    before = rss(me)
    config = {"traffic": traffic}
    if setup == "one":
        env = gym.make("HighwayLoop-v0", config=config)
        rng = np.random.default_rng(0)
        env.reset(seed=0)
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(int(rng.integers(5)))
            if terminated or truncated:
                env.reset()
        workers = []
    else:
        env = gym.make_vec("HighwayLoop-v0", num_envs=num_envs, vectorization_mode=setup, config=config)
        env.action_space.seed(0)
        env.reset(seed=0)
        for _ in range(steps):
            env.step(env.action_space.sample())  # autoreset at episode ends
        workers = [p.pid for p in env.processes] if setup == "async" else []
    after = rss(me)
    result = {"imports": before, "rss": after, "pss": pss(me),
              "workers_rss": sum(rss(p) for p in workers), "workers_pss": sum(pss(p) or 0.0 for p in workers),
              "workers": len(workers)}
    env.close()
    return result


def measured_task(task):
    """One evaluation episode in a worker, and the worker's pid and RSS after it."""
    from training.evaluation.tasks import run_task

    result = run_task(task)
    return result.row["agent"], os.getpid(), rss(os.getpid())


def evaluate_memory(episodes: int, jobs: int, drivers: list[str], traffic: str, time_limit: float) -> dict:
    """Each worker's RSS [bytes] after each of its episodes: pid -> list, in the order driven."""
    import agents
    from training.evaluation.evaluate import load_benchmark, parse_agents, resolve_env
    from training.evaluation.local_backend import LocalBackend
    from training.evaluation.tasks import EpisodeTask

    specs = parse_agents(drivers, agents.available())
    env_cfg = resolve_env(load_benchmark(), traffic=traffic, env_sets=[f"time_limit={time_limit}"])
    tasks = [EpisodeTask(i, spec, e, e, env_cfg, False, "HighwayLoop-v0")
             for e in range(episodes) for i, spec in enumerate(specs)]
    series: dict[int, list[float]] = {}
    backend = LocalBackend(jobs, run=measured_task)
    for _, pid, size in backend.episodes(tasks):
        series.setdefault(pid, []).append(size)
    if backend.failed:
        raise SystemExit(f"memory.py: {len(backend.failed)} episodes failed: {backend.failed[0]['error']}")
    return series


def print_evaluate_memory(series: dict, args: argparse.Namespace) -> None:
    total = sum(len(v) for v in series.values())
    print(f"\nRSS of each evaluate worker over {total} episodes ({args.evaluate_episodes} per driver of "
          f"{' '.join(args.drivers)}, {args.traffic[0]} traffic, {args.time_limit:g} s each, --jobs {args.jobs}), MB\n")
    print("| worker | episodes | after the first | halfway | after the last | most | last − first | last − halfway |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for k, sizes in enumerate(series[pid] for pid in sorted(series)):
        first, half, last = sizes[0], sizes[len(sizes) // 2], sizes[-1]
        print(f"| {k + 1} | {len(sizes)} | {first / MB:,.1f} | {half / MB:,.1f} | {last / MB:,.1f} | "
              f"{max(sizes) / MB:,.1f} | {(last - first) / MB:+,.1f} ({100 * (last - first) / first:+.1f} %) | "
              f"{(last - half) / MB:+,.1f} ({100 * (last - half) / half:+.1f} %) |", flush=True)
    print("\nafter the first: the worker's start (the stack imported, the kernels loaded); halfway: after half "
          "its episodes. A leak grows the second half as much as the first.")


def run_in_fresh_process(setup: str, num_envs: int, steps: int, traffic: str) -> dict:
    out = subprocess.run([sys.executable, __file__, "--child", setup, "--num-envs", str(num_envs),
                          "--steps", str(steps), "--traffic", traffic],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=8, help="envs in each vector env (default 8)")
    parser.add_argument("--steps", type=int, default=50, help="random steps driven before measuring (default 50)")
    parser.add_argument("--traffic", nargs="+", default=["medium", "heavy"], help="traffic presets (default medium heavy)")
    parser.add_argument("--setups", choices=["all", "none"], default="all",
                        help="measure the env setups (all, the default) or skip them (none)")
    parser.add_argument("--evaluate-episodes", type=int, default=0, metavar="N",
                        help="also drive N episodes per driver over evaluate workers and follow their RSS")
    parser.add_argument("--jobs", type=int, default=2, help="evaluate workers (default 2)")
    parser.add_argument("--drivers", nargs="+", default=["idm", "fsm", "random"], help="evaluate drivers")
    parser.add_argument("--time-limit", type=float, default=10.0, help="simulated seconds of an evaluate episode")
    parser.add_argument("--child", choices=["one", "sync", "async"], help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(measure(args.child, args.num_envs, args.steps, args.traffic[0])))
        return
    if args.setups == "all":
        measure_setups(args)
    if args.evaluate_episodes > 0:
        print_evaluate_memory(evaluate_memory(args.evaluate_episodes, args.jobs, args.drivers, args.traffic[0],
                                              args.time_limit), args)


def measure_setups(args: argparse.Namespace) -> None:
    """The table of the env setups, each in a fresh process."""
    n = args.num_envs
    print(f"memory of HighwayLoop-v0 after reset and {args.steps} random steps, each setup in a fresh process, MB\n")
    print("| traffic | setup | processes | RSS | over imports | RSS summed | PSS summed |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for traffic in args.traffic:
        for setup, label in (("one", "1 env"), ("sync", f"{n} envs, sync"), ("async", f"{n} envs, async")):
            m = run_in_fresh_process(setup, n, args.steps, traffic)
            total_rss = m["rss"] + m["workers_rss"]
            total_pss = (m["pss"] + m["workers_pss"]) if m["pss"] is not None else None
            print(f"| {traffic} | {label} | {1 + m['workers']} | {m['rss'] / MB:,.0f} | "
                  f"{(m['rss'] - m['imports']) / MB:,.0f} | {total_rss / MB:,.0f} | "
                  f"{'n/a' if total_pss is None else f'{total_pss / MB:,.0f}'} |", flush=True)
    print("\nRSS: the main process; over imports: its RSS less that after importing the stack; "
          "summed: the main process and the async workers (RSS double-counts shared pages, PSS does not)")


if __name__ == "__main__":
    main()
