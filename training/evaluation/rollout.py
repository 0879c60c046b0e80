"""Episodes of HighwayLoop-v0: one agent drives one seeded episode; the result is measured on the executed trace.

Shared by ``highway-loop drive`` and the evaluation harness, so that every number a user sees
comes from the same loop and the same judge. Besides the incidents, the row carries the
benchmark's shares: collisions at the ego's fault (the judge's rule), the decision steps safe by
time to collision (``TTC_BOUND``, nuPlan's) and the ticks within nuPlan's comfort bounds.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Callable, Sequence

import gymnasium as gym
import numpy as np
from numba import njit

import envs  # noqa: F401  (registers HighwayLoop-v0)
from envs.units import MPH
from training.evaluation.judge import StreamJudge, comfort_share, limits_from_config

TTC_BOUND = 0.95
"""s: a decision step is safe by time to collision when its least TTC is at least this — nuPlan's
``time_to_collision_within_bound`` metric (its ``least_min_ttc``)."""


@dataclass
class EpisodeResult:
    """What one episode measured (SI units, speeds also in mph)."""

    agent: str
    seed: int
    traffic: str
    laps_completed: int
    lap_complete: bool
    distance: float            # m driven (Cartesian)
    time: float                # s simulated
    mean_speed_mph: float
    lap_time: float | None     # s, when the laps were complete
    lane_changes: int
    overtakes: int             # cars the ego passed (net of those that passed it)
    follower_hard_brakes: int  # ticks at which the ego made its follower brake harder than 4 m/s²
    overrides: int
    collisions: int            # ticks overlapping another car (judged from the trace)
    at_fault_collisions: int   # of those, the entries into a car that were the ego's fault (judge.classify_collision)
    limit_violations: int      # ticks over a per-tick or smoothed limit
    off_road: int              # ticks outside the road
    longest_straddle: float    # s
    incidents: int             # all kinds
    max_speed_mph: float
    max_accel: float
    max_jerk: float
    max_smoothed_accel: float
    max_smoothed_jerk: float
    rms_jerk: float
    min_ttc: float | None
    min_tiv: float | None
    steps: int
    terminated: bool
    truncated: bool
    max_follower_brake: float = 0.0  # m/s², the hardest braking of the car right behind the ego (from the trace)
    task_success: int | None = None  # 1/0: the scenario's task done (info["task_success"]); None without a task
    missed_exits: int = 0            # exits of the route passed outside their lane (0 without a route)
    time_to_goal: float | None = None  # s, when the route's exit was taken
    closure_incidents: int = 0       # closure incursions (judged from the trace: overlaps with a static block)
    ttc_ok_share: float | None = None  # share of decision steps whose min_ttc is None or >= TTC_BOUND
    comfort_share: float | None = None  # share of ticks within nuPlan's comfort bounds (judge.comfort_share)

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class TaskTally:
    """The task's numbers of one episode, read from the env's ``info`` step by step: whether it
    was done (the last step's ``task_success``), the exits missed, the time to the goal, and the
    steps that entered a closure (``closure_incursion``, for an episode without a trace)."""

    success: bool | None = None
    missed_exits: int = 0
    time_to_goal: float | None = None
    incursions: int = 0

    def feed(self, info: dict) -> None:
        self.success = info.get("task_success")
        self.missed_exits = int(info.get("missed_exits") or 0)
        self.time_to_goal = info.get("time_to_goal")
        self.incursions += bool(info.get("closure_incursion"))

    def fields(self, judged_incursions: int | None) -> dict:
        """The ``EpisodeResult`` fields of the task; the closure incidents are the judge's count
        when it judged a trace (``judged_incursions``), else the env's."""
        return {"task_success": None if self.success is None else int(bool(self.success)),
                "missed_exits": self.missed_exits,
                "time_to_goal": None if self.time_to_goal is None else float(self.time_to_goal),
                "closure_incidents": self.incursions if judged_incursions is None else int(judged_incursions)}


def ttc_ok_share(min_ttcs: Sequence[float | None]) -> float | None:
    """The share of decision steps whose least TTC (``info["min_ttc"]``: to the ego's leader or
    from its follower in its lane; None or NaN, no conflict) is at least ``TTC_BOUND``; None
    without a step."""
    ttc = np.array([math.nan if t is None else t for t in min_ttcs], dtype=float)
    return float(np.mean(~(ttc < TTC_BOUND))) if ttc.size else None   # NaN < bound is False: OK


def _min(a: float | None, b: float | None) -> float | None:
    if a is None:
        return b
    if b is None:
        return a
    return min(a, b)


def _passes(trace: dict, loop_length: float, near: float = 50.0, cars: np.ndarray | None = None) -> int:
    """Cars the ego passed during one step, net of the cars that passed it (``cars``: a bool (N,)
    mask of the others that are cars, not a closure's blocks; None: all)."""
    if len(trace["s"]) < 2:
        return 0
    half = 0.5 * loop_length

    def ahead(k: int) -> np.ndarray:
        return np.mod(trace["others"]["s"][k] - trace["s"][k] + half, loop_length) - half

    before, after = ahead(0), ahead(-1)
    close = np.abs(before) < near
    if cars is not None:
        close &= cars
    return int(np.sum(close & (before > 0) & (after <= 0)) - np.sum(close & (before <= 0) & (after > 0)))


@njit(cache=True)
def _followers(cars_s: np.ndarray, cars_d: np.ndarray, ego_s: np.ndarray, ego_d: np.ndarray, widths: np.ndarray,
               ego_width: float, loop_length: float, reach: float, cars: np.ndarray) -> np.ndarray:
    """:meth:`FollowerBraking.followers` on the (ticks, N) stations and offsets: per tick the
    nearest car (``cars``: (N,) bool, not a closure's block) behind the ego within ``reach``
    whose |Δd| is under half the two widths (the first such car on a tie), −1 for none. One pass
    over the cars a tick instead of a handful of (ticks, N) temporaries."""
    half = 0.5 * loop_length
    out = np.full(cars_s.shape[0], -1, dtype=np.int64)
    for k in range(cars_s.shape[0]):
        nearest = -np.inf
        for c in range(cars_s.shape[1]):
            if not cars[c]:
                continue
            behind = (cars_s[k, c] - ego_s[k] + half) % loop_length - half
            if (abs(cars_d[k, c] - ego_d[k]) < 0.5 * (widths[c] + ego_width) and behind < 0.0 and behind > -reach
                    and behind > nearest):
                nearest, out[k] = behind, c
    return out


class FollowerBraking:
    """The hardest braking of the car right behind the ego, measured on the executed trace.

    At every tick the follower is the nearest car behind the ego (within ``reach`` metres along
    the road, the env's ``executor.conflict_range``) whose footprint shares the ego's path
    (|Δd| under half the two widths, as the world finds it); its acceleration along its path is
    the second finite difference of its map points, ``(|p[k+1] − p[k]| − |p[k] − p[k−1]|) / dt²``.
    Steps are fed in order; the last tick of each waits for the next step's first point.
    """

    def __init__(self, dt: float, loop_length: float, reach: float) -> None:
        self.dt, self.loop, self.reach = float(dt), float(loop_length), float(reach)
        self.max_brake = 0.0           # m/s², >= 0
        self._points: np.ndarray | None = None   # (2, 2, N): the previous step's last two ticks' x, y
        self._follower = -1            # the follower at the last of them

    def followers(self, trace: dict, ego_width: float, widths: np.ndarray,
                  cars: np.ndarray | None = None) -> np.ndarray:
        """(n,) index of the car right behind the ego at each tick of one step's trace, −1 for none
        (``cars``: a bool (N,) mask of the others that are cars, not a closure's blocks; None: all)."""
        others = trace["others"]
        widths = np.asarray(widths, dtype=np.float64)
        cars = np.ones(widths.shape, dtype=np.bool_) if cars is None else np.asarray(cars, dtype=np.bool_)
        return _followers(np.asarray(others["s"], dtype=np.float64), np.asarray(others["d"], dtype=np.float64),
                          np.asarray(trace["s"], dtype=np.float64), np.asarray(trace["d"], dtype=np.float64),
                          widths, float(ego_width), self.loop, self.reach, cars)

    def feed(self, trace: dict, ego_width: float, widths: np.ndarray, cars: np.ndarray | None = None) -> None:
        others = trace["others"]
        points = np.stack([np.asarray(others["x"]), np.asarray(others["y"])])   # (2, n, N)
        if points.shape[1] == 0:
            return
        follower = self.followers(trace, ego_width, np.asarray(widths), cars)
        if self._points is not None and self._points.shape[2] == points.shape[2]:
            points = np.concatenate([self._points, points], axis=1)
            follower = np.concatenate([[self._follower], follower])
        else:  # the first step: its first tick has no point before it
            follower = follower[1:]
        self._points, self._follower = points[:, -2:], int(follower[-1])
        who = follower[:max(points.shape[1] - 2, 0)]
        ticks = np.flatnonzero(who >= 0)
        if ticks.size:  # only the followers' points: the same differences as over every car, ~N times less work
            car = who[ticks]
            p0, p1, p2 = points[:, ticks, car], points[:, ticks + 1, car], points[:, ticks + 2, car]
            speed_before = np.hypot(*(p1 - p0)) / self.dt   # between ticks
            speed_after = np.hypot(*(p2 - p1)) / self.dt
            accel = (speed_after - speed_before) / self.dt  # at the tick between
            self.max_brake = max(self.max_brake, float(-np.min(accel)))


def _cars(info: dict) -> np.ndarray | None:
    """(N,) bool: which of the trace's others are cars on the road, not a closure's static blocks
    nor cars parked off it by the ramps (None: all)."""
    static, parked = info.get("others_static"), info.get("others_parked")
    if static is None:
        return None
    return ~np.asarray(static, dtype=bool) & ~np.asarray(parked if parked is not None else False, dtype=bool)


def run_episode(agent, seed: int, config: dict | None = None, *,
                on_step: Callable[[gym.Env, dict], None] | None = None, env: gym.Env | None = None) -> EpisodeResult:
    """Drive one episode of HighwayLoop-v0 with ``agent`` and judge it from its trace."""
    cfg = dict(config or {})
    cfg["record_trace"] = True
    own_env = env is None
    if own_env:
        env = gym.make("HighwayLoop-v0", config=cfg)
    base = env.unwrapped
    if hasattr(agent, "bind"):  # a driver that searches copies of the env it drives (lookahead)
        agent.bind(env)
    obs, info = env.reset(seed=seed)
    agent.reset(seed)
    judge = StreamJudge(base.road.length, **limits_from_config(base.config))
    task = TaskTally()
    braking = FollowerBraking(base.dt, base.road.length, base.config["executor"]["conflict_range"])
    lane_changes = overrides = steps = overtakes = hard_brakes = 0
    loop = base.road.length
    was_changing = False
    min_ttc = min_tiv = None
    step_ttcs: list[float | None] = []
    lap_time = None
    terminated = truncated = False
    while not (terminated or truncated):
        action = agent.act(obs, info)
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        judge.feed(info)
        task.feed(info)
        cars = _cars(info)
        braking.feed(info["trace"], info["vehicle_size"][1], info["others_size"][1], cars)
        overrides += info["overridden"]
        hard_brakes += info["follower_hard_brakes"]
        overtakes += _passes(info["trace"], loop, cars=cars)
        changing = info["in_manoeuvre"]
        lane_changes += changing and not was_changing
        was_changing = changing
        min_ttc, min_tiv = _min(min_ttc, info["min_ttc"]), _min(min_tiv, info["min_tiv"])
        step_ttcs.append(info["min_ttc"])
        if info["lap_complete"] and lap_time is None:
            lap_time = info["time"]
        if on_step is not None:
            on_step(env, info)
    verdict = judge.verdict()
    ego = judge.ego_trace()
    p = np.column_stack([ego["x"], ego["y"]])
    jerk = np.hypot(*(np.diff(p, 3, axis=0) / base.dt**3).T) if len(p) > 3 else np.zeros(1)
    result = EpisodeResult(
        agent=getattr(agent, "name", type(agent).__name__), seed=int(seed),
        traffic=str(base.config["traffic"]), laps_completed=int(info["laps"]),
        lap_complete=bool(info["lap_complete"]), distance=float(info["distance"]), time=float(info["time"]),
        mean_speed_mph=float(info["distance"] / max(info["time"], 1e-9) / MPH), lap_time=lap_time,
        lane_changes=int(lane_changes), overtakes=int(overtakes), follower_hard_brakes=int(hard_brakes),
        overrides=int(overrides), collisions=int(verdict.collisions),
        at_fault_collisions=int(verdict.at_fault_collisions),
        limit_violations=int(verdict.speed_violations + verdict.accel_violations + verdict.jerk_violations
                             + verdict.smoothed_accel_violations + verdict.smoothed_jerk_violations),
        off_road=int(verdict.off_road), longest_straddle=float(verdict.longest_straddle),
        incidents=int(verdict.incidents), max_speed_mph=float(verdict.max_speed / MPH),
        max_accel=float(verdict.max_accel), max_jerk=float(verdict.max_jerk),
        max_smoothed_accel=float(verdict.max_smoothed_accel), max_smoothed_jerk=float(verdict.max_smoothed_jerk),
        rms_jerk=float(math.sqrt(np.mean(jerk**2))), min_ttc=min_ttc, min_tiv=min_tiv, steps=steps,
        terminated=bool(terminated), truncated=bool(truncated), max_follower_brake=max(braking.max_brake, 0.0),
        ttc_ok_share=ttc_ok_share(step_ttcs), comfort_share=comfort_share(ego, base.dt),
        **task.fields(verdict.closures))
    if own_env:
        env.close()
    return result
