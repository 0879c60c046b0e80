"""The simulator's own lane frame (envs/sim/udacity_frame.py) and the reference line fitted to read right in it.

The frame is checked against a plain loop-by-loop port of the project starter's ``getFrenet``
(nearest waypoint, the next one when it lies behind the car, projection on that segment); the
fitted road by measuring, in that frame, where its lane centres are over the whole loop.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from envs.sim.road import Road, load_road, read_udacity_map
from envs.sim.udacity_frame import BAND_TICKS, SimulatorFrame, band_runs, lane_verdict
from training.bridges.udacity_sim import write_loop_map
from training.evaluation.judge import judge

BENDS = str(Path(__file__).resolve().parents[1] / "configs" / "maps" / "bends.txt")


def starter_frenet(x: float, y: float, theta: float, wx: np.ndarray, wy: np.ndarray) -> tuple[float, float]:
    """One point, as the starter code computes it (the sign: right of the segment is positive)."""
    best, closest = math.inf, 0
    for i in range(len(wx)):
        dist = math.hypot(x - wx[i], y - wy[i])
        if dist < best:
            best, closest = dist, i
    heading = math.atan2(wy[closest] - y, wx[closest] - x)
    angle = abs(theta - heading)
    angle = min(2 * math.pi - angle, angle)
    nxt = (closest + 1) % len(wx) if angle > math.pi / 2 else closest
    prev = nxt - 1 if nxt else len(wx) - 1
    nx, ny = wx[nxt] - wx[prev], wy[nxt] - wy[prev]
    px, py = x - wx[prev], y - wy[prev]
    proj = (px * nx + py * ny) / (nx * nx + ny * ny)
    d = math.hypot(px - proj * nx, py - proj * ny)
    if px * ny - py * nx < 0:
        d = -d
    s = sum(math.hypot(wx[i + 1] - wx[i], wy[i + 1] - wy[i]) for i in range(prev))
    return s + math.hypot(proj * nx, proj * ny), d


@pytest.fixture(scope="module")
def bends() -> Road:
    return load_road(BENDS)


def lane_centre_errors(road: Road, frame: SimulatorFrame, step: float = 0.25) -> list[np.ndarray]:
    """The frame's d less the nominal centre, along every lane centre of ``road``."""
    s = np.arange(0.0, road.length, step)
    errors = []
    for lane in range(road.lanes):
        centre = float(road.lane_center(lane))
        x, y, heading, _ = road.frame(s, np.full(s.size, centre))
        errors.append(frame.frenet(x, y, heading)[1] - centre)
    return errors


def test_the_frame_is_the_starter_codes_getfrenet(bends):
    xy, _, _ = read_udacity_map(BENDS)
    frame = bends.sim_frame
    rng = np.random.default_rng(0)
    s = rng.uniform(0.0, bends.length, 300)
    d = rng.uniform(-1.0, 13.0, 300)
    x, y, heading, _ = bends.frame(s, d)
    heading = heading + rng.normal(0.0, 0.1, 300)  # a car is not exactly along the road
    got_s, got_d = frame.frenet(x, y, heading)
    for k in range(300):
        want_s, want_d = starter_frenet(x[k], y[k], heading[k], xy[:, 0], xy[:, 1])
        assert got_d[k] == pytest.approx(want_d, abs=1e-9)
        assert got_s[k] == pytest.approx(want_s % frame.length, abs=1e-6)


@pytest.mark.parametrize("which", ["bends", "fine"])
def test_every_lane_centre_reads_within_0_8_m_in_the_simulators_frame(which, bends, tmp_path):
    road = bends if which == "bends" else load_road(write_loop_map(tmp_path / "fine.csv"))
    errors = lane_centre_errors(road, road.sim_frame)
    worst = max(float(np.abs(e).max()) for e in errors)
    assert worst < 0.8, worst
    for lane, e in enumerate(errors):  # so no lane's centre ever meets the simulator's lane rules
        verdict = lane_verdict(e + road.lane_center(lane))
        assert verdict.outside_ticks == 0 and verdict.longest_band == 0.0
    if which == "bends":  # what the fit is for: the line through the waypoints reads over 1 m off
        through = Road(road.sim_frame.x[:, None] * [1, 0] + road.sim_frame.y[:, None] * [0, 1])
        assert max(float(np.abs(e).max()) for e in lane_centre_errors(through, road.sim_frame)) > 1.0


def test_the_band_rule_counts_runs_in_one_band():
    d = np.concatenate([np.full(10, 6.0), np.full(BAND_TICKS + 1, 4.0), np.full(3, 6.0),
                        np.full(BAND_TICKS, 7.5), np.full(5, 8.5), [11.5, 0.5, 2.0]])
    assert list(band_runs(d)) == [BAND_TICKS + 1, BAND_TICKS + 5]
    verdict = lane_verdict(d)
    assert verdict.outside_ticks == 2 and verdict.straddles == 2
    assert verdict.longest_band == pytest.approx((BAND_TICKS + 5) * 0.02)
    assert lane_verdict(np.full(BAND_TICKS, 4.0)).straddles == 0
    assert lane_verdict(np.full(BAND_TICKS, 4.0), carried=1).straddles == 1


def coarse_circle_map(path: Path, radius: float = 300.0, n: int = 30) -> str:
    """A Udacity-format loop of ``n`` waypoints on a circle: 63 m segments, whose smooth curve
    bulges 1.6 m out of them (the real map's longest segments bulge 1.4 m)."""
    a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    xy = np.column_stack([radius * np.cos(a), radius * np.sin(a)]) + 1000.0
    heading = a + math.pi / 2
    s = np.arange(n) * 2 * radius * math.sin(math.pi / n)
    rows = np.column_stack([xy, s, np.sin(heading), -np.cos(heading)])
    path.write_text("\n".join(" ".join(f"{v:.6f}" for v in row) for row in rows) + "\n")
    return str(path)


def test_the_judge_reads_the_simulators_frame(tmp_path):
    """A drive along lane 2's centre: clean in the simulator's frame on the fitted road; on the
    line through the waypoints, which the simulator reads up to 1.6 m farther out, not."""
    fitted = load_road(coarse_circle_map(tmp_path / "circle.txt"))
    frame = fitted.sim_frame
    through = Road(np.column_stack([frame.x, frame.y]))
    for road, clean in ((fitted, True), (through, False)):
        s = np.arange(0.0, 400.0, 0.4)
        x, y, _, _ = road.frame(s, np.full(s.size, 10.0))
        trace = {"x": x, "y": y, "d": np.full(s.size, 10.0)}
        verdict = judge(trace, (4.8, 1.9), sim_frame=frame)
        assert verdict.off_road == 0  # in our own frame the car is on its lane's centre
        assert (verdict.sim_outside == 0) == clean, verdict.sim_d_range
        assert (verdict.incidents == 0) == clean


def test_the_envs_own_lap_on_a_udacity_map_obeys_the_simulators_lane_rules():
    """What the benchmark measures is what the simulator judges: fsm's lap on bends.txt, judged in
    the simulator's frame (limits_from_config brings it on a Udacity-format map)."""
    import gymnasium as gym

    import agents
    import envs  # noqa: F401
    from envs.config import env_config
    from training.evaluation.judge import StreamJudge, limits_from_config

    config = env_config({"map": BENDS, "traffic": "medium", "record_trace": True})
    limits = limits_from_config(config)
    assert limits["sim_frame"] is not None
    env = gym.make("HighwayLoop-v0", config=config)
    agent = agents.make("fsm")
    stream = StreamJudge(env.unwrapped.road.length, **limits)
    obs, info = env.reset(seed=404)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(agent.act(obs, info))
        stream.feed(info)
        done = terminated or truncated
    verdict = stream.verdict()
    assert info["lap_complete"] and verdict.ticks > 10_000
    assert verdict.sim_outside == 0 and verdict.sim_straddles == 0 and verdict.incidents == 0
    low, high = verdict.sim_d_range
    assert 0.8 < low and high < 11.2
    env.close()
