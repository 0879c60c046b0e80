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
    line = "| " + " | ".join(f"{h:<{w}}" if i == 0 else f"{h:>{w}}" for i, (h, w) in enumerate(zip(headers, widths, strict=True))) + " |"
    rule = "|" + "|".join(":" + "-" * (w + 1) if i == 0 else "-" * (w + 1) + ":" for i, w in enumerate(widths)) + "|"
    body = ["| " + " | ".join(f"{c:<{w}}" if i == 0 else f"{c:>{w}}" for i, (c, w) in enumerate(zip(r, widths, strict=True))) + " |"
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


def format_rate(stat: Mapping[str, Any], successes: int, trials: int, fmt: str = ".2f") -> str:
    """``rate [low, high] (k/n)`` of a success rate and its interval; ``-`` for none."""
    if not _finite(stat.get("rate")):
        return "-"
    return f"{stat['rate']:{fmt}} [{stat['ci_low']:{fmt}}, {stat['ci_high']:{fmt}}] ({successes}/{trials})"


TASK_COLUMNS = (("time_to_goal", "time to goal [s]", ".1f"), ("missed_exits", "missed exits", ".2f"),
                ("closure_incidents", "closure incidents", ".2f"))
"""The task table's columns after the success rate: (key, label, format)."""


def task_lines(task_stats: Mapping[str, Mapping[str, Mapping]], conf: int) -> list[str]:
    """The task section: per scenario (the keys; ``""`` for a run of one) and agent the success
    rate with its Wilson interval and the task's means (``evaluate.task_summary``); no lines when
    no scenario has a task."""
    if not any(task_stats.values()):
        return []
    lead = ["scenario"] if any(task_stats) else []
    rows = []
    for scenario, per_agent in task_stats.items():
        for agent, t in per_agent.items():
            n = t["episodes"]
            cells = [agent, str(n), format_rate(t["success_rate"], t["successes"], n)]
            cells += [format_ci(t[key], fmt, n) for key, _, fmt in TASK_COLUMNS]
            rows.append(([scenario] if lead else []) + cells)
    headers = [*lead, "agent", "episodes", f"success [{conf} % Wilson]", *[label for _, label, _ in TASK_COLUMNS]]
    return ["## Task", "",
            f"Success: the share of episodes whose task was done (a route: its exit taken on the first pass; "
            f"closures only: the laps driven without a closure incursion), with its {conf} % Wilson score interval "
            "(the episodes of a group's models pooled). Time to goal: over the episodes that took the exit (n); "
            "the other cells: mean ± half-width of the Student-t interval.", "",
            markdown_table(headers, rows), ""]


def _who(entry: Mapping[str, Any]) -> str:
    where = f" in {entry['scenario']}" if entry.get("scenario") else ""
    return f"{entry['agent']}{where}"


def run_state_lines(state: Mapping[str, Any]) -> str:
    """What did not run to the end, above the tables: that the run was interrupted, which
    episodes are missing (agent, scenario, seeds) and which failed with what; empty for a
    complete run."""
    lines: list[str] = []
    missing, failed = state.get("missing") or [], state.get("failed") or []
    if state.get("interrupted"):
        lines.append(f"**Interrupted**: {state['planned'] - len(missing) - len(failed)} of {state['planned']} "
                     "episodes finished; the tables hold those only, so the drivers are no longer paired on "
                     "every seed.")
    if missing:
        seeds: dict[str, list[int]] = {}
        for m in missing:
            seeds.setdefault(_who(m), []).append(int(m["seed"]))
        lines += ["", f"Missing ({len(missing)} episodes, not run):"]
        lines += [f"- {who}: seed{'s' if len(s) > 1 else ''} {', '.join(map(str, sorted(s)))}"
                  for who, s in seeds.items()]
    if failed:
        lines += ["", f"**Failed** ({len(failed)} episodes, left out; tracebacks in summary.json):"]
        lines += [f"- {_who(f)}, seed {f['seed']}: {f['error']} ({f['tries']} tr{'ies' if f['tries'] > 1 else 'y'})"
                  for f in failed]
    if state.get("workers_lost"):
        lost = state["workers_lost"]
        lines += ["", f"{lost} worker process{'es were' if lost > 1 else ' was'} lost (killed from outside or "
                      "crashed); the episodes they held were tried again in new workers."]
    return "\n".join(lines).lstrip("\n") + "\n\n" if lines else ""


def summary_markdown(summary: Mapping[str, Mapping], header: Mapping[str, Any], metrics: Mapping[str, tuple],
                     tables: Sequence[tuple[str, Sequence[str]]], iqm_keys: Sequence[str], *, title: str,
                     note: str, task_stats: Mapping[str, Mapping] | None = None) -> str:
    """The benchmark's tables: one per ``(heading, metric keys)`` of ``tables`` (safety, driving...),
    the task's (``task_stats``, per agent, when the scenario has a task) and the IQM aggregate of
    ``iqm_keys``, under ``title``; ``note`` says what the cells mean."""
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
    lines += task_lines({"": task_stats or {}}, conf)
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
    for xi, m in zip(x, means, strict=True):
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
    for row, (name, tr) in zip(axes, traces.items(), strict=False):  # no traces: one empty row of axes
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


# --- a scenario suite -------------------------------------------------------------------------------

def format_score(stat: Mapping[str, Any] | None, fmt: str = ".2f") -> str:
    """``score [low, high]`` (an unbounded end as ∞); ``-`` for none."""
    if stat is None:
        return "-"
    point = stat.get("score", stat.get("iqm"))
    if not _finite(point):
        return "-"

    def end(x: Any, sign: str) -> str:
        return f"{x:{fmt}}" if _finite(x) else f"{sign}∞"

    return f"{point:{fmt}} [{end(stat['ci_low'], '−')}, {end(stat['ci_high'], '+')}]"


def _signed_ci(stat: Mapping[str, Any] | None, fmt: str = ".2f") -> str:
    """``+mean ± half-width`` of a paired difference."""
    if stat is None or not _finite(stat.get("mean")):
        return "-"
    text = f"{stat['mean']:+{fmt}}"
    if _finite(stat.get("ci_low")) and _finite(stat.get("ci_high")):
        text += f" ± {max(stat['ci_high'] - stat['mean'], stat['mean'] - stat['ci_low']):{fmt}}"
    return text


def _score_lines(scores: Mapping[str, Any], names: Sequence[str], groups: Sequence[str], conf: int) -> list[str]:
    """The normalised-score section: its table, the references, and what was left out."""
    low, high = scores["low"], scores["high"]
    per = scores["scenarios"]
    lines = [f"## Normalised score: (agent − {low}) / (reference − {low}), mean speed", ""]
    if scores["reference_present"]:
        lines.append(f"Reference: `{high}`, the privileged search driver (it plans on copies of the env and "
                     "knows how the traffic will move), so a score is the share of the gain over "
                     f"{low} that the search shows to be achievable.")
    else:
        lines.append(f"**`{high}` did not run, so the reference is missing**: each scenario is normalised by the "
                     f"best driver present instead (named in the reference row), so 1.00 means \"as fast as the "
                     f"best of these\", not \"as fast as achievable\".")
    lines += ["", f"Intervals: {conf} % paired percentile bootstrap over the seeds (driver, {low} and reference "
              "resampled together, the ratio of the replicate's mean differences; ∞ where the reference gap is "
              f"not resolved from 0). IQM: over the per-episode scores of the scenarios whose gap is resolved "
              f"(its {conf} % t-interval above 0) and at least {scores['min_gap']:g} mph, stratified bootstrap over "
              "episodes within scenarios.", ""]
    rows = [[g] + [format_score(per[n]["scores"].get(g)) for n in names]
            + [format_score(scores["aggregate"].get(g))] for g in groups]
    rows.append(["reference"] + [f"{per[n]['reference'] or '-'}" + ("" if per[n]["reference_kind"] == high else "*")
                                 for n in names] + [""])
    rows.append([f"gap: reference − {low} [mph]"]
                + [_signed_ci({"mean": per[n]["gap"], "ci_low": per[n]["gap_ci"][0], "ci_high": per[n]["gap_ci"][1]})
                   + ("" if per[n]["counted"] else " (not in IQM)") for n in names] + [""])
    lines += [markdown_table(["agent", *names, "IQM (suite)"], rows), ""]
    if not scores["reference_present"]:
        lines += ["\\* best driver present, not the reference.", ""]
    if scores["left_out"]:
        why = "; ".join(f"{n}: {per[n]['reason']}" for n in scores["left_out"])
        lines += [f"Left out of the IQM: {why}.", ""]
    return lines


def suite_markdown(per_scenario: Mapping[str, Mapping[str, Mapping]], scores: Mapping[str, Any],
                   header: Mapping[str, Any], metrics: Mapping[str, tuple], tables: Sequence[tuple[str, Sequence[str]]],
                   *, safety_filter: bool, laps: Sequence[int],
                   task_stats: Mapping[str, Mapping[str, Mapping]] | None = None) -> str:
    """The summary of a suite run: the scenarios, mean speed per scenario with the spread over
    IDM, the normalised scores with their aggregate, the task's success rates (``task_stats``,
    per scenario with a task and agent), and the raw ``tables`` (scenario × agent rows)."""
    conf = round(100 * float(header["confidence"]))
    seeds = header["seeds"]
    names = list(per_scenario)
    groups = list(dict.fromkeys(g for n in names for g in per_scenario[n]))
    meta = header["scenarios"]
    lines = [f"# highway-loop suite `{header['suite']}` v{header['suite_version']}: {len(names)} scenarios, "
             f"{'/'.join(map(str, laps))} lap(s), safety filter {'on' if safety_filter else 'off'}", "",
             f"{header['episodes']} episodes per agent and scenario, seeds "
             f"{seeds[0]}..{seeds[-1] if len(seeds) > 1 else seeds[0]} in every scenario, the same for every agent. "
             f"Cells: mean ± half-width of the {conf} % Student-t interval over the episodes (for a group of several "
             "models, over the models' means).", "",
             markdown_table(["scenario", "version", "env id", "description"],
                            [[n, str(meta[n]["version"]), meta[n]["env_id"], meta[n]["description"]] for n in names]),
             "", "## Mean speed [mph]", ""]
    speed = [[g] + [format_ci(per_scenario[n][g]["metrics"]["mean_speed_mph"], ".2f") if g in per_scenario[n]
                    else "-" for n in names] for g in groups]
    low = scores["low"]
    speed.append([f"spread: best − {low}"] + [
        f"{_signed_ci(scores['scenarios'][n]['spread'])} ({scores['scenarios'][n]['spread']['best']})"
        if scores["scenarios"][n]["spread"] else "-" for n in names])
    lines += [markdown_table(["agent", *names], speed), "",
              f"Spread: the paired difference of the fastest driver other than {low} and {low}, over the seeds.", ""]
    lines += _score_lines(scores, names, groups, conf)
    lines += task_lines(task_stats or {}, conf)
    for heading, keys in tables:
        rows = [[n, g] + [format_ci(per_scenario[n][g]["metrics"][k], metrics[k][1]) for k in keys]
                for n in names for g in per_scenario[n]]
        lines += [f"## {heading}", "", markdown_table(["scenario", "agent", *[metrics[k][0] for k in keys]], rows), ""]
    lines += ["min TTC / TIV: the episode's least value, averaged. Follower braking: the car right behind the ego, "
              "from the executed trace (hard brakes: ticks over `limits.follower_hard_brake`).", ""]
    return "\n".join(lines)


def plot_suite_bars(per_scenario: Mapping[str, Mapping[str, Mapping]], key: str, ylabel: str, path: str | Path, *,
                    confidence: float = 0.95) -> None:
    """Grouped bars: per scenario one bar per agent, the mean of ``key`` with its interval."""
    plt = _plt()
    names = list(per_scenario)
    groups = list(dict.fromkeys(g for n in names for g in per_scenario[n]))
    width = 0.8 / max(len(groups), 1)
    fig, ax = plt.subplots(figsize=(min(16.0, 2.0 + len(names) * (0.35 * len(groups) + 0.4)), 4.2), dpi=110)
    x = np.arange(len(names))
    tops, bottoms = [], []
    for j, g in enumerate(groups):
        stats = [per_scenario[n].get(g, {}).get("metrics", {}).get(key) for n in names]
        mean = np.array([np.nan if s is None or s["mean"] is None else s["mean"] for s in stats], dtype=float)
        low = np.array([np.nan if s is None or s["ci_low"] is None else s["ci_low"] for s in stats], dtype=float)
        high = np.array([np.nan if s is None or s["ci_high"] is None else s["ci_high"] for s in stats], dtype=float)
        err = np.vstack([np.nan_to_num(mean - low), np.nan_to_num(high - mean)])
        ax.bar(x + (j - (len(groups) - 1) / 2) * width, np.nan_to_num(mean), width, yerr=err, capsize=3, label=g)
        tops.append(np.nanmax(np.where(np.isfinite(high), high, mean)) if np.isfinite(mean).any() else np.nan)
        bottoms.append(np.nanmin(np.where(np.isfinite(low), low, mean)) if np.isfinite(mean).any() else np.nan)
    if np.isfinite(tops).any():  # zoom on the bars' tops: scenarios differ by a few mph
        top, bottom = np.nanmax(tops), np.nanmin(bottoms)
        pad = 0.1 * (top - bottom) + 0.5
        ax.set_ylim(max(0.0, bottom - pad), top + pad)
    ax.set_xticks(x, names, rotation=20 if len(names) > 4 else 0)
    ax.set_ylabel(ylabel)
    ax.set_title(f"{ylabel} per scenario: mean and {round(100 * confidence)} % interval (axis zoomed)", fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, ncol=min(len(groups), 6), loc="upper center", bbox_to_anchor=(0.5, -0.18))
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_score_profile(scores: Mapping[str, Any], groups: Sequence[str], path: str | Path, *,
                       confidence: float = 0.95) -> None:
    """The normalised-score profile: each agent's score per scenario with its interval, and the
    suite's IQM at the right (0 = IDM, 1 = the reference; unbounded ends clipped to the axes)."""
    plt = _plt()
    per = scores["scenarios"]
    names = list(per)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(names) + 3), 4.0), dpi=110)
    x = np.arange(len(names) + 1)
    offset = 0.6 / max(len(groups), 1)
    for j, g in enumerate(groups):
        stats = [per[n]["scores"].get(g) for n in names] + [scores["aggregate"].get(g)]
        point = np.array([np.nan if s is None else s.get("score", s.get("iqm")) for s in stats], dtype=float)
        low = np.array([np.nan if s is None else s["ci_low"] for s in stats], dtype=float)
        high = np.array([np.nan if s is None else s["ci_high"] for s in stats], dtype=float)
        low, high = np.clip(low, -1.0, 2.0), np.clip(high, -1.0, 2.0)
        xs = x + (j - (len(groups) - 1) / 2) * offset
        err = np.clip(np.vstack([np.nan_to_num(point - low), np.nan_to_num(high - point)]), 0.0, None)
        line = ax.errorbar(xs[:-1], point[:-1], yerr=err[:, :-1], fmt="o-", capsize=3, lw=1, ms=4, label=g)
        ax.errorbar(xs[-1:], point[-1:], yerr=err[:, -1:], fmt="D", capsize=4, ms=6, color=line[0].get_color())
    for level in (0.0, 1.0):
        ax.axhline(level, color="grey", lw=0.8, ls="--")
    ax.axvline(len(names) - 0.5, color="grey", lw=0.8)
    ax.set_xticks(x, [*names, "IQM (suite)"], rotation=20 if len(names) > 4 else 0)
    ax.set_ylim(-1.05, 2.05)
    reference = scores["high"] if scores["reference_present"] else "best driver present"
    ax.set_ylabel(f"({scores['low']} = 0, {reference} = 1)")
    ax.set_title(f"normalised mean speed per scenario, {round(100 * confidence)} % paired-bootstrap intervals",
                 fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=min(len(groups), 4), loc="upper left")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
