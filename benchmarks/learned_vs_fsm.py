"""Report: learned drivers against the FSM, per scenario, from ``highway-loop evaluate --suite`` runs.

    python benchmarks/learned_vs_fsm.py ON_DIR [ON_DIR ...] [--off OFF_DIR ...] [--reference fsm] [--agents NAME ...]

``ON_DIR`` is a suite evaluation with the safety filter on (several: their episodes together, e.g.
the reference's and the learned drivers' run apart on the same seeds), ``OFF_DIR`` (optional) the
same agents and seeds with ``--no-safety-filter``. Prints, per scenario and agent: the paired difference of
mean speed against the reference on the same seeds (95 % Student-t interval; a group of several
models, e.g. training seeds, enters with the mean of its models at each seed), whether that
interval lies above 0, overrides per lap, incidents with the filter on, the share of laps with a
collision with the filter off (and the reference's), the RMS jerk (comfort) and the follower's
hard-brake ticks (courtesy); then the issue's targets (interval above 0 on at least two
scenarios, none below −0.1 mph; at most 1 override a lap; filter-off collisions no more often
than the reference's; 0 incidents) checked from those numbers. When the folders also hold ``idm``
and ``lookahead`` on the same seeds (an earlier suite run may provide them: the episodes are the
same, seed for seed), the normalised scores of the suite, (driver − idm) / (lookahead − idm), and
their IQM with its stratified-bootstrap interval follow, per agent and per model of a group (each
training seed on its own).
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


def by_scenario_agent(rows: list[dict]) -> dict[tuple[str, str], dict[int, list[dict]]]:
    """(scenario, agent) -> seed -> its episodes (one per model of a group of several)."""
    out: dict[tuple[str, str], dict[int, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        out[r.get("scenario", r["traffic"]), r["agent"]][int(r["seed"])].append(r)
    return out


def value(episodes: list[dict], key: str) -> float:
    """A seed's value: the mean over the group's models (one episode each)."""
    return float(np.mean([float(e[key]) for e in episodes]))


def crashed(episodes: list[dict]) -> float:
    """The share of the seed's episodes (one per model) with a collision."""
    return float(np.mean([int(e["collisions"]) > 0 for e in episodes]))


def print_scores(rows: list[dict], agents: list[str]) -> None:
    """Normalised scores per scenario and their IQM (training.evaluation.scores), per agent and per
    model of a group of several (``member``), when idm and lookahead drove the same seeds."""
    from training.evaluation.scores import HIGH, LOW, suite_scores

    if not ({LOW, HIGH} <= {r["agent"] for r in rows}):
        return
    members: dict[str, set] = defaultdict(set)
    for r in rows:
        members[r["agent"]].add(r.get("member") or r["agent"])
    split = [dict(r, agent=f"{r['agent']}[{r['member']}]") for r in rows
             if r["agent"] in agents and len(members[r["agent"]]) > 1]
    for r in rows + split:
        r["mean_speed_mph"] = float(r["mean_speed_mph"])
    groups = [LOW, HIGH] + agents + sorted({r["agent"] for r in split})
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    result = suite_scores(rows + split, scenarios, groups, min_gap=1.0)
    counted = result["aggregate_scenarios"]
    print()
    print(f"Normalised scores, (agent − {LOW}) / ({HIGH} − {LOW}), and their IQM over {', '.join(counted)} "
          "(95 % stratified bootstrap):")
    print()
    print("| agent | " + " | ".join(counted) + " | IQM |")
    print("|:--|" + "--:|" * (len(counted) + 1))
    for g in groups[2:]:
        if g not in result["aggregate"]:
            continue
        cells = []
        for name in counted:
            score = result["scenarios"][name]["scores"].get(g)
            cells.append("-" if score is None else f"{score['score']:.2f}")
        agg = result["aggregate"][g]
        print(f"| {g} | " + " | ".join(cells) + f" | {agg['iqm']:.2f} [{agg['ci_low']:.2f}, {agg['ci_high']:.2f}] |")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("on", type=Path, nargs="+", help="suite evaluation folders, safety filter on")
    parser.add_argument("--off", type=Path, nargs="*", default=[], help="the same agents and seeds with --no-safety-filter")
    parser.add_argument("--reference", default="fsm")
    parser.add_argument("--agents", nargs="*", default=None, help="agents to compare (default: all but the reference)")
    args = parser.parse_args(argv)
    on_rows = [r for folder in args.on for r in read_rows(folder)]
    on = by_scenario_agent(on_rows)
    off = by_scenario_agent([r for folder in args.off for r in read_rows(folder)])
    scenarios = list(dict.fromkeys(s for s, _ in on))
    agents = args.agents or list(dict.fromkeys(a for _, a in on if a != args.reference))
    if not any(a == args.reference for _, a in on):
        sys.exit(f"learned_vs_fsm: {', '.join(map(str, args.on))} hold no episodes of the reference {args.reference!r}")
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
            diff = [value(mine[s], "mean_speed_mph") - value(ref[s], "mean_speed_mph") for s in seeds]
            m, lo, hi, n = mean_ci(diff)
            overrides = np.mean([value(mine[s], "overrides") for s in seeds])
            ref_overrides = np.mean([value(ref[s], "overrides") for s in seeds])
            incidents = int(sum(int(e["incidents"]) for s in seeds for e in mine[s]))
            v = verdicts[agent]
            v["above"] += lo > 0
            v["worst"] = min(v["worst"], lo)
            v["worst_mean"] = min(v["worst_mean"], m)
            v["overrides"] += [value(mine[s], "overrides") for s in seeds]
            v["incidents"] += incidents
            off_text = "-"
            mine_off, ref_off = off.get((scenario, agent), {}), off.get((scenario, args.reference), {})
            off_seeds = sorted(set(mine_off) & set(ref_off))
            if off_seeds:
                mine_crashed = [crashed(mine_off[s]) for s in off_seeds]
                ref_crashed = [crashed(ref_off[s]) for s in off_seeds]
                v["off"] += mine_crashed
                v["off_ref"] += ref_crashed
                off_text = f"{np.mean(mine_crashed):.0%} ({np.mean(ref_crashed):.0%})"
            jerk = np.mean([value(mine[s], "rms_jerk") for s in seeds])
            brakes = np.mean([value(mine[s], "follower_hard_brakes") for s in seeds])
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
    print_scores([r for r in on_rows if r.get("scenario")], [args.reference] + agents)


if __name__ == "__main__":
    main()
