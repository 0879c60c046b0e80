"""Whose fault a collision was, and the benchmark's two shares (TTC, comfort), on built traces.

The traces are a straight stretch of the loop along +x: s = x (wrapped at LOOP), d to the right
of travel (y = −d), 0.02 s ticks, cars of the ego's size. Each case is one of the judge's rule:
the ego's lane change into a car (or still across a follower's path), its rear-ending a leader,
its braking past BRAKE_LIMIT before it is rear-ended (at fault), and a gentle braking or another's
cut-in (not at fault).
"""

import math

import agents
import numpy as np
import pytest

from training.evaluation.judge import (BRAKE_LIMIT, StreamJudge, classify_collision, collision_faults,
                                       comfort_share, judge)
from training.evaluation.rollout import TTC_BOUND, run_episode, ttc_ok_share

DT = 0.02
LOOP = 1000.0
SIZE = (4.8, 1.9)


def car(s, d):
    """A car's map pose from its unwrapped station and offset per tick (yaw along its motion)."""
    s, d = np.asarray(s, float), np.asarray(d, float)
    x, y = s, -d
    yaw = np.arctan2(np.gradient(y), np.gradient(x))
    return {"x": x, "y": y, "yaw": yaw, "s": np.mod(s, LOOP), "d": d}


def scene(ego_s, ego_d, *others):
    """A trace of the ego at ``(ego_s, ego_d)`` and the others, each ``(s, d)`` per tick (scalars broadcast)."""
    n = len(ego_s)
    ego = car(ego_s, np.broadcast_to(ego_d, (n,)))
    cars = [car(np.broadcast_to(s, (n,)), np.broadcast_to(d, (n,))) for s, d in others]
    ego["t"] = np.arange(n) * DT
    ego["speed"] = np.hypot(np.gradient(ego["x"]), np.gradient(ego["y"])) / DT
    ego["others"] = {k: np.stack([c[k] for c in cars], axis=1) for k in ("x", "y", "yaw", "s", "d")}
    return ego


def ticks(seconds):
    return np.arange(int(round(seconds / DT)) + 1) * DT


def only(trace):
    """The one collision of ``trace``, classed."""
    found = collision_faults(trace, SIZE, LOOP)
    assert len(found) == 1, found
    return found[0]


def test_the_ego_rear_ending_a_slower_leader_in_its_lane_is_at_fault():
    t = ticks(1.2)
    c = only(scene(100 + 20 * t, 6.0, (110 + 10 * t, 6.0)))   # 10 m ahead, closing at 10 m/s
    assert c.kind == "rear-end" and c.at_fault
    assert c.tick == pytest.approx((10 - 4.8) / 10 / DT, abs=1.5)


def test_a_rear_end_across_the_loop_s_wrap_still_finds_the_leader_ahead():
    t = ticks(1.2)
    c = only(scene(LOOP - 8 + 20 * t, 6.0, (LOOP + 2 + 10 * t, 6.0)))   # the leader's s wrapped to 2 m
    assert c.kind == "rear-end" and c.at_fault


def test_the_ego_changing_lanes_into_a_car_alongside_is_at_fault():
    t = ticks(1.6)
    c = only(scene(100 + 20 * t, 6.0 + 2.0 * t, (101 + 20 * t, 10.0)))  # 2 m/s to the right into lane 2
    assert c.kind == "lateral" and c.at_fault and c.ego_share == pytest.approx(1.0)


def test_a_car_cutting_into_the_ego_from_the_side_is_not_the_ego_s_fault():
    t = ticks(1.6)
    c = only(scene(100 + 20 * t, 6.0, (102 + 20 * t, 10.0 - 2.0 * t)))  # the car moves left into the ego
    assert c.kind == "lateral" and not c.at_fault and c.ego_share == pytest.approx(0.0)


def test_the_ego_still_moving_across_into_a_follower_s_path_is_at_fault():
    # already in the path a second before the contact, but still crossing at 1 m/s in front of a
    # follower 10 m/s faster: the merge had not settled (a lane change from rest, say)
    t = ticks(1.5)
    c = only(scene(100 + 5 * t, 8.5 + 1.0 * t, (85 + 15 * t, 10.0)))
    assert c.kind == "lateral" and c.at_fault and c.tick * DT > 1.0


def test_the_ego_braking_hard_and_rear_ended_is_at_fault():
    t = ticks(1.5)
    c = only(scene(100 + 20 * t - 3.0 * t**2, 6.0, (92 + 20 * t, 6.0)))   # 6 m/s², the follower 8 m behind
    assert c.kind == "rear-ended" and c.at_fault
    assert c.ego_brake == pytest.approx(6.0, rel=0.05) and c.ego_brake > BRAKE_LIMIT


def test_the_ego_braking_gently_in_its_lane_and_rear_ended_is_not_at_fault():
    t = ticks(1.5)
    c = only(scene(100 + 20 * t - 0.75 * t**2, 6.0, (92 + 24 * t, 6.0)))  # 1.5 m/s², a faster follower
    assert c.kind == "rear-ended" and not c.at_fault
    assert c.ego_brake == pytest.approx(1.5, rel=0.05)


def test_a_cut_in_more_than_a_second_before_the_contact_leaves_the_rear_end_to_the_ego():
    # the car is in the ego's path 1.5 s before the ego reaches it: time enough to brake
    t = ticks(3.0)
    d = np.maximum(10.0 - 4.0 * t, 6.0)                 # in lane 1 after 1 s
    c = only(scene(100 + 20 * t, 6.0, (125 + 12 * t, d)))
    assert c.tick * DT > 2.0 and c.kind == "rear-end" and c.at_fault


def test_the_judge_counts_the_at_fault_ticks_of_a_whole_trace_only_with_a_loop_length():
    t = ticks(1.6)
    trace = scene(100 + 20 * t, 6.0, (102 + 20 * t, 10.0 - 2.0 * t), (109 + 10 * t, 6.0))  # a cut-in, a rear-end
    faults = collision_faults(trace, SIZE, LOOP)
    assert [c.kind for c in faults] == ["rear-end", "lateral"] and [c.at_fault for c in faults] == [True, False]
    v = judge(trace, SIZE, loop_length=LOOP)
    assert v.at_fault_collisions == 1 and v.collisions >= 2
    assert judge(trace, SIZE).at_fault_collisions is None


def test_a_stream_classes_a_collision_early_in_a_step_from_the_step_before():
    t = ticks(1.6)
    trace = scene(100 + 20 * t, 6.0, (102 + 20 * t, 10.0 - 2.0 * t))
    whole = only(trace)
    stream = StreamJudge(LOOP, dt=DT)
    for part in (slice(0, whole.tick - 3), slice(whole.tick - 3, len(t))):  # the contact 3 ticks into step 2
        chunk = {k: v[part] for k, v in trace.items() if k != "others"}
        chunk["others"] = {k: v[part] for k, v in trace["others"].items()}
        stream.feed({"trace": chunk, "vehicle_size": SIZE, "others_size": None, "others_static": None})
    assert stream.faults == [whole]
    assert stream.verdict().at_fault_collisions == 0


def test_the_classification_reads_only_the_window_before_the_contact():
    t = ticks(1.5)
    trace = scene(100 + 20 * t - 3.0 * t**2, 6.0, (92 + 20 * t, 6.0))
    k = only(trace).tick
    assert classify_collision(trace, k, 0, LOOP).at_fault


def test_comfort_at_constant_speed_is_full():
    t = ticks(4.0)
    assert comfort_share(scene(20 * t, 6.0, (500.0, 6.0))) == 1.0


def test_comfort_is_about_half_with_a_6_m_s2_braking_for_half_the_ticks():
    t = ticks(4.0)
    brake = np.maximum(t - 2.0, 0.0)
    s = 20 * t - 3.0 * brake**2                         # 2 s at 20 m/s, then 2 s at −6 m/s²
    assert comfort_share(scene(s, 6.0, (500.0, 6.0))) == pytest.approx(0.5, abs=0.05)


def test_comfort_splits_the_acceleration_by_heading_into_lateral():
    t = ticks(4.0)
    for accel, expected in ((3.0, 1.0), (6.0, 0.0)):    # v²/R on a circle: under and over 4.89 m/s²
        radius = 20.0**2 / accel
        angle = 20.0 * t / radius
        trace = {"x": radius * np.sin(angle), "y": radius * (1 - np.cos(angle)), "yaw": angle}
        assert comfort_share(trace) == pytest.approx(expected)


def test_a_jolt_is_uncomfortable_only_around_it():
    # a speed step in one tick, smoothed over 0.2 s (11 ticks): an acceleration of step / 0.22 s
    # over those ticks, and a jerk spike where it begins and where it ends
    def bad_ticks(step):
        speed = np.concatenate([np.full(200, 10.0), np.full(200, 10.0 + step)])
        x = np.concatenate([[0.0], np.cumsum(speed * DT)])
        share = comfort_share({"x": x, "y": np.zeros_like(x), "yaw": np.zeros_like(x)})
        return round((1 - share) * (len(x) - 13))      # 13 ticks too near the ends to measure

    assert bad_ticks(0.5) == 2                          # 2.3 m/s² is within the bound: the two spikes only
    assert bad_ticks(1.0) == 12                         # 4.5 m/s² over the bound too


def test_comfort_of_a_trace_too_short_to_smooth_is_unknown():
    assert comfort_share({"x": np.arange(10.0), "y": np.zeros(10), "yaw": np.zeros(10)}) is None


def test_ttc_share_counts_the_steps_at_least_the_bound_and_the_steps_without_a_conflict():
    assert ttc_ok_share([2.0, None, 0.5, math.nan]) == 0.75
    assert ttc_ok_share([TTC_BOUND, 10.0]) == 1.0 and ttc_ok_share([0.94]) == 0.0
    assert ttc_ok_share([]) is None


def test_every_collision_of_a_real_episode_without_the_filter_is_classed():
    # random, heavy traffic, no filter: a lane change into a car 2.7 s after the start (the ego's fault)
    result = run_episode(agents.make("random"), 4, {"safety_filter": False, "traffic": "heavy"})
    assert result.collisions >= 1 and 0 <= result.at_fault_collisions <= result.collisions
    assert result.at_fault_collisions == 1
    assert 0.0 <= result.ttc_ok_share <= 1.0 and 0.0 <= result.comfort_share <= 1.0
    row = result.as_dict()
    assert list(row)[list(row).index("collisions") + 1] == "at_fault_collisions"
