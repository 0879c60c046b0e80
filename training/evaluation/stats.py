"""Statistics for the benchmark tables: Student-t intervals, the interquartile mean, and
stratified-bootstrap intervals for it.

``mean_ci`` is for one agent's episodes (a paired, fixed set of seeds). ``iqm`` and
``stratified_bootstrap_ci`` are the aggregate that is trusted for learned policies over several
training runs (Agarwal et al., 2021, "Deep RL at the edge of the statistical precipice"): the
scores form a ``(runs, tasks)`` matrix; the IQM is the mean of the middle 50 % of all its entries;
its interval resamples the runs with replacement *within each task* (column) independently, and
takes the percentiles of the IQMs of the resampled matrices. Implemented here in numpy.
``wilson_ci`` is for a rate (a task's successes out of its episodes).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
from scipy import stats as _st


def finite(values) -> np.ndarray:
    """The finite entries of ``values`` (None and NaN dropped) as float64."""
    arr = np.array([np.nan if v is None else v for v in np.ravel(np.asarray(values, dtype=object))], dtype=float)
    return arr[np.isfinite(arr)]


def mean_ci(values, confidence: float = 0.95) -> tuple[float, float, float, int]:
    """Mean and Student-t confidence interval of the finite ``values``: ``(mean, low, high, n)``.

    A constant column gives a zero-width interval. With one value the interval is unknown (NaN
    bounds); with none, everything is NaN.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    x = finite(values)
    n = len(x)
    if n == 0:
        return math.nan, math.nan, math.nan, 0
    mean = float(np.mean(x))
    if n == 1:
        return mean, math.nan, math.nan, 1
    sd = float(np.std(x, ddof=1))
    if sd == 0.0 or np.all(x == x[0]):
        return mean, mean, mean, n
    half = float(_st.t.ppf(0.5 + confidence / 2.0, n - 1)) * sd / math.sqrt(n)
    return mean, mean - half, mean + half, n


def wilson_ci(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float, float]:
    """A success rate and its Wilson score interval: ``(rate, low, high)``.

    With p̂ = k/n and z the normal quantile at 1 − (1 − confidence)/2, the interval is

        (p̂ + z²/2n ± z·√(p̂(1 − p̂)/n + z²/4n²)) / (1 + z²/n),

    the rates whose score test does not reject k of n (Wilson, 1927). Unlike p̂ ± z·√(p̂(1 − p̂)/n),
    it stays inside [0, 1] and has width at 0 or n successes (0/10 gives [0, 0.278]). 8 of 10 at
    95 %: 0.8 [0.490, 0.943]. No trials: NaN for all three.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if not 0 <= successes <= trials:
        raise ValueError(f"successes must be in [0, trials], got {successes} of {trials}")
    if trials == 0:
        return math.nan, math.nan, math.nan
    n, rate = float(trials), successes / trials
    z = float(_st.norm.ppf(0.5 + confidence / 2.0))
    scale = 1.0 + z * z / n
    centre = (rate + z * z / (2.0 * n)) / scale
    half = z * math.sqrt(rate * (1.0 - rate) / n + z * z / (4.0 * n * n)) / scale
    low = 0.0 if successes == 0 else max(centre - half, 0.0)       # exactly 0 and 1 at the ends
    high = 1.0 if successes == trials else min(centre + half, 1.0)
    return rate, low, high


def iqm(scores, axis: int | None = None) -> np.ndarray | float:
    """Interquartile mean: the mean of what is left after cutting ``floor(n/4)`` entries from
    each end of the sorted scores (``scipy.stats.trim_mean(x, 0.25)``; rliable's definition).

    ``axis=None`` flattens. NaN entries are not allowed here (drop them first)."""
    x = np.asarray(scores, dtype=float)
    if axis is None:
        x = x.reshape(-1)
        axis = 0
    x = np.moveaxis(x, axis, -1)
    n = x.shape[-1]
    if n == 0:
        raise ValueError("iqm of no scores")
    cut = int(0.25 * n)
    x = np.sort(x, axis=-1)[..., cut:n - cut]
    out = np.mean(x, axis=-1)
    return float(out) if np.ndim(out) == 0 else out


def stratified_bootstrap_ci(scores, statistic: Callable[[np.ndarray], np.ndarray] | None = None, *,
                            reps: int = 2000, confidence: float = 0.95,
                            seed: int | None = 0) -> tuple[float, float, float]:
    """Point estimate and percentile interval of ``statistic`` over a ``(runs, tasks)`` matrix.

    Each bootstrap replicate draws, for every task (column) separately, ``runs`` rows with
    replacement; ``statistic`` receives a batch ``(reps, runs, tasks)`` and returns ``(reps,)``.
    The default statistic is the IQM of each replicate's entries. Returns ``(point, low, high)``.
    """
    x = np.asarray(scores, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.size == 0:
        raise ValueError(f"scores must be a non-empty (runs, tasks) matrix, got shape {np.shape(scores)}")
    if not np.all(np.isfinite(x)):
        raise ValueError("scores must be finite (drop missing entries first)")
    if reps < 1:
        raise ValueError(f"reps must be >= 1, got {reps}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if statistic is None:
        def statistic(batch: np.ndarray) -> np.ndarray:
            return np.asarray(iqm(batch.reshape(batch.shape[0], -1), axis=1))
    runs, tasks = x.shape
    point = float(np.asarray(statistic(x[None]))[0])
    rng = np.random.default_rng(seed)
    rows = rng.integers(0, runs, size=(reps, runs, tasks))           # a row per task, per replicate
    batch = x[rows, np.arange(tasks)[None, None, :]]                  # (reps, runs, tasks)
    values = np.asarray(statistic(batch), dtype=float)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(values, [alpha, 1.0 - alpha])
    return point, float(low), float(high)
