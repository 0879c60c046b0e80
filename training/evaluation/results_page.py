"""Results pages made from run folders: ``highway-loop report RUN_DIR... --out FILE.md``.

Reads the ``summary.json`` and ``episodes.csv`` of ``highway-loop evaluate`` folders (several
folders pool their episodes: one may hold the rule-based drivers on every scenario, another the
search reference on some), checks that they were made with the suite and score versions of this
checkout, and writes one Markdown page: the benchmark score per scenario and the suite IQM, the
task success rates, the mean speeds, safety, the commands that made each folder, and a plot of the
scores beside the page. Nothing here runs an episode; the page is a function of the folders, so
the same folders always give the same page.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from envs.config import ConfigError
from envs.scenarios import load_suite
from training.evaluation.benchmark_score import score_markdown, score_spec, score_summary
from training.evaluation.stats import mean_ci, wilson_ci


def read_run(folder: str | os.PathLike) -> tuple[dict, list[dict]]:
    """(the summary's ``config`` header, the episode rows) of one evaluate folder; ConfigError
    naming the folder when it is not one, or was made with another suite or score version."""
    path = Path(folder)
    summary_file, csv_file = path / "summary.json", path / "episodes.csv"
    if not summary_file.is_file() or not csv_file.is_file():
        raise ConfigError(f"report: {str(path)!r} is not an evaluate folder (no summary.json and episodes.csv)")
    try:
        header = json.loads(summary_file.read_text(encoding="utf-8"))["config"]
    except (ValueError, KeyError) as err:
        raise ConfigError(f"report: {summary_file}: not a summary of highway-loop evaluate ({err})") from None
    suite_version, score_version = load_suite().version, score_spec()["version"]
    if header.get("suite_version") != suite_version:
        raise ConfigError(f"report: {str(path)!r} was made with suite version {header.get('suite_version')!r}, "
                          f"this checkout's is {suite_version}; evaluate it again")
    if header.get("score_version") != score_version:
        raise ConfigError(f"report: {str(path)!r} has score version {header.get('score_version')!r}, this "
                          f"checkout's is {score_version}; evaluate it again")
    population = header.get("population") or "train"
    with csv_file.open(newline="", encoding="utf-8") as f:  # another population's drivers: rows of their own
        rows = [dict(r, run=str(path), agent=r["agent"] if population == "train" else f"{r['agent']} ({population} traffic)")
                for r in csv.DictReader(f)]
    if not rows or "score" not in rows[0] or "scenario" not in rows[0]:
        raise ConfigError(f"report: {csv_file} has no scenario or score column (a suite run makes them)")
    return header, rows


def pool_runs(folders: Sequence[str | os.PathLike]) -> tuple[list[dict], list[dict]]:
    """The headers and the pooled rows of several folders; an episode (scenario, agent, member,
    seed) found in two folders is refused, naming both."""
    if not folders:
        raise ConfigError("report: name at least one run folder")
    headers, rows, seen = [], [], {}
    for folder in folders:
        header, mine = read_run(folder)
        headers.append({**header, "folder": str(folder)})
        for r in mine:
            key = (r["scenario"], r["agent"], r.get("member", r["agent"]), r["seed"])
            if key in seen:
                raise ConfigError(f"report: the episode {key} is in {seen[key]!r} and {str(folder)!r}; "
                                  "give each episode once")
            seen[key] = str(folder)
        rows.extend(mine)
    return headers, rows


def command_of(header: dict) -> str:
    """The evaluate command that made a folder, from its header."""
    names = list(header.get("scenarios", {}))
    where = " ".join(f"--scenario {n}" for n in names)
    seeds = header.get("seeds") or [0]
    split = header.get("split")
    population = header.get("population") or "train"
    where += f" --population {population}" if population != "train" else ""
    seed_part = f"--split {split}" + (f" --seed {seeds[0]}" if split is None else "") if split else f"--seed {seeds[0]}"
    return (f"highway-loop evaluate {where} {seed_part} --episodes {header.get('episodes')} "
            f"--agents {' '.join(header.get('agents', []))}")


def _float(value: Any) -> float:
    return math.nan if value in (None, "") else float(value)


def _cell(values: Sequence[float], fmt: str = "{:.2f}") -> str:
    mean, low, high, n = mean_ci([v for v in values if math.isfinite(v)])
    if n == 0:
        return "-"
    return (fmt + " ± " + fmt).format(mean, (high - low) / 2) if math.isfinite(high) else fmt.format(mean)


def _table(rows: Sequence[dict], scenarios: Sequence[str], groups: Sequence[str], cell) -> list[str]:
    lines = ["| agent | " + " | ".join(scenarios) + " |", "|:--|" + "--:|" * len(scenarios)]
    for g in groups:
        cells = [cell([r for r in rows if r["scenario"] == s and r["agent"] == g]) for s in scenarios]
        lines.append(f"| {g} | " + " | ".join(cells) + " |")
    return lines


def _success(mine: Sequence[dict]) -> str:
    done = [int(r["task_success"]) for r in mine if r.get("task_success") not in (None, "")]
    if not done:
        return "-"
    rate, low, high = wilson_ci(sum(done), len(done))
    return f"{rate:.2f} [{low:.2f}, {high:.2f}] ({sum(done)}/{len(done)})"


def results_markdown(headers: Sequence[dict], rows: Sequence[dict], title: str, plot_name: str | None) -> str:
    """The page (module docstring) for the pooled rows of the folders whose headers are given."""
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    groups = list(dict.fromkeys(r["agent"] for r in rows))
    for r in rows:
        r["score"] = _float(r["score"])
    summary = score_summary(rows, groups, scenarios)
    splits = sorted({str(h.get("split")) for h in headers})
    lines = [f"# {title}", "",
             (f"Suite version {load_suite().version}, score version {summary['version']} "
              f"([the definition](benchmark.md)), split {', '.join(splits)}; made by `highway-loop report` from "
              f"{len(headers)} run folder{'s' if len(headers) > 1 else ''}, {len(rows)} episodes. Regenerate with:"),
             "",
             "```bash", "highway-loop report " + " ".join(h["folder"] for h in headers) + " --out THIS_FILE", "```",
             "", score_markdown(summary)]
    if plot_name:
        lines += [f"![benchmark score per scenario]({plot_name})", ""]
    tasks = [s for s in scenarios if any(r["scenario"] == s and r.get("task_success") not in (None, "") for r in rows)]
    if tasks:
        lines += ["## Task success", "", "Share of episodes whose task was done, with its 95 % Wilson interval.", ""]
        lines += _table(rows, tasks, groups, _success) + [""]
    lines += ["## Mean speed [mph]", "", "Mean ± half-width of the 95 % Student-t interval over the episodes.", ""]
    lines += _table(rows, scenarios, groups, lambda m: _cell([_float(r["mean_speed_mph"]) for r in m])) + [""]
    lines += ["## Safety", "", "Collisions per episode (at fault / all), then incidents of any kind per episode.", ""]

    def safety(mine: Sequence[dict]) -> str:
        if not mine:
            return "-"
        at_fault = np.mean([_float(r.get("at_fault_collisions")) for r in mine])
        return (f"{at_fault:.2f} / {np.mean([_float(r['collisions']) for r in mine]):.2f}; "
                f"{np.mean([_float(r['incidents']) for r in mine]):.2f}")

    lines += _table(rows, scenarios, groups, safety) + [""]
    lines += run_lines(rows, groups, scenarios)
    lines += ["## The runs", ""] + [f"- `{h['folder']}`: `{command_of(h)}`" for h in headers] + [""]
    return "\n".join(lines)


def run_lines(rows: Sequence[dict], groups: Sequence[str], scenarios: Sequence[str],
              reference: str = "fsm") -> list[str]:
    """A learned driver's runs one by one (its training seeds): the section "Every run", empty
    when no group has more than one run. Each run is scored as a group of its own."""
    many = [g for g in groups if len({r.get("member", g) for r in rows if r["agent"] == g}) > 1]
    if not many:
        return []
    lines = ["## Every run", "", f"A learned driver's runs (model files, one per training seed) each alone: the suite "
             f"IQM, less the {reference}'s paired by seed, task successes and overrides per episode.", "",
             f"| agent | run | suite IQM | IQM − {reference} | task successes | overrides / episode |",
             "|:--|:--|--:|--:|--:|--:|"]
    for g in many:
        members = list(dict.fromkeys(str(r.get("member", g)) for r in rows if r["agent"] == g))
        for m in members:
            name = f"{g} · {Path(m).stem}"
            mine = [dict(r, agent=name) for r in rows if r["agent"] == g and str(r.get("member", g)) == m]
            theirs = [r for r in rows if r["agent"] == reference]
            summary = score_summary(mine + theirs, [name, reference], scenarios)
            stat, diff = summary["iqm"][name], summary.get("difference", {}).get(name)
            done = [int(r["task_success"]) for r in mine if r.get("task_success") not in (None, "")]
            overrides = np.mean([_float(r["overrides"]) for r in mine])
            paired = "-" if diff is None else f"{diff['difference']:+.3f} [{diff['ci_low']:+.3f}, {diff['ci_high']:+.3f}]"
            lines.append(f"| {g} | `{m}` | {stat['iqm']:.3f} [{stat['ci_low']:.3f}, {stat['ci_high']:.3f}] | {paired} | "
                         f"{f'{sum(done)}/{len(done)}' if done else '-'} | {overrides:.2f} |")
    return lines + [""]


def plot_scores(rows: Sequence[dict], path: Path) -> None:
    """Bars of the mean score per scenario and driver, with 95 % t-intervals."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    groups = list(dict.fromkeys(r["agent"] for r in rows))
    width = 0.8 / max(len(groups), 1)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(scenarios) + 2), 3.6))
    for k, g in enumerate(groups):
        stats = [mean_ci([float(r["score"]) for r in rows if r["scenario"] == s and r["agent"] == g])
                 for s in scenarios]
        means = np.array([m for m, *_ in stats])
        half = np.array([(h - lo) / 2 if math.isfinite(h) else 0.0 for _, lo, h, _ in stats])
        ax.bar(np.arange(len(scenarios)) + k * width, means, width, yerr=half, label=g, capsize=2)
    ax.set_xticks(np.arange(len(scenarios)) + 0.4 - width / 2, scenarios, rotation=30, ha="right")
    ax.set_ylim(0.0, 1.0)
    ax.set_ylabel("benchmark score")
    ax.legend(fontsize=8, ncols=min(len(groups), 6))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_results(folders: Sequence[str | os.PathLike], out: str | os.PathLike, title: str = "Results",
                  plot: bool = True) -> str:
    """Check the folders, pool them and write the page at ``out`` (and ``<stem>_scores.png`` beside
    it); returns the page."""
    out_path = Path(out)
    if out_path.suffix != ".md":
        raise ConfigError(f"--out: the page must be a .md file, got {str(out_path)!r}")
    headers, rows = pool_runs(folders)
    plot_path = out_path.with_name(out_path.stem + "_scores.png") if plot else None
    page = results_markdown(headers, rows, title, plot_path.name if plot_path else None)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(page, encoding="utf-8")
    if plot_path:
        plot_scores(rows, plot_path)
    return page


def add_report_command(sub) -> None:
    """``highway-loop report RUN_DIR... --out FILE.md``."""
    rep = sub.add_parser("report", help="write a results page from evaluate run folders",
                         description="Pool the episodes of highway-loop evaluate folders (made with this "
                                     "checkout's suite and score versions) and write a Markdown results page: the "
                                     "benchmark score, task success, speeds and safety, with the commands that made "
                                     "the folders and a plot beside the page.")
    rep.add_argument("runs", nargs="+", metavar="RUN_DIR", help="evaluate output folders")
    rep.add_argument("--out", required=True, metavar="FILE.md", help="the page to write")
    rep.add_argument("--title", default="Results", help="the page's title")
    rep.add_argument("--no-plots", action="store_true", help="no score plot")
    rep.set_defaults(func=_report)


def _report(args: argparse.Namespace) -> int:
    write_results(args.runs, args.out, title=args.title, plot=not args.no_plots)
    print(f"wrote {args.out} from {len(args.runs)} run folder{'s' if len(args.runs) > 1 else ''}")
    return 0
