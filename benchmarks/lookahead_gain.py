"""Benchmark: how much further than the FSM the privileged ``lookahead`` reference gets, and its cost.

    python benchmarks/lookahead_gain.py [--scenarios slow heavy ...] [--seeds 31000 31001 ...]
        [--laps-per-scenario N --first-seed 31000] [--drivers fsm lookahead idm] [--jobs 2]
        [--set horizon=20 --set penalties.lane_change=3] [--time-limit S] [--out rows.csv]
    python benchmarks/lookahead_gain.py --table rows.csv      # the tables of a (partial) run

Every scenario of ``configs/scenarios.yaml`` (all by default; the env config ``highway-loop
evaluate --suite`` gives it, one lap) is driven on every seed by each driver: a paired
comparison, the same seeds for every driver. Per scenario it prints the mean speeds of fsm,
lookahead and idm, the paired difference lookahead − fsm with its 95 % Student-t interval, the
least and largest difference, incidents, overrides and lane changes, and what lookahead cost: CPU
ms per decision, CPU s per lap, new rollouts and decision periods driven on the copy per
decision. Below the table, each scenario's paired differences seed by seed.

Laps run seed by seed (every scenario of one seed, then the next seed), and ``--out`` writes each
lap's row as soon as it is driven: a run stopped early leaves the same number of seeds in every
scenario, and ``--table`` prints its tables. Episodes run over ``--jobs`` spawned processes; CPU
times are per process (less noisy under load than wall times, not free of it).
"""

from __future__ import annotations

import argparse
import csv
import math
import multiprocessing as mp
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

FIELDS = ("scenario", "seed", "driver", "mph", "incidents", "overrides", "lane_changes", "decisions", "cpu_s",
          "rollouts", "periods", "restarts", "plan_changes")


def env_configs(scenarios: list[str], time_limit: float | None) -> dict[str, dict]:
    """The env config of each scenario, as ``highway-loop evaluate --suite`` builds it."""
    from envs.scenarios import load_suite
    from training.evaluation.evaluate import load_benchmark, suite_env_configs

    sets = [] if time_limit is None else [f"time_limit={time_limit}"]
    return suite_env_configs(load_benchmark(), load_suite().select(scenarios=scenarios), env_sets=sets)


def run(task: tuple) -> dict:
    """One lap of one driver: what it measured, and its CPU cost."""
    import agents
    from training.evaluation.rollout import run_episode
    from training.overrides import assign, parse_assignments

    scenario, config, seed, driver, sets = task
    overrides: dict = {}
    for path, value in parse_assignments(sets, "--set"):
        assign(overrides, path, value)
    agent = agents.make(driver, **overrides) if driver == "lookahead" else agents.make(driver)
    started = time.process_time()
    result = run_episode(agent, seed, config)
    cpu = time.process_time() - started
    stats = getattr(agent, "stats", {})
    return {"scenario": scenario, "seed": seed, "driver": driver, "mph": result.mean_speed_mph,
            "incidents": result.incidents, "overrides": result.overrides, "lane_changes": result.lane_changes,
            "decisions": stats.get("decisions", result.steps), "cpu_s": cpu, "rollouts": stats.get("rollouts", 0),
            "periods": stats.get("periods", 0), "restarts": stats.get("restarts", 0),
            "plan_changes": stats.get("plan_changes", 0)}


def paired(diff: np.ndarray) -> tuple[float, float]:
    """Mean and 95 % Student-t half-width of paired differences (nan half-width for one)."""
    from scipy import stats

    if len(diff) < 2:
        return float(diff.mean()), math.nan
    return float(diff.mean()), float(stats.t.ppf(0.975, len(diff) - 1) * diff.std(ddof=1) / math.sqrt(len(diff)))


def table(rows: list[dict], scenarios: list[str]) -> str:
    """Per scenario, the seeds every driver drove: speeds, lookahead − fsm paired, and the cost."""
    head = ("| scenario | seeds | fsm [mph] | lookahead [mph] | lookahead − fsm [mph] | min | max | idm [mph] "
            "| incidents fsm / look | overrides fsm / look | lane changes fsm / look | CPU ms / decision "
            "| CPU s / lap | rollouts / decision | periods / decision | plan changes / lap |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    seed_lines = []
    for scenario in scenarios:
        laps = {(r["driver"], int(r["seed"])): r for r in rows if r["scenario"] == scenario}
        drivers = sorted({d for d, _ in laps})
        seeds = sorted(s for s in {s for _, s in laps} if all((d, s) in laps for d in drivers))
        if "fsm" not in drivers or "lookahead" not in drivers or not seeds:
            continue
        line, seed_line = scenario_lines(scenario, laps, drivers, seeds)
        lines.append(line)
        seed_lines.append(seed_line)
    return "\n".join(lines + seed_lines)


def scenario_lines(scenario: str, laps: dict[tuple[str, int], dict], drivers: list[str],
                   seeds: list[int]) -> tuple[str, str]:
    """One scenario's table line and its line of paired differences per seed, from ``laps``
    (keyed by driver and seed) over the ``seeds`` every one of ``drivers`` drove."""

    def avg(driver: str, key: str) -> float:
        return float(np.mean([float(laps[driver, s][key]) for s in seeds])) if driver in drivers else math.nan

    def per_decision(key: str) -> float:
        return sum(float(laps["lookahead", s][key]) for s in seeds) / sum(
            float(laps["lookahead", s]["decisions"]) for s in seeds)

    diff = np.array([float(laps["lookahead", s]["mph"]) - float(laps["fsm", s]["mph"]) for s in seeds])
    mean, half = paired(diff)
    line = (f"| {scenario} | {len(seeds)} | {avg('fsm', 'mph'):.2f} | {avg('lookahead', 'mph'):.2f} | "
            f"{mean:+.2f} ± {half:.2f} | {diff.min():+.2f} | {diff.max():+.2f} | {avg('idm', 'mph'):.2f} | "
            f"{avg('fsm', 'incidents'):.2f} / {avg('lookahead', 'incidents'):.2f} | "
            f"{avg('fsm', 'overrides'):.1f} / {avg('lookahead', 'overrides'):.1f} | "
            f"{avg('fsm', 'lane_changes'):.1f} / {avg('lookahead', 'lane_changes'):.1f} | "
            f"{1e3 * per_decision('cpu_s'):.0f} | {avg('lookahead', 'cpu_s'):.1f} | "
            f"{per_decision('rollouts'):.1f} | {per_decision('periods'):.0f} | "
            f"{avg('lookahead', 'plan_changes'):.1f} |")
    return line, f"{scenario}, seeds {seeds[0]}..{seeds[-1]}: " + " ".join(f"{d:+.2f}" for d in diff)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=None, help="names in configs/scenarios.yaml (default: all)")
    parser.add_argument("--seeds", nargs="+", type=int, default=None)
    parser.add_argument("--laps-per-scenario", type=int, default=4, help="seeds first-seed ... when --seeds is not given")
    parser.add_argument("--first-seed", type=int, default=31000)
    parser.add_argument("--drivers", nargs="+", default=["fsm", "lookahead", "idm"])
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a configs/lookahead.yaml setting (dotted for nested keys)")
    parser.add_argument("--time-limit", type=float, default=None, help="s per episode (default: the suite's)")
    parser.add_argument("--out", default=None, help="write every lap's row to this CSV file as it is driven")
    parser.add_argument("--table", default=None, metavar="CSV", help="print the tables of the rows in CSV and stop")
    args = parser.parse_args()
    if args.table is not None:
        with open(args.table, newline="") as f:
            rows = list(csv.DictReader(f))
        print(table(rows, list(dict.fromkeys(r["scenario"] for r in rows))))
        return
    from envs.scenarios import load_suite

    scenarios = args.scenarios or list(load_suite().scenarios)
    configs = env_configs(scenarios, args.time_limit)
    seeds = args.seeds or list(range(args.first_seed, args.first_seed + args.laps_per_scenario))
    tasks = [(sc, configs[sc], seed, driver, args.set) for seed in seeds for sc in scenarios for driver in args.drivers]
    started = time.perf_counter()
    out = open(args.out, "w", newline="") if args.out is not None else None
    writer = csv.DictWriter(out, fieldnames=FIELDS) if out is not None else None
    if writer is not None:
        writer.writeheader()
    rows = []
    with mp.get_context("spawn").Pool(args.jobs) if args.jobs > 1 else _Serial() as pool:
        for row in pool.imap(run, tasks, chunksize=1):
            rows.append(row)
            if writer is not None:
                writer.writerow(row)
                out.flush()
    if out is not None:
        out.close()
    print(f"lookahead {' '.join(args.set) or '(configs/lookahead.yaml)'}; seeds {seeds[0]}..{seeds[-1]}")
    print(table(rows, scenarios))
    print(f"{len(tasks)} laps in {time.perf_counter() - started:.0f} s wall over {args.jobs} process(es)")


class _Serial:
    """``--jobs 1``: the pool's ``imap`` in this process."""

    def __enter__(self) -> "_Serial":
        return self

    def __exit__(self, *exc) -> None:
        return None

    @staticmethod
    def imap(fn, tasks, chunksize: int = 1):
        return map(fn, tasks)


if __name__ == "__main__":
    main()
