"""Benchmark: how much further than the FSM the privileged ``lookahead`` reference gets, and its cost.

    python benchmarks/lookahead_gain.py [--scenarios heavy slow] [--seeds 40000 40001 ...]
        [--jobs 2] [--set horizon=20 --set penalties.lane_change=3] [--time-limit S] [--out rows.csv]

For every scenario and seed the FSM and ``lookahead`` each drive one lap (the episode of
``training.evaluation.rollout.run_episode``, judged from its trace) on the same seed: a paired
comparison. Per scenario it prints both mean speeds, the paired difference with its 95 %
Student-t interval, the least and largest difference, incidents, overrides and lane changes of
each, and what a lookahead decision cost: wall ms, new rollouts and decision periods driven on the
copy. ``slow`` is medium density with desired speeds of 30–50 mph (the scenario where the issue
found the drivers spread out); ``light``, ``medium``, ``heavy`` are the traffic presets.
Below the table, each scenario's paired differences seed by seed; ``--out`` writes every lap's row
as CSV. Episodes run over ``--jobs`` spawned processes; wall times are per process (noisy under load).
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

SCENARIOS = {"light": "light", "medium": "medium", "heavy": "heavy",
             "slow": {"preset": "medium", "drivers": {"desired_speed_mph": [30.0, 50.0]}}}


def run(task: tuple) -> dict:
    """One lap of one driver: what it measured, and its cost per decision."""
    import agents
    from training.evaluation.rollout import run_episode
    from training.overrides import assign, parse_assignments

    scenario, seed, driver, sets, time_limit = task
    overrides: dict = {}
    for path, value in parse_assignments(sets, "--set"):
        assign(overrides, path, value)
    agent = agents.make(driver, **overrides) if driver == "lookahead" else agents.make(driver)
    config = {"traffic": SCENARIOS[scenario]}
    if time_limit is not None:
        config["time_limit"] = time_limit
    started = time.perf_counter()
    result = run_episode(agent, seed, config)
    wall = time.perf_counter() - started
    stats = getattr(agent, "stats", {"decisions": result.steps, "rollouts": 0, "periods": 0})
    decisions = max(stats["decisions"], 1)
    return {"scenario": scenario, "seed": seed, "driver": driver, "mph": result.mean_speed_mph,
            "incidents": result.incidents, "overrides": result.overrides, "lane_changes": result.lane_changes,
            "ms": 1e3 * wall / decisions, "rollouts": stats["rollouts"] / decisions,
            "periods": stats["periods"] / decisions}


def paired(diff: np.ndarray) -> tuple[float, float]:
    """Mean and 95 % Student-t half-width of paired differences (nan half-width for one)."""
    from scipy import stats

    if len(diff) < 2:
        return float(diff.mean()), math.nan
    return float(diff.mean()), float(stats.t.ppf(0.975, len(diff) - 1) * diff.std(ddof=1) / math.sqrt(len(diff)))


def table(rows: list[dict], scenarios: list[str]) -> str:
    head = ("| scenario | seeds | fsm [mph] | lookahead [mph] | lookahead − fsm [mph] | min | max | incidents "
            "fsm / look | overrides fsm / look | lane changes fsm / look | ms / decision | rollouts / decision "
            "| periods / decision |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for scenario in scenarios:
        by = {d: sorted((r for r in rows if r["scenario"] == scenario and r["driver"] == d), key=lambda r: r["seed"])
              for d in ("fsm", "lookahead")}
        fsm, look = by["fsm"], by["lookahead"]
        diff = np.array([b["mph"] - a["mph"] for a, b in zip(fsm, look)])
        mean, half = paired(diff)

        def avg(who: list[dict], key: str) -> float:
            return float(np.mean([r[key] for r in who]))

        lines.append(f"| {scenario} | {len(diff)} | {avg(fsm, 'mph'):.2f} | {avg(look, 'mph'):.2f} | "
                     f"{mean:+.2f} ± {half:.2f} | {diff.min():+.2f} | {diff.max():+.2f} | "
                     f"{avg(fsm, 'incidents'):.2f} / {avg(look, 'incidents'):.2f} | "
                     f"{avg(fsm, 'overrides'):.1f} / {avg(look, 'overrides'):.1f} | "
                     f"{avg(fsm, 'lane_changes'):.1f} / {avg(look, 'lane_changes'):.1f} | {avg(look, 'ms'):.0f} | "
                     f"{avg(look, 'rollouts'):.1f} | {avg(look, 'periods'):.0f} |")
    for scenario in scenarios:
        diffs = {r["seed"]: r["mph"] for r in rows if r["scenario"] == scenario and r["driver"] == "lookahead"}
        for r in rows:
            if r["scenario"] == scenario and r["driver"] == "fsm":
                diffs[r["seed"]] -= r["mph"]
        lines.append(f"{scenario}, seed by seed: " + " ".join(f"{diffs[k]:+.2f}" for k in sorted(diffs)))
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=["heavy", "slow"], choices=sorted(SCENARIOS))
    parser.add_argument("--seeds", nargs="+", type=int, default=list(range(40000, 40004)))
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a configs/lookahead.yaml setting (dotted for nested keys)")
    parser.add_argument("--time-limit", type=float, default=None, help="s per episode (default: the env's)")
    parser.add_argument("--out", default=None, help="write every lap's row to this CSV file")
    args = parser.parse_args()
    tasks = [(sc, seed, driver, args.set, args.time_limit) for sc in args.scenarios for seed in args.seeds
             for driver in ("lookahead", "fsm")]
    started = time.perf_counter()
    if args.jobs == 1:
        rows = [run(t) for t in tasks]
    else:
        with mp.get_context("spawn").Pool(args.jobs) as pool:
            rows = pool.map(run, tasks, chunksize=1)
    print(f"lookahead {' '.join(args.set) or '(configs/lookahead.yaml)'}; seeds {args.seeds[0]}..{args.seeds[-1]}")
    print(table(rows, args.scenarios))
    print(f"{len(tasks)} laps in {time.perf_counter() - started:.0f} s wall over {args.jobs} process(es)")
    if args.out is not None:
        with open(args.out, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)


if __name__ == "__main__":
    main()
