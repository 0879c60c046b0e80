"""No crash mid-episode: the fallback chain always ends in a plan or in a clear end of the episode.

* The last resort (the committed points, then the gentlest legal stop) is taken when nothing else
  passes, and what it commits is legal, measured on the points.
* The FSM on a tight legal circle in heavy traffic (seed 5), the scene that used to raise
  ``RuntimeError: the ego has no committed points left`` mid-episode, drives its laps legally.
* A moving start on a curve (``ego.initial_speed`` > 0) drives for every accepted speed.
* Replans that keep failing report each distinct reason once.
* ``info["termination_reason"]`` on the last step of every kind of ending, None before it.

Limits are judged from what was executed (the trace, by the evaluation judge), not from the
executor's own maxima.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import agents
import envs  # noqa: F401  (registers HighwayLoop-v0)
from envs.planning.behaviour import Behaviour
from envs.planning.executor import Executor, Outcome, PeriodResult
from envs.sim.road import Road, load_road, write_udacity_map
from envs.sim.world import World
from envs.units import MPH
from training.evaluation.judge import count_collisions, judge, limits_from_config

DT = 0.02
SPEED = 20.0
V_MAX = 50.0 * MPH - 0.25  # the fastest accepted ego.initial_speed: the limit less executor.speed_margin
SHARPEST_S = 3518.0        # m: where the default loop is most curved (κ = 0.0082 1/m, a 122 m radius)
NO_LANE_CHANGES = {"preset": "light", "mobil": {"threshold": 1000.0}}  # placed cars stay in their lanes


@pytest.fixture(scope="module")
def circle_map(tmp_path_factory) -> str:
    """A 30 m circle, counter-clockwise so that the lanes (d > 0, to the right) lie outside it,
    written with the road's writer and read back through the road's checks."""
    angle = np.arange(64) * 2.0 * np.pi / 64
    path = tmp_path_factory.mktemp("maps") / "circle30.txt"
    write_udacity_map(Road(np.column_stack([30.0 * np.cos(angle), 30.0 * np.sin(angle)]), name="circle"), path,
                      spacing=5.0)
    road = load_road(str(path))
    assert road.length == pytest.approx(2.0 * np.pi * 30.0, rel=3e-3)  # drawn to cross the 5 m chords
    assert road.max_curvature == pytest.approx(1.0 / 30.0, rel=3e-3)
    return str(path)


def judged(config: dict, trace: dict, size, before_xy: np.ndarray | None = None):
    """The judge's verdict on an executed ego trace (optionally joined to the points before it)."""
    ego = {key: np.asarray(trace[key], float) for key in ("x", "y", "d")}
    if before_xy is not None:
        ego["x"] = np.concatenate([before_xy[:, 0], ego["x"]])
        ego["y"] = np.concatenate([before_xy[:, 1], ego["y"]])
        ego["d"] = np.concatenate([np.full(len(before_xy), ego["d"][0]), ego["d"]])
    return judge(ego, size, **limits_from_config(config))


def run(env, actions, *, seed=0, on_reset=None):
    """Step ``env`` with ``actions`` (an agent, or a fixed action) to the end of an episode from
    ``seed``; the infos and the joined trace."""
    obs, info = env.reset(seed=seed)
    if hasattr(actions, "act"):
        actions.reset(seed)
    if on_reset is not None:
        on_reset(env.unwrapped)
    infos, chunks = [], []
    done = False
    while not done:
        action = actions.act(obs, info) if hasattr(actions, "act") else actions
        obs, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        chunks.append(info["trace"])
        done = terminated or truncated
    trace = {key: np.concatenate([c[key] for c in chunks]) for key in ("t", "x", "y", "yaw", "s", "d", "speed")}
    return infos, trace


# --- the end of the fallback chain ------------------------------------------------------------------

def scene(cars=(), speed=SPEED, **config) -> tuple[World, Executor]:
    """The world and executor of a reset env on the default road, the ego at ``speed`` in lane 1
    and cars at (Δs, d, v) from it, each holding its speed (its desired speed)."""
    env = gym.make("HighwayLoop-v0", config={"vehicles_count": len(cars), "traffic": NO_LANE_CHANGES,
                                             "ego": {"initial_speed": speed}, **config})
    env.reset(seed=0)
    world = env.unwrapped.world
    for i, (ds, d, v) in enumerate(cars):
        place(world, i, ds, d, v)
    return world, env.unwrapped.executor


def place(world, i, ds, d, v):
    tr = world.traffic
    tr.s[i] = world.road.wrap(world.s + ds)
    tr.d[i], tr.v[i], tr.desired_speed[i] = d, v, v
    tr.lane[i] = world.road.lane_of(d)


def touching(world, i, gap=1.5):
    """Δs of car i's centre ``gap`` metres ahead of the ego's front bumper."""
    return gap + 0.5 * (world.traffic.length[i] + world.ego_length)


def per_tick(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Speed, acceleration and jerk magnitudes of consecutive map points."""
    return tuple(np.linalg.norm(np.diff(xy, k, axis=0), axis=1) / DT ** k for k in (1, 2, 3))


def test_with_no_legal_emergency_stop_the_last_resort_drives_on_and_stops_gently():
    """A car touching ahead rules out every vetted plan and a 0.5 s emergency stop is illegal:
    the last resort keeps every committed point and appends a stop, legal on the points."""
    world, ex = scene(cars=[(-300.0, 6.0, V_MAX)], speed=V_MAX, executor={"emergency_times": [0.5]})
    assert ex.decide(Behaviour.ACC, None).reason is None
    world.advance(20)
    committed = world.pending().copy()
    place(world, 0, touching(world, 0), 6.0, V_MAX)
    out = ex.decide(Behaviour.ACC, None)
    assert out.executed == Behaviour.ACC and out.overridden
    assert out.reason == ("last resort: on along the committed points, then the gentlest legal stop: "
                          "no legal trajectory for ACC")
    pending = world.pending()
    assert len(pending) == len(committed) + ex.planner.horizon_ticks
    np.testing.assert_array_equal(pending[:len(committed), 2:], committed[:, 2:])  # the same s, d
    np.testing.assert_allclose(pending[:len(committed), :2], committed[:, :2], rtol=0, atol=1e-9)
    xy = np.vstack([world.executed_xy(3), pending[:, :2]])
    speed, accel, jerk = per_tick(xy)
    assert speed.max() <= 50.0 * MPH and accel.max() <= 10.0 and jerk.max() <= 50.0
    stop = speed[len(committed) + 2:]
    assert np.all(np.diff(stop) <= 1e-6) and stop[-1] < stop[0] - 0.5  # slowing, never speeding up
    assert accel[len(committed):].max() < 1.5  # the gentlest: to rest over 30 s, at most 1.1 m/s²
    assert np.all(np.abs(pending[:, 3] - 6.0) < 0.01) and ex.home_lane == 1
    # asked again at once, it drives on along what it has (a horizon and more): nothing grows
    again = ex.decide(Behaviour.ACC, None)
    assert again.reason == out.reason and np.array_equal(world.pending(), pending)


def test_with_no_legal_stop_at_all_the_period_ends_with_the_reason_not_an_exception():
    """Neither stop is legal: the previous path is kept while its points last (the replans keep
    failing), and then the period reports that nothing legal is left instead of raising."""
    no_stop = {"emergency_times": [0.5], "last_resort_times": [0.5]}
    world, ex = scene(cars=[(-300.0, 6.0, V_MAX)], speed=V_MAX, executor=no_stop)
    world.advance(20)  # on the reset's plan: less than a horizon of it is left after the kept points
    assert world.remaining == 180
    place(world, 0, touching(world, 0), 6.0, V_MAX)  # as fast as the ego: it stays there
    kept = "kept the previous path: no legal trajectory for ACC"
    driving = [ex.run_period(Behaviour.ACC, None, 36) for _ in range(5)]
    seen = [(r.ticks, r.reasons, r.no_legal_trajectory, r.collision) for r in driving]
    assert seen == [(36, [kept], None, False)] * 5
    assert world.remaining == 0
    ended = ex.run_period(Behaviour.ACC, None, 36)
    assert ended.ticks == 0 and ended.reasons == [kept]
    assert ended.no_legal_trajectory == (f"no committed point left to drive at t = 4.00 s (s = {world.s:.1f} m, "
                                         f"d = {world.d:.2f} m, {world.speed:.2f} m/s), and no trajectory from there "
                                         f"passes the limit checks (the last plan: {kept})")
    with pytest.raises(RuntimeError, match="World.advance: the ego has no committed points left at t = 4.00 s"):
        world.advance(1)  # the world itself still refuses to invent points


def test_override_reasons_are_each_given_once_in_order():
    kept = Outcome(Behaviour.ACC, True, "kept the previous path: no legal trajectory for ACC")
    result = PeriodResult.of_decision(Behaviour.LANE_CHANGE_LEFT,
                                      Outcome(Behaviour.ACC, True, "refused LANE_CHANGE_LEFT: no safe trajectory"))
    for outcome in [kept] * 50 + [None, Outcome(Behaviour.ACC, False, None), kept]:
        result.add_replan(outcome)
    assert result.reasons == ["refused LANE_CHANGE_LEFT: no safe trajectory", kept.reason]
    assert result.reason == "refused LANE_CHANGE_LEFT: no safe trajectory; " + kept.reason


# --- the circle that used to crash ------------------------------------------------------------------

def test_fsm_on_a_tight_circle_in_heavy_traffic_drives_past_the_old_crash(circle_map):
    """Seed 5, 3 laps: before the last resort, a replan at t = 7 s found nothing legal for the
    lane change under way (the faster lane's curve needs more than 10 m/s² with any change of
    speed), the previous path was kept, and at t = 10 s (the 11th step) ``World.advance`` raised
    ``RuntimeError: the ego has no committed points left``. Now it drives on, legally."""
    env = gym.make("HighwayLoop-v0", config={"map": circle_map, "traffic": "heavy", "laps": 3, "record_trace": True})
    infos, trace = run(env, agents.make("fsm"), seed=5)
    reason = infos[-1]["termination_reason"]
    assert reason == "laps complete" or reason.startswith("no legal trajectory: ")
    assert len(infos) > 11 and trace["t"][-1] > 10.0 + 1.0  # well past the old crash
    verdict = judged(env.unwrapped.config, trace, infos[-1]["vehicle_size"])
    assert verdict.incidents == 0, verdict
    assert all(len(i["override_reason"] or "") < 400 for i in infos)
    assert all(i["termination_reason"] is None for i in infos[:-1])


# --- a moving start on a curve ----------------------------------------------------------------------

@pytest.mark.parametrize("lane", [0, 1, 2])
@pytest.mark.parametrize("speed", [0.0, 5.0, 12.0, 20.0, V_MAX])
def test_a_moving_start_on_the_sharpest_curve_drives_for_every_accepted_speed(lane, speed):
    """The reset's history of points (as if the car had been driving) and the executor's first
    state agree on the curve, so the first plan joins them legally: measured on the history's
    last points and the trace, the car keeps its speed at the start and keeps every limit."""
    config = {"traffic": "light", "record_trace": True,
              "ego": {"initial_speed": speed, "initial_s": SHARPEST_S, "initial_lane": lane}}
    env = gym.make("HighwayLoop-v0", config=config)
    env.reset(seed=0)
    before = env.unwrapped.world.executed_xy(3)
    chunks, infos = [], []
    for _ in range(4):
        _, _, terminated, truncated, info = env.step(Behaviour.ACC)
        chunks.append(info["trace"])
        infos.append(info)
        assert not (terminated or truncated), info["termination_reason"]
    trace = {key: np.concatenate([c[key] for c in chunks]) for key in ("x", "y", "d")}
    verdict = judged(env.unwrapped.config, trace, info["vehicle_size"], before)
    assert verdict.incidents == 0, verdict
    joined = np.vstack([before, np.column_stack([trace["x"], trace["y"]])])
    first_speeds = np.linalg.norm(np.diff(joined[:4], axis=0), axis=1) / DT
    np.testing.assert_allclose(first_speeds, speed, atol=0.05)  # no jump at the start
    assert all(not i["overridden"] for i in infos)


def test_an_initial_speed_above_the_accepted_bound_is_refused():
    with pytest.raises(ValueError, match="ego.initial_speed"):
        gym.make("HighwayLoop-v0", config={"ego": {"initial_speed": V_MAX + 0.01}})


def test_a_start_faster_than_a_tight_curve_allows_ends_at_once_with_the_reason(circle_map):
    """At 22 m/s on the 36 m lane of the circle the car would need 13 m/s² just to turn: no
    trajectory is legal, and the first step says so instead of raising."""
    env = gym.make("HighwayLoop-v0", config={"map": circle_map, "traffic": "light", "record_trace": True,
                                             "ego": {"initial_speed": 22.0, "initial_s": 0.0}})
    _, info = env.reset(seed=0)
    assert info["termination_reason"] is None
    _, _, terminated, truncated, info = env.step(Behaviour.ACC)
    assert terminated and not truncated
    assert info["termination_reason"].startswith("no legal trajectory: no committed point left to drive at t = 0.00 s")
    assert len(info["trace"]["t"]) == 0  # nothing illegal was driven


def test_a_start_the_curve_allows_drives_on_the_circle(circle_map):
    """At 15 m/s the 36 m lane needs 6.3 m/s² to turn: the car drives on from its moving start."""
    config = {"map": circle_map, "traffic": "light", "record_trace": True, "time_limit": 4.0,
              "ego": {"initial_speed": 15.0, "initial_s": 0.0}}
    env = gym.make("HighwayLoop-v0", config=config)
    before = []
    infos, trace = run(env, Behaviour.ACC, on_reset=lambda u: before.append(u.world.executed_xy(3)))
    assert infos[-1]["termination_reason"] == "time limit"
    assert judged(env.unwrapped.config, trace, infos[-1]["vehicle_size"], before[0]).incidents == 0


# --- info["termination_reason"] on every kind of ending -----------------------------------------------

def test_termination_reason_laps_complete_and_none_before(circle_map):
    env = gym.make("HighwayLoop-v0", config={"map": circle_map, "traffic": "light", "record_trace": True})
    infos, _ = run(env, Behaviour.ACC)
    assert infos[-1]["termination_reason"] == "laps complete" and infos[-1]["lap_complete"]
    assert all(i["termination_reason"] is None for i in infos[:-1])


def test_termination_reason_time_limit():
    env = gym.make("HighwayLoop-v0", config={"traffic": "light", "time_limit": 3.0, "record_trace": True})
    infos, trace = run(env, Behaviour.ACC)
    assert len(infos) == 3 and infos[-1]["termination_reason"] == "time limit"
    assert trace["t"][-1] == pytest.approx(3.0)
    assert all(i["termination_reason"] is None for i in infos[:-1])


def test_termination_reason_collision():
    """Unfiltered, at 20 m/s, towards a car stopped a metre ahead: the judge sees the hit too."""
    def stopped_car_ahead(env):
        place(env.world, 0, touching(env.world, 0, 1.0), env.world.d, 0.0)
        env.executor.decide(Behaviour.ACC, None)  # plan with the car there
    env = gym.make("HighwayLoop-v0", config={"traffic": NO_LANE_CHANGES, "vehicles_count": 1, "safety_filter": False,
                                             "ego": {"initial_speed": SPEED}, "record_trace": True})
    infos, _ = run(env, Behaviour.ACC, on_reset=stopped_car_ahead)
    last = infos[-1]
    assert last["termination_reason"] == "collision" and last["collision"]
    assert count_collisions(last["trace"], last["vehicle_size"], last["others_size"]) >= 1


def test_termination_reason_off_road():
    """Points committed by hand that leave the road (the planner never plans them), kept through
    the first decision by the longest latency a period allows."""
    def off_the_road(env):
        world = env.world
        s = world.s + SPEED * DT * np.arange(1, 51)
        world.commit(s, np.linspace(world.d, 13.0, 50), keep=0)
    env = gym.make("HighwayLoop-v0", config={"traffic": "light", "ego": {"initial_speed": SPEED}, "latency_ticks": 49,
                                             "record_trace": True})
    infos, trace = run(env, Behaviour.ACC, on_reset=off_the_road)
    assert len(infos) == 1 and infos[-1]["termination_reason"] == "off_road" and infos[-1]["off_road"]
    assert trace["d"][-1] >= env.unwrapped.config["limits"]["road_d_max"] > trace["d"][-2]


def test_termination_reason_no_legal_trajectory():
    """No stop is legal (both stops too short) and a car touching ahead rules out every vetted
    plan: the committed points are driven, then the episode ends with the reason."""
    def touching_car_ahead(env):
        place(env.world, 0, touching(env.world, 0), env.world.d, V_MAX)  # as fast as the ego: it stays there
    config = {"traffic": NO_LANE_CHANGES, "vehicles_count": 1, "ego": {"initial_speed": V_MAX},
              "executor": {"emergency_times": [0.5], "last_resort_times": [0.5]}, "record_trace": True}
    env = gym.make("HighwayLoop-v0", config=config)
    infos, trace = run(env, Behaviour.ACC, on_reset=touching_car_ahead)
    last = infos[-1]
    assert last["termination_reason"].startswith("no legal trajectory: no committed point left to drive at t = 4.00 s")
    assert not (last["collision"] or last["off_road"] or last["lap_complete"])
    assert all(i["termination_reason"] is None for i in infos[:-1])
    assert all(len(i["override_reason"] or "") < 200 for i in infos)  # one reason, not one per tick
    assert judged(env.unwrapped.config, trace, last["vehicle_size"]).incidents == 0
