"""No collision the safety filter can prevent.

* The filter vets every box yawed to its direction of motion: a slow ego moving sideways reaches
  into the next lane with its front corner while its centre is still far from the line, and a
  candidate that would put that corner beside a passing car is refused.
* A traffic car's lane change is paced by its speed: its lateral rate stays under
  ``v · tan(mobil.max_yaw_deg)``, also when it brakes in mid-change (measured on the executed
  positions of every car in heavy traffic, and on a car made to brake).
* The collisions that used to get through become regressions on their seeds: the random driver
  in heavy traffic (seed 5205 and the five of the 2,000-lap soak, all within 4 s of the start,
  a lane change admitted in front of a fast follower at low speed), and MOBIL in heavy traffic
  (seed 75, a braking traffic car's box sweeping into the ego). Each is judged from its trace by
  the evaluation judge (oriented boxes, every tick), not from the env's own flag.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import agents
import envs  # noqa: F401  (registers HighwayLoop-v0)
from envs.config import ConfigError
from envs.planning.jmt import CandidateSet
from envs.planning.safety import EgoSize, PredictedCars, SafetyRules, vet_candidates
from envs.sim.primitives import footprint_extents
from training.evaluation.rollout import run_episode

EGO = EgoSize(4.8, 1.9)
RULES = SafetyRules(margin_s=1.0, margin_d=0.3, tiv_min=0.5, ttc_min=1.0, min_gap=2.0, own_lane_margin=0.3)
MAX_YAW_DEG = 10.0  # configs/traffic.yaml mobil.max_yaw_deg


# --- the yawed footprints in the vetting ---------------------------------------------------------

def _held(p0: float, rate: float) -> np.ndarray:
    """Coefficients of p(t) = p0 + rate t (a quintic row)."""
    return np.array([[p0, rate, 0.0, 0.0, 0.0, 0.0]])


def _one_candidate(d: float, d_rate: float, speed: float = 4.0) -> CandidateSet:
    return CandidateSet(_held(100.0, speed), _held(d, d_rate), np.array([5.0]), np.array([5.0]))


def _car(s: float, d: float, speed: float, d_rate: float = 0.0, d_goal: float | None = None) -> PredictedCars:
    one = lambda x: np.array([float(x)])  # noqa: E731
    return PredictedCars(one(s), one(d), one(speed), one(d_rate), one(d if d_goal is None else d_goal),
                         one(4.8), one(1.9))


def _safe(candidate: CandidateSet, car: PredictedCars) -> bool:
    safe, _ = vet_candidates(candidate, np.array([0.0]), car, np.zeros(1, dtype=bool), EGO, RULES, 6946.0)
    return bool(safe[0])


def test_footprint_extents_grow_across_the_road_with_the_yaw():
    along, across = footprint_extents(4.8, 1.9, 4.0, 0.0)
    assert (along, across) == (2.4, 0.95)
    yaw = math.atan2(1.9, 4.0)
    along, across = footprint_extents(4.8, 1.9, 4.0, -1.9)
    assert across == pytest.approx(0.5 * (4.8 * math.sin(yaw) + 1.9 * math.cos(yaw)))
    assert along == pytest.approx(0.5 * (4.8 * math.cos(yaw) + 1.9 * math.sin(yaw)))
    assert footprint_extents(4.8, 1.9, 0.0, 0.0) == (2.4, 0.95)  # at rest: the box as it stands


def test_a_slow_sideways_ego_is_kept_off_a_passing_car_by_its_corner():
    # seed 5205's scene: the ego at d = 4.75 and 4 m/s drifting left at 1.9 m/s, a car in lane 0
    # (d = 2) alongside. Centre to centre 2.75 m: the road-aligned boxes are 0.85 m apart, over
    # the 0.3 m margin; the ego's yawed box reaches 1.89 m across, so they are not.
    car = _car(100.0, 2.0, 22.0)
    assert _safe(_one_candidate(4.75, 0.0), car)       # the same place, moving straight: clear
    assert not _safe(_one_candidate(4.75, -1.9), car)  # moving sideways: its corner is not


def test_a_car_moving_sideways_is_vetted_with_its_yaw():
    # a car at 6 m/s drifting right towards the ego's lane at 1 m/s (a 9.5° yaw, under the
    # traffic's cap), 2.5 m from the ego's centre: road-aligned 0.6 m clear, yawed 0.22 m (< 0.3)
    ego = _one_candidate(6.0, 0.0, speed=6.0)
    straight = _car(100.0, 3.5, 6.0, d_rate=0.0, d_goal=3.5)
    sideways = _car(100.0, 3.5, 6.0, d_rate=1.0, d_goal=6.0)
    assert _safe(ego, straight)
    assert not _safe(ego, sideways)


# --- the traffic's lateral motion --------------------------------------------------------------

def _lateral_slopes(trace_steps: list[dict], road) -> np.ndarray:
    """|Δd| / distance along the lane of every traffic car over every executed tick."""
    d = np.concatenate([t["others"]["d"] for t in trace_steps])
    s = np.concatenate([t["others"]["s"] for t in trace_steps])
    ds = (np.diff(s, axis=0) + 0.5 * road.length) % road.length - 0.5 * road.length
    along = np.abs(ds) * (1.0 + road.curvature(s[:-1]) * d[:-1])
    moving = along > 1e-6
    slope = np.abs(np.diff(d, axis=0))[moving] / along[moving]
    stuck = np.abs(np.diff(d, axis=0))[~moving]
    assert stuck.max(initial=0.0) == 0.0, "a car moved sideways without moving along the road"
    return slope


def test_traffic_lateral_rate_stays_under_speed_times_max_yaw():
    env = gym.make("HighwayLoop-v0", config={"traffic": "heavy", "record_trace": True})
    driver = agents.make("fsm")
    obs, info = env.reset(seed=3)
    driver.reset(3)
    steps = []
    for _ in range(60):
        obs, _, terminated, truncated, info = env.step(driver.act(obs, info))
        steps.append(info["trace"])
        if terminated or truncated:
            break
    road = env.unwrapped.road
    slope = _lateral_slopes(steps, road)
    changing = slope[slope > 0]
    assert changing.size > 1000  # heavy traffic changes lanes a lot in a minute
    # the pace is set from the speed at the end of each tick: allow a tick's worth of braking
    assert changing.max() <= math.tan(math.radians(MAX_YAW_DEG)) * 1.02
    # and fast cars still change at the quintic's full pace (the cap binds only when slow)
    assert np.quantile(changing, 0.5) < 0.5 * math.tan(math.radians(MAX_YAW_DEG))


def test_a_car_braking_in_mid_change_slows_its_sideways_motion():
    env = gym.make("HighwayLoop-v0", config={"traffic": "light"})
    env.reset(seed=0)
    tr = env.unwrapped.world.traffic
    c = 0
    tr.cars.changing[c] = True
    tr.cars.lane_from[c] = tr.cars.lane[c]
    tr.cars.lane[c] = tr.cars.lane[c] + (1 if tr.cars.lane[c] < 2 else -1)
    tr.drivers.lane_change_duration[c] = 3.0
    tr.cars.lane_change_time[c] = 1.5  # halfway: the quintic's peak rate, 1.875 x 4 m / 3 s = 2.5 m/s
    slope = math.tan(math.radians(MAX_YAW_DEG))
    for speed, want in ((25.0, 2.5), (8.0, 8.0 * slope), (2.0, 2.0 * slope), (0.0, 0.0)):
        tr.cars.v[c] = speed
        rate = abs(tr.d_dot()[c])
        assert rate == pytest.approx(want)
        assert abs(math.degrees(tr.heading_offset()[c])) <= MAX_YAW_DEG + 1e-9


def test_max_yaw_is_validated():
    for bad in (0.0, -5.0, 60.0, float("nan")):
        with pytest.raises(ConfigError, match="mobil.max_yaw_deg"):
            gym.make("HighwayLoop-v0", config={"traffic": {"mobil": {"max_yaw_deg": bad}}}).reset(seed=0)


# --- the collisions that got through, on their seeds ---------------------------------------------

@pytest.mark.parametrize("seed", [5205, 20228, 20236, 20318, 20352, 20371])
def test_random_driver_heavy_traffic_regressions(seed):
    # each collided 2.6-3.7 s after the start; 20 s covers the scene and what follows
    result = run_episode(agents.make("random"), seed, {"traffic": "heavy", "time_limit": 20.0})
    assert result.collisions == 0
    assert result.incidents == 0
    assert result.time == pytest.approx(20.0)  # driven to the time limit, not ended early


def test_mobil_heavy_traffic_seed_75_regression():
    result = run_episode(agents.make("mobil"), 75, {"traffic": "heavy"})
    assert result.collisions == 0
    assert result.incidents == 0
    assert result.lap_complete
