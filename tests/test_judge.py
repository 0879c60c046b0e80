"""The judge: incidents from a trace, as the simulator would count them."""

import numpy as np
import pytest

from training.evaluation.judge import StreamJudge, count_collisions, judge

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


def with_others(trace, *offsets):
    """``trace`` with one other per ``(dx, dy)`` offset from the ego at every tick (arrays of
    the ticks' length allowed), each of the ego's size."""
    n = len(trace["x"])
    dx = [np.broadcast_to(np.asarray(o[0], float), (n,)) for o in offsets]
    dy = [np.broadcast_to(np.asarray(o[1], float), (n,)) for o in offsets]
    trace["others"] = {"x": np.stack([trace["x"] + a for a in dx], axis=1),
                       "y": np.stack([trace["y"] + b for b in dy], axis=1), "yaw": np.zeros((n, len(offsets)))}
    return trace


SIZE = (4.8, 1.9)
OTHERS_SIZE = (np.array([4.8, 4.8]), np.array([1.9, 1.9]))


def test_an_overlap_with_a_static_block_is_a_closure_incursion_not_a_collision():
    # other 0 a car 30 m ahead (never touched), other 1 a closure's block overlapping the ego throughout
    trace = with_others(straight(np.full(100, 10.0)), (30.0, 0.0), (3.0, 0.5))
    static = np.array([False, True])
    v = judge(trace, SIZE, others_size=OTHERS_SIZE, others_static=static)
    assert v.collisions == 0 and v.closures == 1 and v.incidents == 1     # one entry, however many ticks
    assert count_collisions(trace, SIZE, OTHERS_SIZE, static) == 0
    # without the mark, the block is a car like any other (as before closures existed)
    unmarked = judge(trace, SIZE, others_size=OTHERS_SIZE)
    assert unmarked.collisions == len(trace["x"]) and unmarked.closures == 0


def test_each_entry_into_a_closure_counts_and_a_stream_counts_across_steps_once():
    trace = straight(np.full(199, 10.0))
    n = len(trace["x"])
    inside = np.zeros(n, dtype=bool)
    inside[20:40] = inside[90:130] = True                      # two entries, the second across ticks 100
    trace = with_others(trace, (np.where(inside, 2.0, 50.0), 0.0), (np.full(n, 3.0), 8.0))
    static = np.array([True, False])                           # the second other, a lane over, a car
    assert judge(trace, SIZE, others_size=OTHERS_SIZE, others_static=static).closures == 2

    stream = StreamJudge()
    for part in (slice(0, 100), slice(100, n)):                # two steps, the second entry spans both
        chunk = {k: np.asarray(trace[k])[part] for k in ("x", "y", "yaw", "d")}
        chunk.update({k: np.zeros(len(chunk["x"])) for k in ("t", "s", "speed")})
        chunk["others"] = {k: v[part] for k, v in trace["others"].items()}
        stream.feed({"trace": chunk, "vehicle_size": SIZE, "others_size": OTHERS_SIZE, "others_static": static})
    v = stream.verdict()
    assert v.closures == 2 and v.collisions == 0 and v.incidents >= 2
