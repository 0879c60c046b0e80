"""The benchmark score: one number in [0, 1] per episode, hard gates times a weighted mean of terms.

Defined in ``docs/benchmark.md`` and set by ``configs/score.yaml`` (its ``version`` is the score's;
scores of two versions are never compared). Per episode (a row of ``episodes.csv``)::

    score = gate × Σ_k w_k · term_k / Σ_k w_k          (k over the terms that apply)

* **gate** 0 on an at-fault collision, a closure incursion or a hard limit broken by the Udacity
  rubric (the judge's smoothed acceleration or jerk, the speed limit, off the road, straddling a
  line too long), else 1;
* **terms**, each in [0, 1]: ``progress`` the mean speed over the speed limit (capped at 1),
  ``task`` 1 when the task was done (only where there is a task), ``ttc`` the share of decisions
  whose TTC to the leader is at least nuPlan's bound, ``comfort`` the share of ticks within
  nuPlan's comfort bounds, ``courtesy`` the follower's hardest braking mapped linearly from 1 (at
  most MOBIL's safe deceleration) to 0 (the traffic's braking cap).

Nothing here runs an episode: the functions take the rows of ``highway-loop evaluate``. The suite's
aggregate is rliable's: the IQM of the (runs × scenarios) matrix of mean scores, with a stratified
bootstrap interval (``score_summary``).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from envs.config import ConfigError, load_yaml
from training.evaluation.stats import iqm, mean_ci

SCORE_FILE = "score.yaml"
TERMS = ("progress", "task", "ttc", "comfort", "courtesy")
GATE_COLUMNS = ("at_fault_collisions", "closure_incidents", "limit_violations", "off_road", "straddle_incidents")
"""An episode with any of these above 0 scores 0."""


def score_spec(data: Mapping[str, Any] | None = None, where: str = f"configs/{SCORE_FILE}") -> dict:
    """The checked score definition (the shipped file's unless ``data``); ConfigError naming the key."""
    data = load_yaml(SCORE_FILE) if data is None else data
    if not isinstance(data, Mapping) or set(data) != {"version", "weights", "courtesy"}:
        raise ConfigError(f"{where}: must hold exactly version, weights and courtesy, got {sorted(data or {})}")
    version = data["version"]
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise ConfigError(f"{where}: version: must be an integer >= 1, got {version!r}")
    weights = data["weights"]
    if not isinstance(weights, Mapping) or set(weights) != set(TERMS):
        raise ConfigError(f"{where}: weights: must weigh exactly the terms {', '.join(TERMS)}, got {weights!r}")
    for term in TERMS:
        w = weights[term]
        if not isinstance(w, (int, float)) or isinstance(w, bool) or not math.isfinite(w) or w < 0:
            raise ConfigError(f"{where}: weights.{term}: must be a number >= 0, got {w!r}")
    total = float(sum(weights.values()))
    if abs(total - 1.0) > 1e-9:
        raise ConfigError(f"{where}: weights: must sum to 1, they sum to {total:g}")
    courtesy = data["courtesy"]
    if not isinstance(courtesy, Mapping) or set(courtesy) != {"full", "none"}:
        raise ConfigError(f"{where}: courtesy: must hold full and none (m/s^2), got {courtesy!r}")
    full, none = courtesy["full"], courtesy["none"]
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in (full, none)) \
            or not 0.0 <= full < none:
        raise ConfigError(f"{where}: courtesy: needs 0 <= full < none (m/s^2), got full={full!r}, none={none!r}")
    return {"version": version, "weights": {t: float(weights[t]) for t in TERMS},
            "courtesy": {"full": float(full), "none": float(none)}}


def _number(row: Mapping[str, Any], key: str) -> float:
    if key not in row:
        raise KeyError(f"the benchmark score needs the column {key!r} of episodes.csv")
    value = row[key]
    return math.nan if value is None or value == "" else float(value)


def episode_terms(row: Mapping[str, Any], speed_limit_mph: float, spec: Mapping[str, Any]) -> dict[str, float]:
    """The gate and the terms of one episode (``task`` NaN where the episode has no task)."""
    gate = 0.0 if any(_number(row, key) > 0 for key in GATE_COLUMNS) else 1.0
    success = row.get("task_success")
    brake = _number(row, "max_follower_brake")
    full, none = spec["courtesy"]["full"], spec["courtesy"]["none"]
    return {
        "gate": gate,
        "progress": float(np.clip(_number(row, "mean_speed_mph") / speed_limit_mph, 0.0, 1.0)),
        "task": math.nan if success is None or success == "" else float(success),
        "ttc": _number(row, "ttc_ok_share"),
        "comfort": _number(row, "comfort_share"),
        "courtesy": 1.0 if not brake > full else float(np.clip((none - brake) / (none - full), 0.0, 1.0)),
    }


def episode_score(row: Mapping[str, Any], speed_limit_mph: float, spec: Mapping[str, Any] | None = None) -> float:
    """The episode's score in [0, 1] (module docstring); the terms that do not apply (no task) are
    left out and the other weights renormalised."""
    spec = score_spec() if spec is None else spec
    terms = episode_terms(row, speed_limit_mph, spec)
    weights = {t: w for t, w in spec["weights"].items() if math.isfinite(terms[t])}
    total = sum(weights.values())
    mean = sum(w * terms[t] for t, w in weights.items()) / total if total > 0 else 0.0
    return terms["gate"] * mean


def add_scores(rows: Sequence[dict], speed_limit_mph: Mapping[str | None, float],
               spec: Mapping[str, Any] | None = None) -> None:
    """Write each row's ``score`` (``speed_limit_mph``: by the row's ``scenario``, None without one)."""
    spec = score_spec() if spec is None else spec
    for row in rows:
        row["score"] = episode_score(row, speed_limit_mph[row.get("scenario")], spec)


def _run_means(rows: Sequence[Mapping[str, Any]], group: str, scenario: str | None) -> list[np.ndarray]:
    """The episode scores of each run (``member``: a model file, or the driver) of ``group`` on ``scenario``."""
    runs: dict[str, list[float]] = {}
    for r in rows:
        if r.get("scenario") == scenario and r["agent"] == group:
            runs.setdefault(str(r.get("member", group)), []).append(float(r["score"]))
    return [np.asarray(v, dtype=float) for v in runs.values()]


def _resampled_run_means(runs: Sequence[np.ndarray], reps: int, rng: np.random.Generator) -> np.ndarray:
    """(reps, runs) bootstrap replicates of one scenario's run means: runs drawn with replacement,
    then each drawn run's episodes drawn with replacement (a rule-based driver is one run, so its
    interval is the episodes' alone)."""
    counts = np.array([v.size for v in runs])
    width = int(counts.max())
    table = np.zeros((len(runs), width))
    for i, v in enumerate(runs):
        table[i, :v.size] = v
    picked = rng.integers(0, len(runs), size=(reps, len(runs)))                    # (reps, runs)
    n = counts[picked][..., None]                                                  # (reps, runs, 1)
    episode = np.floor(rng.random((reps, len(runs), width)) * n).astype(np.int64)  # within each run's own count
    used = np.arange(width)[None, None, :] < n
    drawn = table[picked[..., None], episode]
    return np.where(used, drawn, 0.0).sum(axis=-1) / n[..., 0]


def _group_rng(seed: int, name: str) -> np.random.Generator:
    """The bootstrap's generator for one group: its interval does not depend on the other groups."""
    return np.random.default_rng([seed, zlib.crc32(name.encode("utf-8"))])


def _seed_matrix(rows: Sequence[Mapping[str, Any]], group: str, scenario: str | None,
                 seeds: Sequence[Any]) -> np.ndarray:
    """(runs, seeds) scores of ``group`` on ``scenario``, the columns in the order of ``seeds``."""
    runs: dict[str, dict[Any, float]] = {}
    for r in rows:
        if r.get("scenario") == scenario and r["agent"] == group:
            runs.setdefault(str(r.get("member", group)), {})[r.get("seed")] = float(r["score"])
    return np.array([[by_seed[s] for s in seeds] for by_seed in runs.values()], dtype=float)


def iqm_difference(rows: Sequence[Mapping[str, Any]], group: str, reference: str,
                   scenarios: Sequence[str | None], *, confidence: float = 0.95, reps: int = 2000,
                   seed: int = 0) -> dict[str, Any] | None:
    """The suite IQM of ``group`` less that of ``reference`` over the scenarios both drove, with a
    paired stratified bootstrap: per scenario the same episode seeds are drawn for both (the
    drivers met the same traffic), and each group's runs are drawn again. None when they share
    no scenario and seed."""
    draws: dict[str, list[np.ndarray]] = {group: [], reference: []}
    points: dict[str, list[np.ndarray]] = {group: [], reference: []}
    rng = _group_rng(seed, f"{group} - {reference}")
    for name in scenarios:
        seeds_of: dict[tuple[str, str], set] = {}  # per run of either driver: the seeds it drove here
        for r in rows:
            if r.get("scenario") == name and r["agent"] in (group, reference):
                seeds_of.setdefault((r["agent"], str(r.get("member", r["agent"]))), set()).add(r.get("seed"))
        if {g for g, _ in seeds_of} != {group, reference}:
            continue
        common = sorted(set.intersection(*seeds_of.values()), key=str)  # the seeds every run drove
        if not common:
            continue
        episodes = rng.integers(0, len(common), size=(reps, len(common)))   # shared by both drivers
        for g in (group, reference):
            m = _seed_matrix(rows, g, name, common)
            picked = rng.integers(0, m.shape[0], size=(reps, m.shape[0]))
            draws[g].append(m[picked[..., None], episodes[:, None, :]].mean(axis=-1))  # (reps, runs)
            points[g].append(m.mean(axis=1))
    if not draws[group]:
        return None
    diff = iqm(np.concatenate(draws[group], axis=1), axis=1) - iqm(np.concatenate(draws[reference], axis=1), axis=1)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(diff, [alpha, 1.0 - alpha])
    return {"difference": iqm(np.concatenate(points[group])) - iqm(np.concatenate(points[reference])),
            "ci_low": float(low), "ci_high": float(high), "scenarios": len(draws[group]), "reference": reference}


def score_summary(rows: Sequence[Mapping[str, Any]], groups: Sequence[str], scenarios: Sequence[str | None], *,
                  confidence: float = 0.95, reps: int = 2000, seed: int = 0,
                  reference: str | None = "fsm") -> dict[str, Any]:
    """Per scenario and group the mean score with its Student-t interval over the episodes, and per
    group the suite's IQM (docs/benchmark.md).

    The IQM is rliable's aggregate over the (runs × scenarios) matrix whose entries are a run's mean
    score on a scenario; a group's runs are its ``member`` models (training seeds), a rule-based
    driver is a single run, so its IQM is over the scenarios' means. The interval is the percentile
    interval of a stratified bootstrap: within each scenario the runs are drawn again, and within
    each drawn run its episodes.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if reps < 1:
        raise ValueError(f"reps must be >= 1, got {reps}")
    spec = score_spec()
    out: dict[str, Any] = {"version": spec["version"], "scenarios": {}, "iqm": {}}
    per_group: dict[str, list[list[np.ndarray]]] = {g: [] for g in groups}
    for name in scenarios:
        cells = {}
        for group in groups:
            runs = _run_means(rows, group, name)
            if runs:
                mean, low, high, n = mean_ci(np.concatenate(runs), confidence)
                cells[group] = {"mean": mean, "ci_low": low, "ci_high": high, "n": n, "runs": len(runs)}
                per_group[group].append(runs)
        out["scenarios"][name or "all episodes"] = cells
    alpha = (1.0 - confidence) / 2.0
    for group, per_scenario in per_group.items():
        if not per_scenario:
            continue
        rng = _group_rng(seed, group)
        entries = np.concatenate([[v.mean() for v in runs] for runs in per_scenario])
        replicates = np.concatenate([_resampled_run_means(runs, reps, rng) for runs in per_scenario], axis=1)
        low, high = np.quantile(iqm(replicates, axis=1), [alpha, 1.0 - alpha])
        out["iqm"][group] = {"iqm": iqm(entries), "ci_low": float(low), "ci_high": float(high),
                             "scenarios": len(per_scenario), "runs": max(len(r) for r in per_scenario),
                             "episodes": int(sum(v.size for runs in per_scenario for v in runs))}
    if reference in out["iqm"]:  # every other group against the reference, paired by seed
        out["difference"] = {g: d for g in out["iqm"] if g != reference
                             for d in [iqm_difference(rows, g, reference, scenarios, confidence=confidence,
                                                      reps=reps, seed=seed)] if d is not None}
    return out


def score_markdown(summary: Mapping[str, Any], confidence: float = 0.95) -> str:
    """The summary's section on the benchmark score."""
    groups = list(dict.fromkeys(g for cells in summary["scenarios"].values() for g in cells))
    names = list(summary["scenarios"])
    lines = [f"## Benchmark score (v{summary['version']}, docs/benchmark.md)", "",
             ("Per episode in [0, 1]: hard gates (an at-fault collision, a closure incursion, a limit broken) times "
              "the weighted mean of progress, task, TTC margin, comfort and courtesy (configs/score.yaml). Cells: "
              f"mean ± half-width of the {confidence:.0%} Student-t interval over the episodes; IQM: of the runs' "
              "mean scores over the scenarios (a rule-based driver is one run), stratified bootstrap interval."), "",
             "| agent | " + " | ".join(names) + " | IQM (suite) |", "|:--|" + "--:|" * (len(names) + 1)]
    for group in groups:
        cells = []
        for name in names:
            c = summary["scenarios"][name].get(group)
            cells.append("-" if c is None else f"{c['mean']:.3f} ± {(c['ci_high'] - c['ci_low']) / 2:.3f}"
                         if math.isfinite(c["ci_high"]) else f"{c['mean']:.3f}")
        agg = summary["iqm"].get(group)
        cells.append("-" if agg is None else f"{agg['iqm']:.3f} [{agg['ci_low']:.3f}, {agg['ci_high']:.3f}]")
        lines.append(f"| {group} | " + " | ".join(cells) + " |")
    if len(groups) > 1:  # how far apart the drivers' means are: what a scenario can tell apart
        spreads = []
        for name in names:
            means = [c["mean"] for c in summary["scenarios"][name].values()]
            spreads.append(f"{max(means) - min(means):.3f}" if len(means) > 1 else "-")
        iqms = [a["iqm"] for a in summary["iqm"].values()]
        lines.append("| *spread (max − min)* | " + " | ".join(spreads) + f" | {max(iqms) - min(iqms):.3f} |")
    differences = summary.get("difference") or {}
    if differences:
        reference = next(iter(differences.values()))["reference"]
        lines += ["", f"Suite IQM less {reference}'s, paired by seed ({confidence:.0%} stratified bootstrap over the "
                  "seeds and the runs):", "", f"| agent | IQM − {reference} |", "|:--|--:|"]
        lines += [f"| {g} | {d['difference']:+.3f} [{d['ci_low']:+.3f}, {d['ci_high']:+.3f}] |"
                  for g, d in differences.items()]
    return "\n".join(lines) + "\n"
