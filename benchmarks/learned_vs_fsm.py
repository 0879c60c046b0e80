"""Report: learned drivers against the FSM, per scenario, from ``highway-loop evaluate --suite`` runs.

    python benchmarks/learned_vs_fsm.py ON_DIR [--off OFF_DIR] [--reference fsm] [--agents NAME ...]

``ON_DIR`` is a suite evaluation with the safety filter on, ``OFF_DIR`` (optional) the same agents
and seeds with ``--no-safety-filter``. Prints, per scenario and agent: the paired difference of
mean speed against the reference on the same seeds (95 % Student-t interval), whether that
interval lies above 0, overrides per lap, incidents with the filter on, the share of laps with a
collision with the filter off (and the reference's), the RMS jerk (comfort) and the follower's
hard-brake ticks (courtesy); then the issue's targets (interval above 0 on at least two
scenarios, none below −0.1 mph; at most 1 override a lap; filter-off collisions no more often
than the reference's; 0 incidents) checked from those numbers.
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from training.evaluation.stats import mean_ci


def read_rows(folder: Path) -> list[dict]:
    path = folder / "episodes.csv"
    if not path.is_file():
        sys.exit(f"learned_vs_fsm: no {path} (a folder written by highway-loop evaluate --suite)")
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def by_scenario_agent(rows: list[dict]) -> dict[tuple[str, str], dict[int, dict]]:
    out: dict[tuple[str, str], dict[int, dict]] = defaultdict(dict)
    for r in rows:
        out[r.get("scenario", r["traffic"]), r["agent"]][int(r["seed"])] = r
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("on", type=Path, help="suite evaluation folder, safety filter on")
    parser.add_argument("--off", type=Path, default=None, help="the same agents and seeds with --no-safety-filter")
    parser.add_argument("--reference", default="fsm")
    parser.add_argument("--agents", nargs="*", default=None, help="agents to compare (default: all but the reference)")
    args = parser.parse_args(argv)
    on = by_scenario_agent(read_rows(args.on))
    off = by_scenario_agent(read_rows(args.off)) if args.off else {}
    scenarios = list(dict.fromkeys(s for s, _ in on))
    agents = args.agents or list(dict.fromkeys(a for _, a in on if a != args.reference))
    if not any(a == args.reference for _, a in on):
        sys.exit(f"learned_vs_fsm: {args.on} has no episodes of the reference {args.reference!r}")
    print("| scenario | agent | laps | speed − " + args.reference + " [mph] | above 0 | overrides / lap "
          f"({args.reference}) | incidents | filter off: laps with a collision ({args.reference}) "
          "| RMS jerk [m/s³] | follower hard brakes / lap |")
    print("|:--|:--|--:|--:|:-:|--:|--:|--:|--:|--:|")
    verdicts: dict[str, dict] = defaultdict(lambda: {"above": 0, "worst": np.inf, "worst_mean": np.inf, "overrides": [], "incidents": 0,
                                                     "off": [], "off_ref": []})
    for scenario in scenarios:
        ref = on.get((scenario, args.reference), {})
        for agent in agents:
            mine = on.get((scenario, agent), {})
            seeds = sorted(set(mine) & set(ref))
            if not seeds:
                continue
            diff = [float(mine[s]["mean_speed_mph"]) - float(ref[s]["mean_speed_mph"]) for s in seeds]
            m, lo, hi, n = mean_ci(diff)
            overrides = np.mean([float(mine[s]["overrides"]) for s in seeds])
            ref_overrides = np.mean([float(ref[s]["overrides"]) for s in seeds])
            incidents = int(sum(int(mine[s]["incidents"]) for s in seeds))
            v = verdicts[agent]
            v["above"] += lo > 0
            v["worst"] = min(v["worst"], lo)
            v["worst_mean"] = min(v["worst_mean"], m)
            v["overrides"] += [float(mine[s]["overrides"]) for s in seeds]
            v["incidents"] += incidents
            off_text = "-"
            mine_off, ref_off = off.get((scenario, agent), {}), off.get((scenario, args.reference), {})
            off_seeds = sorted(set(mine_off) & set(ref_off))
            if off_seeds:
                crashed = [int(mine_off[s]["collisions"]) > 0 for s in off_seeds]
                crashed_ref = [int(ref_off[s]["collisions"]) > 0 for s in off_seeds]
                v["off"] += crashed
                v["off_ref"] += crashed_ref
                off_text = f"{np.mean(crashed):.0%} ({np.mean(crashed_ref):.0%})"
            jerk = np.mean([float(mine[s]["rms_jerk"]) for s in seeds])
            brakes = np.mean([float(mine[s]["follower_hard_brakes"]) for s in seeds])
            print(f"| {scenario} | {agent} | {n} | {m:+.2f} [{lo:+.2f}, {hi:+.2f}] | {'yes' if lo > 0 else 'no'} "
                  f"| {overrides:.2f} ({ref_overrides:.2f}) | {incidents} | {off_text} | {jerk:.2f} | {brakes:.2f} |")
    print()
    print("| agent | scenarios with the interval above 0 (target ≥ 2) | lowest mean difference (target ≥ −0.1) "
          "| lowest lower bound "
          "| overrides / lap (target ≤ 1) | incidents (target 0) | filter off: collision laps, agent vs reference |")
    print("|:--|--:|--:|--:|--:|--:|--:|")
    for agent, v in verdicts.items():
        off_text = (f"{np.mean(v['off']):.1%} vs {np.mean(v['off_ref']):.1%}" if v["off"] else "-")
        print(f"| {agent} | {v['above']} | {v['worst_mean']:+.2f} | {v['worst']:+.2f} | {np.mean(v['overrides']):.2f} | {v['incidents']} "
              f"| {off_text} |")


if __name__ == "__main__":
    main()
