"""The hard limits, proven on what was executed.

Every check here measures ``info["trace"]`` with code written in this file: finite differences
of the executed map points for speed, acceleration and jerk, the simulator's smoothed forms,
corner-projection overlap of the car rectangles, and d for the road and lane lines. Nothing is
taken from the executor's own numbers.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import agents
import envs  # noqa: F401

DT = 0.02
V_MAX = 50 * 0.44704


def corners(x, y, yaw, length, width):
    """(..., 4, 2) corners of rectangles."""
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[0.5, 0.5], [0.5, -0.5], [-0.5, -0.5], [-0.5, 0.5]])
    lx = local[:, 0] * np.asarray(length)[..., None]
    ly = local[:, 1] * np.asarray(width)[..., None]
    px = np.asarray(x)[..., None] + lx * c[..., None] - ly * s[..., None]
    py = np.asarray(y)[..., None] + lx * s[..., None] + ly * c[..., None]
    return np.stack([px, py], axis=-1)


def rectangles_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Separating axes by projecting every corner: a (4, 2), b (M, 4, 2) -> bool (M,)."""
    def axes(poly):
        edges = np.roll(poly, -1, axis=-2) - poly
        return np.stack([-edges[..., 1], edges[..., 0]], axis=-1)[..., :2, :]
    a = np.broadcast_to(a, b.shape)
    overlap = np.ones(b.shape[0], dtype=bool)
    for ax in np.concatenate([axes(a), axes(b)], axis=-2).transpose(1, 0, 2):
        pa = np.einsum("mkd,md->mk", a, ax)
        pb = np.einsum("mkd,md->mk", b, ax)
        overlap &= (pa.max(1) > pb.min(1)) & (pb.max(1) > pa.min(1))
    return overlap


def measure(traces, size, others_size):
    x = np.concatenate([t["x"] for t in traces])
    y = np.concatenate([t["y"] for t in traces])
    d = np.concatenate([t["d"] for t in traces])
    p = np.column_stack([x, y])
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / DT
    accel = np.linalg.norm(np.diff(p, n=2, axis=0), axis=1) / DT**2
    jerk = np.linalg.norm(np.diff(p, n=3, axis=0), axis=1) / DT**3
    # simulator-style smoothing: speed over 0.2 s windows, a = dv/dt (+ v·yaw rate), then 1 s averages
    k = 10
    v_win = np.convolve(speed, np.ones(k) / k, mode="valid")
    heading = np.unwrap(np.arctan2(np.diff(y), np.diff(x)))
    yaw_rate = np.convolve(np.diff(heading) / DT, np.ones(k) / k, mode="valid")
    m = min(len(v_win) - k, len(yaw_rate))
    a_smooth = np.hypot((v_win[k:k + m] - v_win[:m]) / (k * DT), v_win[:m] * yaw_rate[:m])
    a_sec = np.convolve(a_smooth, np.ones(50) / 50, mode="valid")
    j_smooth = np.abs(a_sec[50:] - a_sec[:-50]) / 1.0
    hits = 0
    for t in traces:
        o = t["others"]
        for i in range(len(t["x"])):
            near = np.hypot(o["x"][i] - t["x"][i], o["y"][i] - t["y"][i]) < 12.0
            if near.any():
                ego = corners(t["x"][i], t["y"][i], t["yaw"][i], size[0], size[1])
                car = corners(o["x"][i][near], o["y"][i][near], o["yaw"][i][near],
                              others_size[0][near], others_size[1][near])
                hits += int(rectangles_overlap(ego, car).any())
    on_line = np.any(np.abs(d[:, None] - np.array([4.0, 8.0])) < 0.5 * size[1], axis=1)
    longest = run = 0
    for flag in on_line:
        run = run + 1 if flag else 0
        longest = max(longest, run)
    return dict(speed=speed.max(), accel=accel.max(), jerk=jerk.max(),
                smoothed_accel=a_smooth.max() if a_smooth.size else 0.0,
                smoothed_jerk=j_smooth.max() if j_smooth.size else 0.0,
                collisions=hits, off_road=int(np.sum((d <= 0.8) | (d >= 11.2))), straddle=longest * DT)


def drive_random(seed: int, steps: int, **config):
    env = gym.make("HighwayLoop-v0", config={"record_trace": True, "time_limit": float(steps), **config})
    obs, info = env.reset(seed=seed)
    agent = agents.make("random")
    agent.reset(seed)
    traces, overrides = [], 0
    done = False
    while not done:
        obs, reward, term, trunc, info = env.step(agent.act(obs, info))
        assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
        assert np.isfinite(reward)
        traces.append(info["trace"])
        overrides += info["overridden"]
        done = term or trunc
    return traces, info, overrides


def assert_within_limits(m):
    assert m["speed"] <= V_MAX + 1e-9, m
    assert m["accel"] <= 10.0 + 1e-9, m
    assert m["jerk"] <= 50.0 + 1e-9, m
    assert m["smoothed_accel"] < 10.0, m
    assert m["smoothed_jerk"] < 10.0, m
    assert m["off_road"] == 0 and m["straddle"] <= 3.0, m


def test_random_behaviours_in_heavy_traffic_break_no_limit():
    """30 episodes of the random agent at heavy density: zero violations, collisions, off-road."""
    worst = {}
    for seed in range(30):
        traces, info, _ = drive_random(seed, 40, traffic="heavy")
        m = measure(traces, info["vehicle_size"], info["others_size"])
        assert_within_limits(m)
        assert m["collisions"] == 0, (seed, m)
        assert not info["collision"]
        for key, value in m.items():
            worst[key] = max(worst.get(key, 0), value)
    assert worst["speed"] > 0.9 * V_MAX  # they really drove


@pytest.mark.parametrize("latency", [0, 10, 25])
def test_stitching_with_latency_keeps_acceleration_continuous(latency):
    traces, info, _ = drive_random(3, 25, traffic="medium", latency_ticks=latency)
    x = np.concatenate([t["x"] for t in traces])
    y = np.concatenate([t["y"] for t in traces])
    p = np.column_stack([x, y])
    accel = np.diff(p, n=2, axis=0) / DT**2
    # the acceleration vector never jumps between ticks by more than the jerk limit allows
    step = np.linalg.norm(np.diff(accel, axis=0), axis=1)
    assert step.max() <= 50.0 * DT + 1e-9
    assert_within_limits(measure(traces, info["vehicle_size"], info["others_size"]))


def test_without_the_filter_behaviours_stay_physically_legal():
    traces, info, _ = drive_random(5, 40, traffic="heavy", safety_filter=False)
    assert_within_limits(measure(traces, info["vehicle_size"], info["others_size"]))


def test_the_measurements_here_do_catch_violations():
    """The checks above are not vacuous: overlaps, jolts and straddles are detected."""
    a = corners(0.0, 0.0, 0.0, 4.8, 1.9)
    b = corners(np.array([4.7, 4.9, 0.0, 0.0]), np.array([0.0, 0.0, 1.8, 2.0]),
                np.array([0.0, 0.0, 0.0, 0.0]), np.full(4, 4.8), np.full(4, 1.9))
    assert rectangles_overlap(a, b).tolist() == [True, False, True, False]
    rotated = corners(np.array([3.9]), np.array([1.5]), np.array([np.pi / 4]), np.array([4.8]), np.array([1.9]))
    assert rectangles_overlap(a, rotated).tolist() == [True]
    t = np.arange(400) * DT
    x = 20.0 * t
    x[200:] += 0.001  # a 1 mm step: a jerk of 125 m/s³
    trace = {"x": x, "y": np.zeros_like(x), "d": np.where(t < 4.0, 6.0, 4.0), "yaw": np.zeros_like(x),
             "others": {"x": np.full((400, 1), 1e4), "y": np.zeros((400, 1)), "yaw": np.zeros((400, 1))}}
    m = measure([trace], (4.8, 1.9), (np.array([4.8]), np.array([1.9])))
    assert m["jerk"] > 50.0 and m["straddle"] == pytest.approx(4.0, abs=0.03) and m["collisions"] == 0


@pytest.mark.parametrize("seed, traffic", [(1, "medium"), (5, "medium"), (35, "light")])
def test_full_laps_of_random_behaviours_stay_legal(seed, traffic):
    """Full laps of random behaviours: seeds 1 and 5 once aborted changes back and forth across a
    line; seed 35 once began a change with a faster car closing in alongside, which hit it."""
    traces, info, _ = drive_random(seed, 600, traffic=traffic, laps=1)
    m = measure(traces, info["vehicle_size"], info["others_size"])
    assert info["lap_complete"]
    assert_within_limits(m)
    assert m["collisions"] == 0
