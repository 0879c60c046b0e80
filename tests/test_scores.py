"""Normalised scores from hand-made episode tables: every expected number is worked out by hand here."""

from __future__ import annotations

import math

import numpy as np
import pytest

from training.evaluation.scores import aggregate_iqm, paired_values, scenario_scores, spread, suite_scores


def rows_of(scenario: str, table: dict[str, list[float]], seeds=(1, 2, 3, 4)) -> list[dict]:
    """CSV-like rows, one per agent and seed, as ``highway-loop evaluate --suite`` writes them."""
    return [{"scenario": scenario, "agent": agent, "member": agent, "seed": seed, "mean_speed_mph": value}
            for agent, values in table.items() for seed, value in zip(seeds, values, strict=True)]


# Scenario "a": fsm gains [1, 1, 2, 2] mph over idm, the reference [2, 2, 3, 3]:
# score = 1.5 / 2.5 = 0.6. A bootstrap replicate holding k of the two kinds of seed (1, 2) / (2, 3)
# has the ratio (4 + k) / (8 + k): 0.5 for k = 0 up to 8/12 for k = 4, so every interval lies inside.
A = {"idm": [40.0, 41.0, 42.0, 43.0], "fsm": [41.0, 42.0, 44.0, 45.0], "lookahead": [42.0, 43.0, 45.0, 46.0]}
# Scenario "b": a constant gap of 4 mph; fsm gains [1, 2, 3, 4]: score 2.5 / 4 = 0.625.
B = {"idm": [30.0] * 4, "fsm": [31.0, 32.0, 33.0, 34.0], "lookahead": [34.0] * 4}


def test_the_score_is_the_ratio_of_mean_paired_differences():
    _, values = paired_values(rows_of("a", A), ["idm", "fsm", "lookahead"])
    out = scenario_scores(values, reps=500, seed=3)
    assert out["reference"] == "lookahead" and out["reference_kind"] == "lookahead"
    fsm = out["scores"]["fsm"]
    assert fsm["score"] == pytest.approx(0.6)
    assert 0.5 - 1e-12 <= fsm["ci_low"] <= 0.6 <= fsm["ci_high"] <= 8 / 12 + 1e-12
    assert out["scores"]["idm"] == {"score": 0.0, "ci_low": 0.0, "ci_high": 0.0}
    assert out["scores"]["lookahead"] == {"score": 1.0, "ci_low": 1.0, "ci_high": 1.0}
    assert out["gap"] == pytest.approx(2.5) and out["resolved"]
    # the gap's t-interval: sd of [2, 2, 3, 3] is 1/sqrt(3), t(0.975, 3) = 3.182446
    half = 3.182446305284263 * (1 / math.sqrt(3)) / 2
    assert out["gap_ci"] == pytest.approx([2.5 - half, 2.5 + half])


def test_gains_proportional_to_the_gap_give_a_zero_width_interval():
    # fsm gains half of the reference's gap on every seed: every replicate's ratio is 0.5
    values = {"idm": np.zeros(4), "fsm": np.array([1.0, 2.0, 3.0, 4.0]), "lookahead": np.array([2.0, 4.0, 6.0, 8.0])}
    fsm = scenario_scores(values, reps=300)["scores"]["fsm"]
    assert fsm["score"] == pytest.approx(0.5)
    assert fsm["ci_low"] == pytest.approx(0.5) and fsm["ci_high"] == pytest.approx(0.5)


def test_an_unresolved_gap_gives_an_unbounded_interval():
    # reference gaps [+1, -1, +1, -0.5]: mean 0.125 > 0, but replicates with a gap <= 0 have no finite ratio
    values = {"idm": np.full(4, 40.0), "fsm": np.array([40.5, 40.5, 40.5, 40.5]),
              "lookahead": np.array([41.0, 39.0, 41.0, 39.5])}
    out = scenario_scores(values, reps=1000)
    assert out["gap"] == pytest.approx(0.125) and not out["resolved"]
    fsm = out["scores"]["fsm"]
    assert fsm["score"] == pytest.approx(0.5 / 0.125)
    assert fsm["ci_high"] == math.inf and math.isfinite(fsm["ci_low"])


def test_a_reference_slower_than_idm_gives_no_scores():
    values = {"idm": np.array([45.0, 46.0]), "fsm": np.array([44.0, 45.0]), "lookahead": np.array([44.5, 45.0])}
    out = scenario_scores(values)
    assert out["scores"] == {} and "not faster than idm" in out["reason"]


def test_without_lookahead_the_best_driver_present_is_the_reference():
    table = {"idm": A["idm"], "fsm": A["fsm"], "mobil": [40.5, 41.5, 42.5, 43.5]}
    _, values = paired_values(rows_of("a", table), list(table))
    out = scenario_scores(values, reps=200)
    assert out["reference"] == "fsm" and out["reference_kind"] == "best present"
    # mobil gains 0.5 on every seed, fsm (the reference) 1.5 on average: 1/3
    assert out["scores"]["mobil"]["score"] == pytest.approx(0.5 / 1.5)
    assert out["scores"]["fsm"]["score"] == 1.0
    assert scenario_scores({"idm": np.ones(3)})["reason"] == "only idm ran: no reference"
    assert "no idm episodes" in scenario_scores({"fsm": np.ones(3)})["reason"]


def test_pairing_keeps_the_seeds_every_driver_has_and_averages_a_group_over_its_models():
    rows = rows_of("a", {"idm": [40.0, 41.0, 42.0], "fsm": [41.0, 42.0, 44.0]}, seeds=(1, 2, 3))
    rows = [r for r in rows if not (r["agent"] == "fsm" and r["seed"] == 2)]             # fsm lost seed 2
    rows += [{"scenario": "a", "agent": "ppo", "member": m, "seed": s, "mean_speed_mph": v}
             for m, per_seed in (("r0", (43.0, 40.0, 44.0)), ("r1", (45.0, 40.0, 46.0))) for s, v in zip((1, 2, 3), per_seed, strict=True)]
    rows.append({"scenario": "a", "agent": "idm", "member": "idm", "seed": 4, "mean_speed_mph": None})
    seeds, values = paired_values(rows, ["idm", "fsm", "ppo"])
    assert seeds == [1, 3]
    assert values["ppo"].tolist() == [44.0, 45.0] and values["fsm"].tolist() == [41.0, 44.0]


def test_the_spread_is_the_best_drivers_paired_gain():
    values = {"idm": np.array(A["idm"]), "fsm": np.array(A["fsm"]), "mobil": np.array(A["idm"]) + 0.25}
    out = spread(values)
    assert out["best"] == "fsm" and out["mean"] == pytest.approx(1.5) and out["n"] == 4
    assert spread({"fsm": np.ones(2)}) is None


def test_the_suite_aggregate_is_the_iqm_of_the_per_episode_scores():
    rows = rows_of("a", A) + rows_of("b", B)
    out = suite_scores(rows, ["a", "b"], ["idm", "fsm", "lookahead"], reps=400, seed=1)
    assert out["reference_present"] and out["aggregate_scenarios"] == ["a", "b"] and out["left_out"] == []
    assert out["scenarios"]["b"]["scores"]["fsm"]["score"] == pytest.approx(0.625)
    # per-episode scores: a [1, 1, 2, 2] / 2.5 = [.4, .4, .8, .8]; b [1, 2, 3, 4] / 4 = [.25, .5, .75, 1]
    # sorted [.25, .4, .4, .5, .75, .8, .8, 1]; the middle half [.4, .5, .75, .8] has mean 0.6125
    fsm = out["aggregate"]["fsm"]
    assert fsm["iqm"] == pytest.approx(0.6125) and fsm["episodes"] == 8
    assert fsm["ci_low"] <= 0.6125 <= fsm["ci_high"] and 0.25 <= fsm["ci_low"] and fsm["ci_high"] <= 1.0
    assert out["aggregate"]["idm"]["iqm"] == 0.0 and out["aggregate"]["lookahead"]["iqm"] == pytest.approx(1.0)
    again = suite_scores(rows, ["a", "b"], ["idm", "fsm", "lookahead"], reps=400, seed=1)
    assert again["aggregate"] == out["aggregate"]            # seeded


def test_a_scenario_whose_gap_is_not_resolved_is_left_out_of_the_aggregate():
    c = {"idm": [40.0] * 4, "fsm": [40.5] * 4, "lookahead": [41.0, 39.0, 41.0, 39.5]}
    rows = rows_of("a", A) + rows_of("c", c)
    out = suite_scores(rows, ["a", "c"], ["idm", "fsm", "lookahead"], reps=300)
    assert out["aggregate_scenarios"] == ["a"] and out["left_out"] == ["c"]
    # only a's per-episode scores [.4, .4, .8, .8]: the middle half [.4, .8] has mean 0.6
    assert out["aggregate"]["fsm"]["iqm"] == pytest.approx(0.6)
    assert out["scenarios"]["c"]["scores"]["fsm"]["score"] == pytest.approx(4.0)   # reported, flagged


def test_a_gap_under_the_suites_least_is_reported_but_left_out_of_the_aggregate():
    # b's gap is 4 mph, a's 2.5: with a least gap of 3 only b counts
    rows = rows_of("a", A) + rows_of("b", B)
    out = suite_scores(rows, ["a", "b"], ["idm", "fsm", "lookahead"], min_gap=3.0, reps=200)
    assert out["aggregate_scenarios"] == ["b"] and out["left_out"] == ["a"]
    assert out["scenarios"]["a"]["resolved"] and not out["scenarios"]["a"]["counted"]
    assert "under the suite's least 3" in out["scenarios"]["a"]["reason"]
    assert out["scenarios"]["a"]["scores"]["fsm"]["score"] == pytest.approx(0.6)
    # b alone: per-episode [.25, .5, .75, 1]; the middle half [.5, .75] has mean 0.625
    assert out["aggregate"]["fsm"]["iqm"] == pytest.approx(0.625)


def test_aggregate_iqm_resamples_within_each_scenario():
    # one scenario with a single seed value repeated: every replicate is the same matrix
    per = {"s": {"idm": np.zeros(3), "fsm": np.ones(3), "ref": np.full(3, 2.0)}}
    out = aggregate_iqm(per, low="idm", reference={"s": "ref"}, groups=["fsm", "ref"], reps=50)
    assert out["fsm"] == {"iqm": 0.5, "ci_low": 0.5, "ci_high": 0.5, "scenarios": ["s"], "episodes": 3}


# --- the courtesy metric: the follower's braking, from a trace --------------------------------------

def straight_trace(t: np.ndarray, ego_s: np.ndarray, cars_s: np.ndarray, cars_d: np.ndarray) -> dict:
    """A trace on a straight road along x (x = s, y = -d): ego in lane 1 (d = 6)."""
    return {"t": t, "s": ego_s, "d": np.full_like(t, 6.0), "x": ego_s, "y": np.full_like(t, -6.0),
            "others": {"s": cars_s, "d": cars_d, "x": cars_s, "y": -cars_d, "yaw": np.zeros_like(cars_s)}}


def test_follower_braking_is_the_hardest_deceleration_of_the_car_right_behind():
    from training.evaluation.rollout import FollowerBraking

    dt = 0.02
    t = np.arange(100) * dt
    ego = 200.0 + 20.0 * t
    # car 0 follows the ego in its lane braking at 3 m/s²; car 1, two lanes over, brakes at 6 m/s²;
    # car 2, further behind the follower in the ego's lane, brakes at 5 m/s² (not the follower)
    follower = 180.0 + 20.0 * t - 1.5 * t**2
    other_lane = 190.0 + 20.0 * t - 3.0 * t**2
    behind = 100.0 + 20.0 * t - 2.5 * t**2
    cars_s = np.column_stack([follower, other_lane, behind])
    cars_d = np.column_stack([np.full_like(t, 6.0), np.full_like(t, 10.0), np.full_like(t, 6.0)])
    meter = FollowerBraking(dt, loop_length=10_000.0, reach=150.0)
    widths = np.full(3, 1.9)
    for chunk in (slice(0, 50), slice(50, 100)):         # two steps: the boundary ticks count too
        part = straight_trace(t[chunk], ego[chunk], cars_s[chunk], cars_d[chunk])
        meter.feed(part, 1.9, widths)
    assert meter.max_brake == pytest.approx(3.0, abs=1e-6)
    # beyond the reach nobody follows
    far = FollowerBraking(dt, loop_length=10_000.0, reach=10.0)
    far.feed(straight_trace(t, ego, cars_s, cars_d), 1.9, widths)
    assert far.max_brake == 0.0


def test_the_follower_is_the_nearest_car_behind_in_the_egos_path_round_the_loop():
    """The compiled follower search against its definition written as arrays: random cars on a
    short loop (so that "behind" wraps round it), some in the ego's path, some tied in station."""
    from training.evaluation.rollout import FollowerBraking

    rng = np.random.default_rng(7)
    loop, ticks, cars = 400.0, 60, 40
    ego_s = np.mod(390.0 + np.cumsum(rng.uniform(0.2, 0.6, ticks)), loop)
    ego_d = rng.choice([2.0, 6.0, 10.0], ticks)
    cars_s = rng.uniform(0.0, loop, (ticks, cars))
    cars_s[:, 5] = cars_s[:, 3]                        # a tie: the first of the two is the follower
    cars_d = rng.choice([2.0, 6.0, 10.0, 7.5], (ticks, cars))
    widths = rng.uniform(1.8, 2.6, cars)
    trace = {"s": ego_s, "d": ego_d, "others": {"s": cars_s, "d": cars_d}}
    found = FollowerBraking(0.02, loop, reach=60.0).followers(trace, 1.9, widths)

    behind = np.mod(cars_s - ego_s[:, None] + 0.5 * loop, loop) - 0.5 * loop
    in_path = np.abs(cars_d - ego_d[:, None]) < 0.5 * (widths + 1.9)
    candidate = in_path & (behind < 0.0) & (behind > -60.0)
    expected = np.where(candidate.any(axis=1), np.argmax(np.where(candidate, behind, -np.inf), axis=1), -1)
    np.testing.assert_array_equal(found, expected)
    k = np.flatnonzero(found >= 0)
    assert k.size > ticks // 2
    assert (cars_s[k, found[k]] > ego_s[k]).any()      # some followers are behind across the loop's seam


@pytest.mark.parametrize("seed", [1, 2])
def test_the_follower_braking_agrees_with_the_worlds_hard_brake_count(seed):
    """The world counts the ticks its follower's IDM braked harder than 4 m/s²; measured on the
    trace, the hardest braking is over 4 m/s² exactly when it counted some."""
    import agents
    from training.evaluation.rollout import run_episode

    result = run_episode(agents.make("random"), seed, {"traffic": "heavy", "time_limit": 40.0})
    if result.follower_hard_brakes > 0:
        assert result.max_follower_brake > 4.0 - 1e-6
    else:
        assert result.max_follower_brake <= 4.0 + 1e-6
    assert 0.0 < result.max_follower_brake < 8.0 + 1e-6     # IDM's braking is capped at 8 m/s²
