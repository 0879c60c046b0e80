"""Learning curves of training runs in one figure: score, mean episode speed, overrides and incidents.

    python benchmarks/learning_curves.py [LABEL=]RUN_DIR [...] --out docs/learning_curves.png [--max-timesteps N]

Reads each run's ``metrics.json`` (written by ``highway-loop train``) and plots its periodic
evaluations against timesteps, up to ``--max-timesteps`` (runs of different lengths on one axis);
the benchmark score is a panel where the runs recorded it. Runs given the same ``LABEL``
(default: the run's algorithm) are one curve: the mean over the runs at the timesteps they
share, with a 95 % Student-t band over the runs when there are two or more (e.g. three training
seeds), and the count of runs in the legend. Prints the last point of each curve.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from training.evaluation.stats import mean_ci  # noqa: E402

PANELS = (("score", "mean benchmark score"), ("mean_speed_mph", "mean episode speed [mph]"),
          ("overrides", "overrides per episode"), ("incidents", "incidents per episode"))


def read_run(text: str) -> tuple[str | None, dict]:
    label, sep, path = text.rpartition("=")
    run = Path(path)
    metrics_file = run / "metrics.json"
    if not metrics_file.is_file():
        raise SystemExit(f"{metrics_file} does not exist: is {run} a run folder of highway-loop train?")
    return (label if sep else None), json.loads(metrics_file.read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", metavar="[LABEL=]RUN_DIR")
    parser.add_argument("--out", type=Path, default=Path("docs/learning_curves.png"))
    parser.add_argument("--title", default="evaluation on held-apart seeds during training")
    parser.add_argument("--max-timesteps", type=int, default=None, metavar="N",
                        help="plot the evaluations up to N timesteps (default: all)")
    args = parser.parse_args()
    if args.max_timesteps is not None and args.max_timesteps < 0:
        parser.error(f"--max-timesteps must be >= 0, got {args.max_timesteps}")
    groups: dict[str, list[dict]] = defaultdict(list)
    for text in args.runs:
        label, metrics = read_run(text)
        groups[label or metrics["algo"]].append(metrics)
    panels = [p for p in PANELS if any(p[0] in e for ms in groups.values() for m in ms for e in m["eval_history"])]
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 2.6 * len(panels) + 0.6), sharex=True, squeeze=False)
    for k, (label, runs) in enumerate(groups.items()):
        shared = sorted(t for t in set.intersection(*[{e["timesteps"] for e in m["eval_history"]} for m in runs])
                        if args.max_timesteps is None or t <= args.max_timesteps)
        colour = f"C{k}"
        for ax, (key, _) in zip(axes[:, 0], panels, strict=True):
            per_run = [{e["timesteps"]: e.get(key, np.nan) for e in m["eval_history"]} for m in runs]
            values = np.array([[r[t] for t in shared] for r in per_run], dtype=float)
            stats = [mean_ci(values[:, j]) for j in range(len(shared))]
            mean = np.array([s[0] for s in stats])
            ax.plot(shared, mean, color=colour, lw=1.4, label=f"{label} ({len(runs)} run{'s' if len(runs) > 1 else ''})")
            if len(runs) > 1:
                ax.fill_between(shared, [s[1] for s in stats], [s[2] for s in stats], color=colour, alpha=0.2, lw=0)
            if key == "mean_speed_mph" and shared:
                lo, hi = stats[-1][1], stats[-1][2]
                print(f"{label}: {len(runs)} runs, at {shared[-1]} timesteps {mean[-1]:.2f} mph "
                      f"[{lo:.2f}, {hi:.2f}]")
    for ax, (_, ylabel) in zip(axes[:, 0], panels, strict=True):
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="lower right", fontsize=8)
    axes[-1, 0].set_xlabel("timesteps (decisions of 1 s)")
    axes[0, 0].set_title(args.title + ("; bands: 95 % t-interval over the runs" if any(len(r) > 1 for r in groups.values()) else ""),
                         fontsize=9)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
