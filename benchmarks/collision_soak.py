"""Every collision of a soak, classed, and a sample of each class drawn to be read.

Reads the ``episodes.csv`` and ``summary.json`` of ``highway-loop evaluate`` suite folders (the
soak: e.g. the whole suite with the rule-based and random drivers, filter on and off), prints the
collisions by driver and filter with how many were the ego's fault, then drives a sample of the
collision episodes again (same scenario config, driver and seed: the same episode), classes each
contact from its trace with the judge's rule and draws the last two seconds before it — the ego's
and the other car's paths in the Frenet frame and their lateral offsets over time — into
``--plots`` so a reader can check the class against what happened::

    highway-loop evaluate --suite --split validation --agents fsm mobil idm random --episodes 20 --no-safety-filter --out runs/soak-off
    python benchmarks/collision_soak.py runs/soak-off runs/soak-on --sample 20 --plots runs/soak-plots
"""

from __future__ import annotations

import argparse
import csv
import json
from collections import Counter
from pathlib import Path

import numpy as np

import agents
from training.evaluation.judge import classify_collision, collision_entries
from training.evaluation.rollout import run_episode

TAIL_STEPS = 4
"""Decision steps of trace kept before a contact (the rule reads 1 s, the plot 2 s)."""


def collision_rows(folders: list[str]) -> list[dict]:
    """The episodes with a collision, each with its folder's env config of its scenario."""
    out = []
    for folder in folders:
        env = json.loads((Path(folder) / "summary.json").read_text())["env"]
        with (Path(folder) / "episodes.csv").open(newline="") as f:
            for row in csv.DictReader(f):
                if int(row["collisions"]) > 0:
                    out.append({**row, "config": env[row["scenario"]], "folder": folder})
    return out


def tail_trace(row: dict) -> tuple[dict, object]:
    """The episode driven again; the trace of its last ``TAIL_STEPS`` steps, joined, and the env."""
    steps: list[dict] = []

    def keep(env, info):
        steps.append({"trace": info["trace"], "static": info.get("others_static"), "loop": env.unwrapped.road.length,
                      "size": info["vehicle_size"], "others_size": info["others_size"]})
        del steps[:-TAIL_STEPS]

    kind, member = row.get("kind", row["agent"]), row.get("member", row["agent"])
    if kind == "random":
        agent = agents.make(kind, seed=int(row["seed"]))
    elif kind in agents.MODEL_AGENTS:  # a path as the run gave it: from where it ran, else the checkout's root
        path = member if Path(member).exists() else str(Path(__file__).resolve().parents[1] / member)
        agent = agents.make(kind, path=path)
    else:
        agent = agents.make(kind)
    run_episode(agent, int(row["seed"]), row["config"], on_step=keep)
    traces = [s["trace"] for s in steps]
    joined = {k: np.concatenate([t[k] for t in traces]) for k in traces[0] if k != "others"}
    joined["others"] = {k: np.concatenate([t["others"][k] for t in traces]) for k in traces[0]["others"]}
    return joined, steps[-1]


def classed(row: dict):
    trace, last = tail_trace(row)
    ticks, cars, _ = collision_entries(trace, last["size"], last["others_size"], last["static"])
    if not len(ticks):
        return trace, None
    return trace, classify_collision(trace, int(ticks[0]), int(cars[0]), float(last["loop"]))


def plot(trace: dict, c, row: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k0 = max(c.tick - 100, 0)
    span = slice(k0, c.tick + 1)
    t = np.asarray(trace["t"])[span]
    ego_s, ego_d = np.asarray(trace["s"])[span], np.asarray(trace["d"])[span]
    car_s, car_d = trace["others"]["s"][span, c.car], trace["others"]["d"][span, c.car]
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.2))
    a.plot(ego_s - ego_s[0], ego_d, label="ego")
    a.plot(car_s - ego_s[0], car_d, label=f"car {c.car}")
    a.invert_yaxis()
    a.set_xlabel("s − ego's s 2 s before [m]")
    a.set_ylabel("d [m] (right is down)")
    a.legend(fontsize=8)
    b.plot(t - t[-1], ego_d, label="ego d")
    b.plot(t - t[-1], car_d, label="car d")
    b.set_xlabel("t before contact [s]")
    b.invert_yaxis()
    fig.suptitle(f"{row['scenario']} {row['agent']} seed {row['seed']}: {c.kind}, "
                 f"{'at fault' if c.at_fault else 'not at fault'} (ego share {c.ego_share:.2f}, "
                 f"brake {c.ego_brake:.1f} m/s²)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--sample", type=int, default=20, help="episodes drawn of each class (at fault or not)")
    parser.add_argument("--plots", default=None)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rows = collision_rows(args.runs)
    tally = Counter((r["agent"], r["config"]["safety_filter"], int(r["at_fault_collisions"]) > 0) for r in rows)
    print(f"{len(rows)} episodes with a collision in {', '.join(args.runs)}")
    for (agent, filtered, fault), n in sorted(tally.items()):
        print(f"  {agent:8s} filter {'on ' if filtered else 'off'} {'at fault' if fault else 'not at fault':13s} {n}")
    rng = np.random.default_rng(args.seed)
    out = Path(args.plots) if args.plots else None
    if out:
        out.mkdir(parents=True, exist_ok=True)
    for fault in (False, True):
        pool = [r for r in rows if (int(r["at_fault_collisions"]) > 0) == fault]
        for i in rng.permutation(len(pool))[:args.sample]:
            row = pool[i]
            trace, c = classed(row)
            if c is None:
                print(f"  {row['scenario']} {row['agent']} {row['seed']}: no contact found again")
                continue
            print(f"  {row['scenario']:14s} {row['agent']:7s} seed {row['seed']:>6s}: {c.kind:10s} "
                  f"{'at fault' if c.at_fault else 'not at fault':13s} ego share {c.ego_share:5.2f} "
                  f"brake {c.ego_brake:4.1f}")
            if out:
                plot(trace, c, row, out / f"{row['scenario']}-{row['agent']}-{row['seed']}.png")


if __name__ == "__main__":
    main()
