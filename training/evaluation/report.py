"""Reports: the CSV of episodes, the Markdown tables, and the plots (matplotlib, Agg backend).

Every function takes what ``training.evaluation.evaluate`` / ``training.train`` measured and writes one file;
nothing here runs an episode. Which tables and plots a simulator gets is its adapter's choice
(``training.bridges``).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


# --- tables -------------------------------------------------------------------------------------

def write_csv(rows: Sequence[Mapping[str, Any]], path: str | Path) -> None:
    """Rows as CSV, columns in the order of the first row (missing values left empty)."""
    if not rows:
        raise ValueError("no rows to write")
    columns = list(rows[0])
    for row in rows[1:]:
        columns += [k for k in row if k not in columns]
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: "" if row.get(k) is None else row.get(k) for k in columns})


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A GitHub-flavoured Markdown table: the first column left-aligned, the others right."""
    widths = [max(len(str(h)), *(len(str(r[i])) for r in rows)) if rows else len(str(h)) for i, h in enumerate(headers)]
    line = "| " + " | ".join(f"{h:<{w}}" if i == 0 else f"{h:>{w}}" for i, (h, w) in enumerate(zip(headers, widths))) + " |"
    rule = "|" + "|".join(":" + "-" * (w + 1) if i == 0 else "-" * (w + 1) + ":" for i, w in enumerate(widths)) + "|"
    body = ["| " + " | ".join(f"{c:<{w}}" if i == 0 else f"{c:>{w}}" for i, (c, w) in enumerate(zip(r, widths))) + " |"
            for r in rows]
    return "\n".join([line, rule, *body])


def _finite(x: Any) -> bool:
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)


def format_ci(stat: Mapping[str, Any], fmt: str, total: int | None = None) -> str:
    """``mean ± half-width``; the mean alone for one value; ``-`` for none. ``(n=k)`` when fewer
    values than ``total`` went in (a lap time of episodes that finished the lap)."""
    mean, low, high, n = stat["mean"], stat["ci_low"], stat["ci_high"], stat["n"]
    if not _finite(mean) or n == 0:
        return "-"
    text = f"{mean:{fmt}}"
    if _finite(low) and _finite(high):
        text += f" ± {max(high - mean, mean - low, 0.0):{fmt}}"
    if total is not None and n < total:
        text += f" (n={n})"
    return text


def format_interval(stat: Mapping[str, Any], fmt: str) -> str:
    """``point [low, high]``."""
    if not _finite(stat.get("iqm")):
        return "-"
    return f"{stat['iqm']:{fmt}} [{stat['ci_low']:{fmt}}, {stat['ci_high']:{fmt}}]"


def summary_markdown(summary: Mapping[str, Mapping], header: Mapping[str, Any], metrics: Mapping[str, tuple],
                     tables: Sequence[tuple[str, Sequence[str]]], iqm_keys: Sequence[str], *, title: str,
                     note: str) -> str:
    """The benchmark's tables: one per ``(heading, metric keys)`` of ``tables`` (safety, driving...),
    and the IQM aggregate of ``iqm_keys``, under ``title``; ``note`` says what the cells mean."""
    conf = round(100 * float(header["confidence"]))
    seeds = header["seeds"]
    seed_text = f"{seeds[0]}..{seeds[-1]}" if len(seeds) > 1 else str(seeds[0])
    lines = [title,
             "",
             f"{header['episodes']} episodes per agent (per model), seeds {seed_text}, the same for every agent. "
             f"Cells: mean ± half-width of the {conf} % Student-t interval; for a group of several models the "
             f"interval is over the models' means. {note}",
             ""]

    def runs_text(g: Mapping) -> str:
        k = len(g["members"])
        return f"{k}×{g['episodes'] // max(k, 1)}" if k > 1 else str(g["episodes"])

    for heading, keys in tables:
        headers = ["agent", "runs×episodes" if any(len(g["members"]) > 1 for g in summary.values()) else "episodes"]
        headers += [metrics[k][0] for k in keys]
        rows = []
        for name, g in summary.items():
            total = len(g["members"]) if len(g["members"]) > 1 else g["episodes"]
            rows.append([name, runs_text(g)] + [format_ci(g["metrics"][k], metrics[k][1], total) for k in keys])
        lines += [f"## {heading}", "", markdown_table(headers, rows), ""]
    headers = ["agent", "runs", "episodes"] + [f"IQM {metrics[k][0]}" for k in iqm_keys]
    rows = []
    for name, g in summary.items():
        rows.append([name, str(len(g["members"])), str(g["episodes"] // max(len(g["members"]), 1))]
                    + [format_interval(g["iqm"][k], metrics[k][1]) for k in iqm_keys])
    lines += ["## Interquartile mean", "",
              f"IQM [{conf} % stratified-bootstrap percentile interval, {header['bootstrap_reps']} replicates]: "
              "for several models, over the (models × episodes) scores with the models resampled within each "
              "episode seed; for one, over its episodes.", "",
              markdown_table(headers, rows), ""]
    return "\n".join(lines)


# --- plots --------------------------------------------------------------------------------------

def plot_bars(summary: Mapping[str, Mapping], key: str, ylabel: str, path: str | Path, *,
              limit: float | None = None, confidence: float = 0.95) -> None:
    """One bar per group: the mean of ``key`` with its interval as an error bar."""
    plt = _plt()
    names = list(summary)

    def column(field: str) -> np.ndarray:
        values = [summary[n]["metrics"][key][field] for n in names]
        return np.array([np.nan if v is None else v for v in values], dtype=float)

    means, lows, highs = column("mean"), column("ci_low"), column("ci_high")
    err = np.vstack([np.nan_to_num(means - lows), np.nan_to_num(highs - means)])
    fig, ax = plt.subplots(figsize=(max(4.0, 1.1 * len(names) + 2), 3.6), dpi=110)
    x = np.arange(len(names))
    ax.bar(x, np.nan_to_num(means), yerr=err, capsize=5, color="tab:blue", alpha=0.8)
    if limit is not None:
        ax.axhline(limit, color="tab:red", ls="--", lw=1, label=f"limit {limit:g}")
        ax.legend(loc="upper right", fontsize=8)
    finite = means[np.isfinite(means)]
    if finite.size:  # zoom on the bars' tops: the differences are a few per cent
        lo = np.nanmin(np.where(np.isfinite(lows), lows, means))
        top = max(np.nanmax(np.where(np.isfinite(highs), highs, means)), limit or -np.inf)
        pad = 0.15 * (top - lo) + 0.01 * abs(top) + 1e-9
        ax.set_ylim(max(0.0, lo - pad), top + pad)
    bottom = ax.get_ylim()[0]
    for xi, m in zip(x, means):
        ax.text(xi, bottom, "n/a" if not np.isfinite(m) else f" {m:.1f}", rotation=90, ha="center", va="bottom",
                fontsize=8, color="white" if np.isfinite(m) else "black")
    ax.set_xticks(x, names, rotation=20 if len(names) > 4 else 0)
    ax.set_ylabel(ylabel)
    ax.set_title(f"{ylabel}: mean and {round(100 * confidence)} % interval (axis zoomed)", fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_speed_over_distance(traces: Mapping[str, Mapping[str, np.ndarray]], path: str | Path,
                             speed_limit_mph: float) -> None:
    """Speed along one lap for each agent, from its first episode's trace."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 3.8), dpi=110)
    for name, tr in traces.items():
        ax.plot(tr["distance"], tr["speed_mph"], lw=0.9, label=name)
    ax.axhline(speed_limit_mph, color="tab:red", ls="--", lw=1, label=f"limit {speed_limit_mph:g} mph")
    ax.set_xlabel("distance driven [m]")
    ax.set_ylabel("speed [mph]")
    ax.set_title("speed along one lap (first episode; finite differences of the executed points)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_accel_jerk(traces: Mapping[str, Mapping[str, np.ndarray]], path: str | Path, accel_limit: float,
                    jerk_limit: float) -> None:
    """Per-tick acceleration and jerk against time, one row per agent, with the hard limits."""
    plt = _plt()
    n = max(len(traces), 1)
    fig, axes = plt.subplots(n, 2, figsize=(10, 2.2 * n + 0.6), dpi=100, squeeze=False)
    for row, (name, tr) in zip(axes, traces.items()):
        for ax, key, tkey, limit, unit in ((row[0], "accel", "t_accel", accel_limit, "m/s²"),
                                           (row[1], "jerk", "t_jerk", jerk_limit, "m/s³")):
            ax.plot(tr[tkey], tr[key], lw=0.6, color="tab:blue")
            ax.axhline(limit, color="tab:red", ls="--", lw=1)
            peak = float(np.max(tr[key])) if len(tr[key]) else 0.0
            ax.set_title(f"{name}: {key} (max {peak:.2f}, limit {limit:g} {unit})", fontsize=9)
            ax.set_ylim(0, max(limit, peak) * 1.1)
            ax.set_ylabel(f"{key} [{unit}]", fontsize=8)
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_learning_curve(history: Sequence[Mapping[str, Any]], path: str | Path, *, title: str = "",
                        best_timesteps: int | None = None, incidents_label: str = "incidents / episode") -> None:
    """Mean evaluation speed and incidents per episode against timesteps."""
    plt = _plt()
    steps = np.array([h["timesteps"] for h in history], dtype=float)
    speed = np.array([h["mean_speed_mph"] for h in history], dtype=float)
    incidents = np.array([h["incidents"] for h in history], dtype=float)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5), dpi=110, sharex=True)
    a1.plot(steps, speed, "o-", color="tab:blue")
    a1.set_ylabel("mean speed [mph]")
    a2.plot(steps, incidents, "o-", color="tab:red")
    a2.set_ylabel(incidents_label)
    top = float(np.nanmax(incidents)) if np.isfinite(incidents).any() else 0.0
    a2.set_ylim(-0.05 * max(top, 1.0), 1.1 * max(top, 1.0))
    a2.set_xlabel("timesteps")
    if best_timesteps is not None:
        for ax in (a1, a2):
            ax.axvline(best_timesteps, color="grey", ls=":", lw=1, label="best.zip")
        a1.legend(fontsize=8, loc="lower right")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
    a1.set_title(f"evaluation on held-apart seeds{': ' + title if title else ''}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
