"""The benchmark score (training/evaluation/benchmark_score.py, configs/score.yaml): the gates, the
weighted terms, the checks of the definition, and the suite's IQM with its interval."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from envs.config import ConfigError, load_yaml
from training.evaluation.benchmark_score import (
    GATE_COLUMNS,
    episode_score,
    episode_terms,
    score_markdown,
    score_spec,
    score_summary,
)

SPEC = score_spec()


def row(**over) -> dict:
    base = {"mean_speed_mph": 45.0, "task_success": "", "ttc_ok_share": 1.0, "comfort_share": 1.0,
            "max_follower_brake": 1.0, **{k: 0 for k in GATE_COLUMNS}}
    return {**base, **over}


def test_a_clean_fast_episode_scores_its_progress_and_a_perfect_rest():
    w = SPEC["weights"]
    rest = w["ttc"] + w["comfort"] + w["courtesy"]
    expected = (w["progress"] * 0.9 + rest) / (w["progress"] + rest)  # no task: its weight left out
    assert episode_score(row(), 50.0, SPEC) == pytest.approx(expected)
    assert episode_score(row(mean_speed_mph=60.0), 50.0, SPEC) == pytest.approx(1.0)  # progress capped


@pytest.mark.parametrize("gate", GATE_COLUMNS)
def test_every_gate_zeroes_the_score(gate):
    assert episode_score(row(**{gate: 1}), 50.0, SPEC) == 0.0


def test_the_task_weighs_in_where_there_is_one():
    done, missed = episode_score(row(task_success=1), 50.0, SPEC), episode_score(row(task_success=0), 50.0, SPEC)
    assert done - missed == pytest.approx(SPEC["weights"]["task"])  # all weights apply: they sum to 1


def test_courtesy_falls_from_mobils_safe_deceleration_to_the_braking_cap():
    full, none = SPEC["courtesy"]["full"], SPEC["courtesy"]["none"]
    assert episode_terms(row(max_follower_brake=full), 50.0, SPEC)["courtesy"] == 1.0
    assert episode_terms(row(max_follower_brake=0.5 * (full + none)), 50.0, SPEC)["courtesy"] == pytest.approx(0.5)
    assert episode_terms(row(max_follower_brake=none + 1.0), 50.0, SPEC)["courtesy"] == 0.0


def test_a_row_without_a_needed_column_is_named():
    bad = row()
    del bad["comfort_share"]
    with pytest.raises(KeyError, match="comfort_share"):
        episode_score(bad, 50.0, SPEC)


@pytest.mark.parametrize("change, named", [
    (lambda d: d["weights"].update(progress=0.5), "must sum to 1"),
    (lambda d: d["weights"].update(ttc=-0.1, progress=0.65), "weights.ttc"),
    (lambda d: d["weights"].pop("comfort"), "weights"),
    (lambda d: d["courtesy"].update(full=9.0), "courtesy"),
    (lambda d: d.update(version=0), "version"),
    (lambda d: d.update(extra=1), "exactly version, weights and courtesy"),
])
def test_a_bad_score_definition_is_refused_by_name(change, named):
    data = copy.deepcopy(load_yaml("score.yaml"))
    change(data)
    with pytest.raises(ConfigError, match=named):
        score_spec(data, "my-score.yaml")


def test_the_summary_separates_a_better_driver_with_intervals():
    rng = np.random.default_rng(0)
    rows = []
    for scenario in ("a", "b"):
        for seed in range(30):
            rows.append({"scenario": scenario, "agent": "low", "seed": seed, "score": float(rng.uniform(0.3, 0.5))})
            rows.append({"scenario": scenario, "agent": "high", "seed": seed, "score": float(rng.uniform(0.7, 0.9))})
    out = score_summary(rows, ["low", "high"], ["a", "b"], reps=500)
    assert out["version"] == SPEC["version"]
    low, high = out["iqm"]["low"], out["iqm"]["high"]
    assert low["ci_low"] <= low["iqm"] <= low["ci_high"] < high["ci_low"] <= high["iqm"] <= high["ci_high"]
    assert out["scenarios"]["a"]["high"]["n"] == 30 and low["scenarios"] == 2
    # the table's last row: how far apart the drivers' means are, per scenario and on the IQM
    spread = score_markdown(out).strip().splitlines()[-1].split("|")[1:-1]
    a = out["scenarios"]["a"]
    assert spread[0].strip() == "*spread (max − min)*"
    assert float(spread[1]) == pytest.approx(a["high"]["mean"] - a["low"]["mean"], abs=5e-4)
    assert float(spread[-1]) == pytest.approx(high["iqm"] - low["iqm"], abs=5e-4)


def test_the_suite_iqm_is_over_the_runs_mean_scores_per_scenario():
    # two runs (training seeds) on four scenarios: 8 entries, the IQM is the mean of the middle 4
    means = {("s1", "a"): 0.1, ("s1", "b"): 0.5, ("s2", "a"): 0.6, ("s2", "b"): 0.7,
             ("s3", "a"): 0.8, ("s3", "b"): 0.9, ("s4", "a"): 0.95, ("s4", "b"): 1.0}
    rows = [{"scenario": sc, "agent": "ppo", "member": run, "seed": seed, "score": m + d}
            for (sc, run), m in means.items() for seed, d in enumerate((-0.05, 0.0, 0.05))]
    out = score_summary(rows, ["ppo"], ["s1", "s2", "s3", "s4"], reps=400)
    agg = out["iqm"]["ppo"]
    assert agg["runs"] == 2 and agg["scenarios"] == 4 and agg["episodes"] == 24
    assert agg["iqm"] == pytest.approx((0.6 + 0.7 + 0.8 + 0.9) / 4)
    assert out["scenarios"]["s1"]["ppo"]["runs"] == 2 and out["scenarios"]["s1"]["ppo"]["n"] == 6
    assert agg["ci_low"] < agg["iqm"] < agg["ci_high"]


def test_the_interval_carries_the_spread_between_runs_and_within_them():
    def rows_of(run_means, jitter):
        return [{"scenario": sc, "agent": "g", "member": f"run{k}", "seed": seed, "score": m + jitter[seed]}
                for sc in ("a", "b", "c", "d") for k, m in enumerate(run_means) for seed in range(len(jitter))]

    def width(rows):
        agg = score_summary(rows, ["g"], ["a", "b", "c", "d"], reps=1000)["iqm"]["g"]
        return agg["ci_high"] - agg["ci_low"]

    # one run whose episodes all score alike: nothing to resample, a zero-width interval
    assert width(rows_of([0.8], [0.0] * 10)) == 0.0
    # the same run with its episodes spread: the episodes' spread alone gives the interval its width
    within = width(rows_of([0.8], np.linspace(-0.1, 0.1, 10)))
    assert within > 0.0
    # runs that disagree with each other, each steady: the runs' spread gives it a wider one
    assert width(rows_of([0.6, 0.8, 1.0], [0.0] * 10)) > within


def test_the_difference_to_the_reference_is_paired_by_seed():
    # a driver exactly 0.05 better than the fsm on every seed, while the seeds themselves differ a lot:
    # each IQM's own interval is wide, the paired difference's has no width at all
    rng = np.random.default_rng(1)
    rows = []
    for scenario in ("a", "b", "c", "d"):
        for seed in range(12):
            base = float(rng.uniform(0.3, 0.9))
            rows.append({"scenario": scenario, "agent": "fsm", "seed": seed, "score": base})
            rows.append({"scenario": scenario, "agent": "better", "seed": seed, "score": base + 0.05})
    out = score_summary(rows, ["fsm", "better"], ["a", "b", "c", "d"], reps=500)
    d = out["difference"]["better"]
    assert d["reference"] == "fsm" and d["scenarios"] == 4
    assert d["difference"] == pytest.approx(0.05) and d["ci_low"] == pytest.approx(0.05) == d["ci_high"]
    own = out["iqm"]["better"]
    assert own["ci_high"] - own["ci_low"] > 0.05        # unpaired, the two intervals would overlap
    assert "| better | +0.050 [+0.050, +0.050] |" in score_markdown(out)
    assert "difference" not in score_summary(rows, ["better"], ["a"], reps=50)   # no reference among the groups


def test_the_paired_difference_uses_only_the_seeds_every_run_drove():
    # two runs of the learned group, one of them evaluated on fewer seeds: only the shared ones pair
    rows = [{"scenario": "a", "agent": "fsm", "seed": s, "score": 0.5} for s in range(10)]
    rows += [{"scenario": "a", "agent": "ppo", "member": "s1", "seed": s, "score": 0.6} for s in range(10)]
    rows += [{"scenario": "a", "agent": "ppo", "member": "s2", "seed": s, "score": 0.7} for s in range(5)]
    d = score_summary(rows, ["fsm", "ppo"], ["a"], reps=200)["difference"]["ppo"]
    assert d["scenarios"] == 1 and 0.1 - 1e-9 <= d["ci_low"] <= d["ci_high"] <= 0.2 + 1e-9
