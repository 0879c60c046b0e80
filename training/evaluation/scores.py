"""Normalised scores over a scenario suite: the share of the achievable gain a driver captures.

Per scenario, on the mean lap speed x (mph) of episodes paired by seed::

    score(driver) = mean(x_driver − x_idm) / mean(x_ref − x_idm)

so IDM (ACC only, never a lane change: what the traffic's flow gives for free) scores 0 and the
reference 1. The reference is the privileged search driver ``lookahead`` when it ran; without it
the best driver present (the highest mean speed other than IDM's) stands in, the table says so,
and the scores then say how close a driver comes to the best of those measured, not to what is
achievable (and, the reference being picked on the same episodes, they flatter it slightly).

Intervals (``confidence``, 95 % by default) are a *paired percentile bootstrap* over the seeds:
each replicate draws the scenario's seeds with replacement — the same draw for the driver, IDM
and the reference — and takes the ratio of the replicate's mean differences, so the numerator's
and the denominator's noise (and their correlation) are both in it. A replicate whose reference
gap is not positive has no finite ratio: it counts as +∞ (or −∞ for a negative numerator), the
limit as the gap shrinks to 0+, so an interval reaches infinity when the gap is not resolved.
A scenario's gap is *resolved* when the Student-t interval of the paired ``x_ref − x_idm`` lies
above 0.

The suite's aggregate is rliable's (Agarwal et al., 2021): the interquartile mean of the per-
episode normalised scores ``(x_driver,e − x_idm,e) / gap`` (their mean over a scenario's episodes
is that scenario's score) over the scenarios whose gap is resolved and at least the suite's
``scoring.min_gap_mph`` — a ratio over a gap of a few tenths of a mph is noise: in light traffic
a random driver scores about −20 — with a *stratified* bootstrap that resamples episodes within
each scenario and recomputes each scenario's gap from the same draw.
With one training run per driver, the episodes play rliable's runs. A driver with several
models (a group) enters with the mean of its models at each seed.

Nothing here runs an episode: the functions take the CSV rows of ``highway-loop evaluate``.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from training.evaluation.stats import iqm, mean_ci

LOW = "idm"
"""The driver that scores 0: ACC, no lane change."""

HIGH = "lookahead"
"""The driver that scores 1 when it ran: the privileged search reference."""


def paired_values(rows: Sequence[Mapping[str, Any]], groups: Sequence[str], metric: str = "mean_speed_mph",
                  ) -> tuple[list[int], dict[str, np.ndarray]]:
    """The seeds every group drove (with a finite ``metric``) and each group's value per seed, in
    seed order; a group of several models has the mean of its models at each seed."""
    per: dict[str, dict[int, list[float]]] = {g: {} for g in groups}
    for row in rows:
        value = row.get(metric)
        if row.get("agent") in per and value is not None and math.isfinite(float(value)):
            per[row["agent"]].setdefault(int(row["seed"]), []).append(float(value))
    seeds = sorted(set.intersection(*(set(v) for v in per.values()))) if per else []
    return seeds, {g: np.array([np.mean(per[g][s]) for s in seeds], dtype=float) for g in groups}


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """num / den, with a non-positive den read as den → 0+: ±∞ by the numerator's sign (0 for 0)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(den > 0.0, num / np.where(den > 0.0, den, 1.0), np.sign(num) * np.inf)
    return np.nan_to_num(out, nan=0.0, posinf=np.inf, neginf=-np.inf)


def _percentiles(values: np.ndarray, confidence: float) -> tuple[float, float]:
    """The percentile interval, by order statistics (``inverted_cdf``: an infinite replicate gives an
    infinite bound, never NaN)."""
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(values, [alpha, 1.0 - alpha], method="inverted_cdf")
    return float(low), float(high)


def choose_reference(values: Mapping[str, np.ndarray], low: str = LOW, high: str = HIGH) -> tuple[str | None, str]:
    """``(reference group, how it was chosen)``: ``high`` when present, else the best mean other
    than ``low`` (``"best present"``), else None."""
    if high in values:
        return high, high
    others = {g: float(np.mean(v)) for g, v in values.items() if g != low and len(v)}
    if not others:
        return None, "none"
    return max(others, key=others.get), "best present"


def scenario_scores(values: Mapping[str, np.ndarray], *, low: str = LOW, high: str = HIGH, reps: int = 2000,
                    confidence: float = 0.95, seed: int = 0) -> dict[str, Any]:
    """The normalised scores of one scenario from each group's paired values (the same seeds, in
    the same order): per group ``score``, ``ci_low``, ``ci_high``, and the reference's ``gap``
    [mph] with its Student-t interval, ``resolved``, ``n``; ``reason`` when there are no scores."""
    ref, chosen = choose_reference(values, low, high)
    n = len(next(iter(values.values()))) if values else 0
    out: dict[str, Any] = {"low": low, "reference": ref, "reference_kind": chosen, "n": n, "scores": {},
                           "gap": math.nan, "gap_ci": [math.nan, math.nan], "resolved": False, "reason": None}
    if low not in values:
        out["reason"] = f"no {low} episodes: nothing to normalise from"
        return out
    if ref is None:
        out["reason"] = f"only {low} ran: no reference"
        return out
    if n == 0:
        out["reason"] = "no seed that every driver completed"
        return out
    gap_per_seed = values[ref] - values[low]
    gap, gap_low, gap_high, _ = mean_ci(gap_per_seed, confidence)
    out.update(gap=gap, gap_ci=[gap_low, gap_high], resolved=bool(math.isfinite(gap_low) and gap_low > 0.0))
    if not gap > 0.0:
        out["reason"] = f"{ref} is not faster than {low} here (gap {gap:+.2f})"
        return out
    draws = np.random.default_rng(seed).integers(0, n, size=(reps, n))
    gap_reps = gap_per_seed[draws].mean(axis=1)
    for group, x in values.items():
        diff = x - values[low]
        low_ci, high_ci = _percentiles(_ratio(diff[draws].mean(axis=1), gap_reps), confidence)
        out["scores"][group] = {"score": float(diff.mean() / gap), "ci_low": low_ci, "ci_high": high_ci}
    return out


def aggregate_iqm(per_scenario: Mapping[str, Mapping[str, np.ndarray]], *, low: str, reference: Mapping[str, str],
                  groups: Sequence[str], reps: int = 2000, confidence: float = 0.95,
                  seed: int = 0) -> dict[str, dict[str, Any]]:
    """Per group, the IQM of its per-episode normalised scores over the scenarios of
    ``per_scenario`` (scenario → group → paired values; ``reference``: scenario → its reference
    group), with the stratified bootstrap's percentile interval (module docstring)."""
    rng = np.random.default_rng(seed)
    names = list(per_scenario)
    draws = {s: rng.integers(0, len(per_scenario[s][low]), size=(reps, len(per_scenario[s][low]))) for s in names}
    out: dict[str, dict[str, Any]] = {}
    for group in groups:
        mine = [s for s in names if group in per_scenario[s]]
        if not mine:
            continue
        point, boot = [], []
        for s in mine:
            values, idx = per_scenario[s], draws[s]
            gap = values[reference[s]] - values[low]
            diff = values[group] - values[low]
            point.append(diff / gap.mean())
            boot.append(_ratio(diff[idx], np.broadcast_to(gap[idx].mean(axis=1)[:, None], idx.shape)))
        replicates = np.asarray(iqm(np.concatenate(boot, axis=1), axis=1))
        low_ci, high_ci = _percentiles(np.nan_to_num(replicates, nan=np.inf), confidence)
        out[group] = {"iqm": iqm(np.concatenate(point)), "ci_low": low_ci, "ci_high": high_ci,
                      "scenarios": mine, "episodes": int(sum(len(per_scenario[s][low]) for s in mine))}
    return out


def spread(values: Mapping[str, np.ndarray], *, low: str = LOW, confidence: float = 0.95) -> dict[str, Any] | None:
    """The best driver's paired gain over ``low`` in one scenario: ``best``, ``mean``, ``ci_low``,
    ``ci_high`` [mph] (the t-interval of the per-seed differences); None without ``low`` or another driver."""
    others = {g: float(np.mean(v)) for g, v in values.items() if g != low and len(v)}
    if low not in values or not others:
        return None
    best = max(others, key=others.get)
    mean, lo, hi, n = mean_ci(values[best] - values[low], confidence)
    return {"best": best, "mean": mean, "ci_low": lo, "ci_high": hi, "n": n}


def suite_scores(rows: Sequence[Mapping[str, Any]], scenarios: Sequence[str], groups: Sequence[str], *,
                 metric: str = "mean_speed_mph", low: str = LOW, high: str = HIGH, min_gap: float = 0.0,
                 reps: int = 2000, confidence: float = 0.95, seed: int = 0) -> dict[str, Any]:
    """Every scenario's normalised scores and spread, and the IQM aggregate over the scenarios
    whose reference gap is resolved and at least ``min_gap`` (the suite's ``scoring.min_gap_mph``),
    from the rows of a suite run (each with ``scenario``, ``agent``, ``seed``, ``metric``)."""
    per_scenario: dict[str, Any] = {}
    paired: dict[str, dict[str, np.ndarray]] = {}
    for k, name in enumerate(scenarios):
        mine = [r for r in rows if r.get("scenario") == name]
        present = [g for g in groups if any(r["agent"] == g for r in mine)]
        seeds, values = paired_values(mine, present, metric)
        result = scenario_scores(values, low=low, high=high, reps=reps, confidence=confidence, seed=seed + k)
        result["seeds"] = seeds
        result["spread"] = spread(values, low=low, confidence=confidence)
        result["counted"] = bool(result["resolved"] and result["gap"] >= min_gap)
        if result["reason"] is None and not result["counted"]:
            result["reason"] = ("gap not resolved" if not result["resolved"]
                                else f"gap {result['gap']:+.2f} under the suite's least {min_gap:g}")
        per_scenario[name] = result
        if result["counted"]:
            paired[name] = values
    reference = {s: per_scenario[s]["reference"] for s in paired}
    aggregate = aggregate_iqm(paired, low=low, reference=reference, groups=groups, reps=reps,
                              confidence=confidence, seed=seed) if paired else {}
    return {"metric": metric, "low": low, "high": high, "min_gap": min_gap, "reference_present": any(r["reference_kind"] == high for r in per_scenario.values()),
            "scenarios": per_scenario, "aggregate": aggregate, "aggregate_scenarios": list(paired),
            "left_out": [s for s in scenarios if s not in paired]}
