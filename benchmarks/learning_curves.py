"""Learning curves of several training runs in one figure: mean episode speed and incidents.

    python benchmarks/learning_curves.py RUN_DIR [RUN_DIR ...] --out docs/learning_curves.png

Reads each run's ``metrics.json`` (written by ``highway-loop train``) and plots its periodic
evaluations against timesteps, one line per run, runs of one algorithm in one colour.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, default=Path("docs/learning_curves.png"))
    args = parser.parse_args()
    colours = {"ppo": "tab:blue", "maskable_ppo": "tab:orange"}
    fig, (speed_ax, incident_ax) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    seen = set()
    for run in args.runs:
        metrics_file = run / "metrics.json"
        if not metrics_file.is_file():
            raise SystemExit(f"{metrics_file} does not exist: is {run} a run folder of highway-loop train?")
        metrics = json.loads(metrics_file.read_text())
        history = metrics["eval_history"]
        steps = [e["timesteps"] for e in history]
        algo = metrics["algo"]
        label = None if algo in seen else algo
        seen.add(algo)
        speed_ax.plot(steps, [e["mean_speed_mph"] for e in history], color=colours.get(algo), lw=1.2,
                      alpha=0.8, label=label)
        incident_ax.plot(steps, [e["incidents"] for e in history], color=colours.get(algo), lw=1.2, alpha=0.8)
    speed_ax.set_ylabel("mean episode speed [mph]")
    speed_ax.legend(loc="lower right")
    speed_ax.grid(alpha=0.3)
    incident_ax.set_ylabel("incidents per episode")
    incident_ax.set_xlabel("timesteps (decisions of 1 s)")
    incident_ax.grid(alpha=0.3)
    speed_ax.set_title("evaluation on held-apart seeds during training (medium traffic, 240 s episodes)")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
