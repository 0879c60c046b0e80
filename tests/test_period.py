"""The compiled decision period (``envs.planning.period``) against the Python loop it replaced.

The reference below is the executor's loop as it was before the period was compiled, written
with the executor's and the world's public pieces: :meth:`Executor.decide`, :meth:`World.advance`
with the goal lane watched, :meth:`Executor.replan` on schedule and on a trigger, and the TTC/TIV
reads of :func:`envs.sim.scene.lane_conflicts` before each replan and at the end. Two envs on
one seed, one stepping through the compiled period and one through this loop, must agree bit for
bit at every step: what the step returned, the period's result, the executor's lane state and
rows, and every array of the world (ego, committed path, traffic, trace). (``decide`` and
``replan`` plan through the kernel too, with no ticks: what the loop checks is the period around
them, its chunks of ticks, its triggers, its conflict reads and its ends.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs.env import HighwayLoopEnv
from envs.planning.executor import PeriodResult
from envs.sim.scene import lane_conflicts


def python_period(ex, behaviour, scene, ticks, goal_distance=math.inf) -> PeriodResult:
    """The executor's decision period as a Python loop over :meth:`World.advance` calls."""
    world = ex.world
    was_changing = ex.manoeuvre is not None
    result = PeriodResult.of_decision(behaviour, ex.decide(behaviour, scene))
    result.lane_change_began = not was_changing and ex.manoeuvre is not None
    progress0 = world.progress

    def watch_conflicts():
        ttc, tiv = lane_conflicts(world.traffic, ex.road, world.s, world.d, world.speed, world.ego_length,
                                  ex.conflict_range)
        result.min_ttc = ttc if result.min_ttc is None else (result.min_ttc if ttc is None else min(result.min_ttc, ttc))
        result.min_tiv = tiv if result.min_tiv is None else (result.min_tiv if tiv is None else min(result.min_tiv, tiv))

    while result.ticks < ticks:
        if world.remaining == 0:
            result.no_legal_trajectory = ex._stranded(result)
            break
        chunk = min(max(ex.replan_ticks - (world.ticks - ex._last_plan_tick), 1), ticks - result.ticks)
        if world.progress + chunk * ex.v_limit * ex.dt >= goal_distance:
            chunk = 1
        events = world.advance(chunk, watch_lane=ex.goal_lane, watch_range=ex.watch_range,
                               brake_trigger=ex.brake_trigger)
        result.ticks += events.ticks
        result.max_accel = max(result.max_accel, world.max_accel_seen)
        result.max_jerk = max(result.max_jerk, world.max_jerk_seen)
        result.collision |= events.collision
        result.off_road |= events.off_road
        result.follower_hard_brakes += events.follower_hard_brakes
        if events.collision or events.off_road or world.progress >= goal_distance:
            break
        if result.ticks < ticks and (events.triggered or world.ticks - ex._last_plan_tick >= ex.replan_ticks):
            watch_conflicts()
            result.add_replan(ex.replan())
    watch_conflicts()
    result.progress = world.progress - progress0
    result.finished = world.progress >= goal_distance
    return result


class PythonPeriodEnv(HighwayLoopEnv):
    """HighwayLoop-v0 with its decision periods run by :func:`python_period`."""

    def _simulate(self, behaviour):
        self.last_result = python_period(self.executor, behaviour, self._scene(), self.decision_ticks,
                                         self.goal_distance)
        return self.last_result


class CompiledPeriodEnv(HighwayLoopEnv):
    """HighwayLoop-v0 as it is, keeping each period's result to compare, and counting the replans
    that the kernel handed back for the fallback chain."""

    handed_back = 0

    def _simulate(self, behaviour):
        falls_back = self.executor._replan_falls_back

        def counted():
            self.handed_back += 1
            return falls_back()
        self.executor._replan_falls_back = counted
        self.last_result = super()._simulate(behaviour)
        del self.executor._replan_falls_back
        return self.last_result


def lane_state(env) -> tuple:
    ex = env.executor
    return ex.goal, ex.manoeuvre, ex.home_lane, ex.plans, ex._tick0, ex._last_plan_tick, env.world.ticks


def arrays(env) -> list[np.ndarray]:
    w = env.world
    tr = w.traffic
    return [w._ego, w._committed.path, w._committed.next_index, w._committed.history, env.executor._plan,
            *tr.cars, *tr.scratch]


def same(a, b, where: str) -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            same(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True), where
    elif isinstance(a, (tuple, list)) and a and isinstance(a[0], np.ndarray):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            same(x, y, f"{where}[{i}]")
    else:
        assert a == b or (a != a and b != b), f"{where}: {a!r} != {b!r}"


def drive_both(config: dict, seed: int, steps: int, behaviours, goal_distance: float | None = None) -> dict[str, int]:
    """Step both envs with the same behaviours; compare everything at every step. What was seen."""
    compiled, reference = CompiledPeriodEnv(config), PythonPeriodEnv(config)
    seen = {"steps": 0, "overridden": 0, "lane changes": 0, "episodes": 1}
    for env in (compiled, reference):
        if goal_distance is not None:
            env.goal_distance = goal_distance  # (the config counts whole laps)
        env.reset(seed=seed)
    for step in range(steps):
        action = behaviours(step)
        out_c, out_r = compiled.step(action), reference.step(action)
        where = f"step {step}"
        same(out_c[0], out_r[0], f"{where} obs")
        assert out_c[1:4] == out_r[1:4], where
        info_c, info_r = dict(out_c[4]), dict(out_r[4])
        for info in (info_c, info_r):
            info["scene"] = dict(info["scene"])
            if "trace" in info:
                info["trace"] = dict(info["trace"])
        same(info_c, info_r, f"{where} info")
        assert vars(compiled.last_result) == vars(reference.last_result), where
        assert lane_state(compiled) == lane_state(reference), where
        for i, (a, b) in enumerate(zip(arrays(compiled), arrays(reference), strict=True)):
            same(a, b, f"{where} array {i}")
        seen["steps"] += 1
        seen["overridden"] += bool(info_c["overridden"])
        seen["lane changes"] += compiled.last_result.lane_change_began
        if out_c[2] or out_c[3]:
            seen["episodes"] += 1
            for env in (compiled, reference):
                env.reset(seed=seed + seen["episodes"])
    seen["replans handed back"] = compiled.handed_back
    return seen


@pytest.mark.parametrize("traffic", ["medium", "heavy"])
def test_the_compiled_period_is_the_python_loop_bit_for_bit(traffic):
    rng = np.random.default_rng(7)
    actions = rng.integers(0, 5, size=400)
    seen = drive_both({"traffic": traffic, "record_trace": True}, 11, 400, lambda step: int(actions[step]))
    # the comparison covered what the kernel does besides plain ticks
    assert seen["overridden"] >= 20, seen  # refused requests: the decision's fallback chain
    assert seen["replans handed back"] >= 1, seen  # a replan's first try failed inside the kernel
    assert seen["lane changes"] >= 10, seen  # lane changes begun, carried through, settled at replans


def test_the_compiled_period_stops_on_the_finish_line_like_the_loop():
    # a short goal: the finish is reached within a few periods, tick by tick near it
    seen = drive_both({"traffic": "light", "record_trace": True}, 3, 40, lambda step: 0, goal_distance=101.0)
    assert seen["episodes"] >= 2, seen  # laps complete, more than once


def test_the_compiled_period_keeps_long_periods_and_slow_replans_like_the_loop():
    # periods of 3 s with a replan every 0.3 s, and no latency: other chunkings of the ticks
    config = {"traffic": "heavy", "decision_period": 3.0, "latency_ticks": 0, "executor": {"replan_period": 0.3}}
    rng = np.random.default_rng(3)
    actions = rng.integers(0, 5, size=60)
    seen = drive_both(config, 5, 60, lambda step: int(actions[step]))
    assert seen["lane changes"] >= 3, seen
