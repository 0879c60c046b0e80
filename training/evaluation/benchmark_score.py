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
aggregate is the IQM over scenarios with rliable's stratified bootstrap (``stats.stratified_bootstrap_ci``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from envs.config import ConfigError, load_yaml
from training.evaluation.stats import mean_ci, stratified_bootstrap_ci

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


def score_summary(rows: Sequence[Mapping[str, Any]], groups: Sequence[str], scenarios: Sequence[str | None], *,
                  confidence: float = 0.95, reps: int = 2000, seed: int = 0) -> dict[str, Any]:
    """Per scenario and group the mean score with its Student-t interval, and per group the IQM over
    the scenarios' episodes (paired by seed) with the stratified bootstrap's percentile interval."""
    spec = score_spec()
    out: dict[str, Any] = {"version": spec["version"], "scenarios": {}, "iqm": {}}
    per_group: dict[str, list[np.ndarray]] = {g: [] for g in groups}
    for name in scenarios:
        mine = [r for r in rows if r.get("scenario") == name]
        cells = {}
        for group in groups:
            values = np.array([float(r["score"]) for r in mine if r["agent"] == group], dtype=float)
            if values.size:
                mean, low, high, n = mean_ci(values, confidence)
                cells[group] = {"mean": mean, "ci_low": low, "ci_high": high, "n": n}
                per_group[group].append(values)
        out["scenarios"][name or "all episodes"] = cells
    for group, columns in per_group.items():
        if not columns:
            continue
        n = min(len(c) for c in columns)
        matrix = np.column_stack([c[:n] for c in columns])   # (episodes, scenarios)
        point, low, high = stratified_bootstrap_ci(matrix, reps=reps, confidence=confidence, seed=seed)
        out["iqm"][group] = {"iqm": point, "ci_low": low, "ci_high": high, "scenarios": matrix.shape[1],
                             "episodes": int(matrix.size)}
    return out


def score_markdown(summary: Mapping[str, Any], confidence: float = 0.95) -> str:
    """The summary's section on the benchmark score."""
    groups = list(dict.fromkeys(g for cells in summary["scenarios"].values() for g in cells))
    names = list(summary["scenarios"])
    lines = [f"## Benchmark score (v{summary['version']}, docs/benchmark.md)", "",
             ("Per episode in [0, 1]: hard gates (an at-fault collision, a closure incursion, a limit broken) times "
              "the weighted mean of progress, task, TTC margin, comfort and courtesy (configs/score.yaml). Cells: "
              f"mean ± half-width of the {confidence:.0%} Student-t interval; IQM: over the scenarios' episodes, "
              "stratified bootstrap."), "",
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
    return "\n".join(lines) + "\n"
