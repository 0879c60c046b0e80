"""The judge: incidents from a trace, as the simulator would count them."""

import numpy as np
import pytest

from training.evaluation.judge import judge

DT = 0.02


def straight(speed_profile, d=6.0):
    x = np.concatenate([[0.0], np.cumsum(np.asarray(speed_profile) * DT)])
    return {"x": x, "y": np.zeros_like(x), "yaw": np.zeros_like(x), "d": np.full_like(x, d)}


def test_a_smooth_cruise_has_no_incident():
    v = judge(straight(np.full(1000, 20.0)), (4.8, 1.9))
    assert v.incidents == 0 and v.max_speed == pytest.approx(20.0) and v.max_jerk < 1e-6


def test_speeding_is_counted_per_tick():
    profile = np.full(500, 20.0)
    profile[100:110] = 23.0
    v = judge(straight(profile), (4.8, 1.9))
    assert v.speed_violations == 10


def test_hard_braking_breaks_the_per_tick_and_the_smoothed_limits():
    # 12 m/s² for 1 s, with a jerk-limited ramp: total acceleration over 10 per tick and smoothed
    accel = np.concatenate([np.zeros(100), -np.minimum(np.arange(1, 101) * 0.8, 12.0), np.zeros(100)])
    speed = 22.0 + np.cumsum(accel) * DT
    v = judge(straight(speed), (4.8, 1.9))
    assert v.accel_violations > 0 and v.smoothed_accel_violations > 0
    # from 0 to 12 m/s² within 1.2 s: the 1 s averages change by more than 10 m/s² in a second
    assert v.smoothed_jerk_violations > 0
    assert v.max_accel == pytest.approx(12.0, rel=0.02)


def test_a_sudden_jolt_breaks_the_jerk_limit():
    speed = np.concatenate([np.full(200, 10.0), np.full(200, 10.5)])  # a 0.5 m/s step in one tick
    v = judge(straight(speed), (4.8, 1.9))
    assert v.jerk_violations >= 1 and v.max_jerk > 50.0


def test_off_road_and_straddle():
    trace = straight(np.full(400, 10.0))
    trace["d"][50:60] = 0.5
    trace["d"][100:260] = 8.0  # 3.2 s on the line between lanes 1 and 2
    v = judge(trace, (4.8, 1.9))
    assert v.off_road == 10
    assert v.longest_straddle == pytest.approx(3.2, abs=0.03) and v.incidents == 10 + 1


def test_collisions_are_overlaps_of_oriented_rectangles():
    trace = straight(np.full(100, 10.0))
    n = len(trace["x"])
    others = {"x": np.stack([trace["x"] + 4.0, trace["x"] + 30.0], axis=1),
              "y": np.stack([np.full(n, 1.0), np.zeros(n)], axis=1),
              "yaw": np.zeros((n, 2))}
    trace["others"] = others
    v = judge(trace, (4.8, 1.9), others_size=(np.array([4.8, 4.8]), np.array([1.9, 1.9])))
    assert v.collisions == n  # the first car overlaps at every tick, the second never
