"""The Udacity term-3 simulator as this project's planner sees it: a telemetry in, the next points out.

The simulator moves its car onto one of the points it was sent every 0.02 s and reports, in each full telemetry, where the car is and which of those points
it has not driven yet. :class:`UdacitySession` keeps the Frenet states of the points it sent (as
the World-driving :class:`envs.planning.executor.Executor` keeps its committed points), finds from
the length of ``previous_path`` which of them the car is on, and plans with the env's own
:class:`envs.planning.planner.Planner`: the driver decides every decision period, the planner
replans on schedule (``executor.replan_period``) and at once when a car near the ego enters its
goal lane or brakes hard ahead in it, and the reply is the previous path as received plus the new
points, 0.02 s apart, in map coordinates.

Facts about the simulator this module relies on:

* units: ``x, y`` m; ``yaw`` **degrees**; ``speed`` **mph**; ``sensor_fusion`` rows
  ``[id, x, y, vx, vy, s, d]`` with v in **m/s**. Inside, everything is SI and radians.
* ``previous_path_x/y`` are the points of the last control not driven yet, echoed as float32 with
  7 significant digits (about 1e-4 m from what was sent): they are matched to the points sent
  within :data:`MATCH_TOLERANCE`, never compared for equality. The kept points are sent back *as
  received*, so that the car's own float32 position is one of them exactly and the simulator's
  nearest-point resync drops the points driven in flight without a one-tick stall.
* the simulator's own ``s``, ``d`` and ``end_path_s/d`` come from straight segments between the
  waypoints, measured from the waypoint nearest the ego (so a far point's are off, and a sensed
  car's ``s``/``d`` can read 0 or a loop off near the start/finish line); this module computes
  every Frenet coordinate itself, from ``x, y``, on the map's reference line (``envs.sim.road``),
  which is drawn so that its lane centres read within 0.7 m of 2 / 6 / 10 in the simulator's
  frame (:mod:`envs.sim.udacity_frame`): the lanes it drives are the simulator's lanes.
* ``sensor_fusion`` includes parked cars far off the road, and ids are recycled on respawn; right
  after a respawn a car's velocity reads 2.237× too large (mph taken for m/s). Cars outside
  the road by more than half a lane are dropped; a velocity above :data:`RESPAWN_SPEED_FACTOR`
  times the speed limit is taken for that artefact and divided by 2.237, and a row still that fast
  once divided is dropped as no car's.
* s wraps at the loop's length: gaps are taken modulo it (``Road.ds``).

Traffic prediction (the scene allows no more): every car keeps its speed along its lane; a car
whose lateral rate points to a lane centre (the one its d reaches within
:data:`LANE_CHANGE_LOOKAHEAD` seconds) more than :data:`LANE_SETTLED` away is taken to be changing
lanes and predicted to finish the change at that rate, stopping at that centre; any other lateral
motion is taken as noise (the car keeps its offset). Car sizes
are not reported: every car is taken as long and as wide as the largest of ``configs/traffic.yaml``.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, NamedTuple

import numpy as np

from envs.config import load_yaml
from envs.observation import SceneObservation
from envs.planning.behaviour import Behaviour, Goal, Manoeuvre
from envs.planning.executor import DRIVEN_POINTS
from envs.planning.planner import Decision, Planner, PlanningState, straddle_ticks_at_start
from envs.planning.safety import TrafficSnapshot
from envs.sim.scene import Scene, build_scene
from envs.units import MPH

DEG = math.pi / 180.0
"""rad per degree (the simulator's ``yaw``)."""

MATCH_TOLERANCE = 0.01
"""m: an echoed point within this of a point sent is that point (float32 keeps ~1e-4 m at 2 km)."""

RESPAWN_SPEED_FACTOR = 1.5
"""A sensed speed above this times the speed limit is the respawn artefact (traffic drives at most
60 mph = 1.2 times the limit; the artefact reads 40-60 mph as m/s, 1.8-2.7 times it)."""

LANE_CHANGE_LOOKAHEAD = 1.0
"""s: a car whose lateral rate takes it into another lane within this is changing lanes."""

LANE_SETTLED = 0.5
"""m: a car this near the centre of the lane its lateral rate points to is not changing lanes."""

SIM_SPEED = 1.0 / MPH
"""The respawn artefact's factor: a speed in mph read as m/s (2.237)."""

REQUIRED_FIELDS = ("x", "y", "yaw", "speed", "previous_path_x", "previous_path_y", "sensor_fusion")
"""The telemetry fields the bridge uses (``s``, ``d``, ``end_path_s/d`` are the simulator's own
linear-frame values, not needed)."""


class TelemetryError(ValueError):
    """A full telemetry the bridge cannot plan from; the message names the field and the problem,
    ``field`` is the field's name."""

    def __init__(self, message: str, field: str) -> None:
        super().__init__(message)
        self.field = field


class Telemetry(NamedTuple):
    """One full telemetry, checked, in SI units."""

    x: float                    # m, map frame
    y: float                    # m
    yaw: float                  # rad, 0 = +x, counter-clockwise (the simulator sends degrees)
    speed: float                # m/s (the simulator sends mph)
    previous_x: list[float]     # m, the points sent and not driven yet, as received
    previous_y: list[float]
    sensor_fusion: np.ndarray   # (n, 7) id, x, y, vx [m/s], vy, s, d: the rows of seven finite numbers
    bad_rows: int               # sensor_fusion rows dropped for not being seven finite numbers


def _number(data: Mapping[str, Any], key: str) -> float:
    value = data[key]
    if value.__class__ not in (int, float) or not math.isfinite(value):
        raise TelemetryError(f"telemetry field {key!r} must be a finite number, got {value!r:.60}", key)
    return float(value)


def _finite_array(values: Any, key: str, shape: str) -> np.ndarray:
    """``values`` as a float64 array; TelemetryError naming ``key`` for anything that is not a
    finite number (JSON's true and false included, which numpy would take for 1 and 0)."""
    try:
        array = np.array(values, dtype=np.float64)
    except (TypeError, ValueError):
        array = None
    if array is None or array.ndim != len(shape) or not np.isfinite(array).all() or \
            any(v.__class__ is bool for v in (values if array.ndim == 1 else ())):
        raise TelemetryError(f"telemetry field {key!r} must be {'a list' if len(shape) == 1 else 'rows'} of "
                             f"finite numbers, got {str(values)[:60]}", key)
    return array


def _sensor_rows(rows: Any) -> tuple[np.ndarray, int]:
    """The rows of seven finite numbers, and how many rows were not."""
    if not isinstance(rows, list):
        raise TelemetryError(f"telemetry field 'sensor_fusion' must be a list of rows, got {rows!r:.60}",
                             "sensor_fusion")
    good = [r for r in rows if r.__class__ is list and len(r) == 7
            and all(v.__class__ in (int, float) and math.isfinite(v) for v in r)]
    table = np.array(good, dtype=np.float64).reshape(len(good), 7)
    return table, len(rows) - len(good)


def parse_telemetry(data: Mapping[str, Any]) -> Telemetry:
    """The ``data`` of a ``42["telemetry",{...}]`` frame as a :class:`Telemetry`; TelemetryError
    naming the field that is missing or wrong (sensor_fusion rows that are not seven finite numbers
    are dropped and counted, not refused)."""
    missing = [key for key in REQUIRED_FIELDS if key not in data]
    if missing:
        raise TelemetryError(f"telemetry has no field {', '.join(repr(k) for k in missing)}", missing[0])
    px = _finite_array(data["previous_path_x"], "previous_path_x", "n")
    py = _finite_array(data["previous_path_y"], "previous_path_y", "n")
    if len(px) != len(py):
        raise TelemetryError(f"telemetry fields 'previous_path_x' and 'previous_path_y' differ in length "
                             f"({len(px)} and {len(py)})", "previous_path_y")
    rows, bad = _sensor_rows(data["sensor_fusion"])
    return Telemetry(_number(data, "x"), _number(data, "y"), _number(data, "yaw") * DEG,
                     _number(data, "speed") * MPH, px.tolist(), py.tolist(), rows, bad)


# --- the traffic ------------------------------------------------------------------------------

class SensedTraffic(NamedTuple):
    """The cars of ``sensor_fusion`` on the road, in this road's Frenet frame (n cars). ``s``,
    ``d``, ``v``, ``length`` and ``width`` are what :func:`envs.sim.scene.build_scene` reads."""

    ids: np.ndarray      # (n,) the simulator's car ids
    s: np.ndarray        # (n,) m, on [0, loop length)
    d: np.ndarray        # (n,) m
    v: np.ndarray        # (n,) m/s, Cartesian speed
    s_dot: np.ndarray    # (n,) m/s along the reference line
    d_dot: np.ndarray    # (n,) m/s, lateral rate (0 unless the car is changing lanes)
    d_goal: np.ndarray   # (n,) m, the centre of the lane it is in or changing to
    length: np.ndarray   # (n,) m
    width: np.ndarray    # (n,) m

    def snapshot(self, road, ego_s: float, reach: float) -> TrafficSnapshot:
        """The cars within ``reach`` metres of ``ego_s`` along the road, for the planner."""
        near = np.abs(road.ds(self.s, ego_s)) < reach
        return TrafficSnapshot(self.s[near], self.d[near], self.s_dot[near], self.d_dot[near], self.d_goal[near],
                               self.length[near], self.width[near])


def sense_traffic(rows: np.ndarray, road, v_limit: float, car_size: tuple[float, float]) -> SensedTraffic:
    """``sensor_fusion`` rows (id, x, y, vx, vy, s, d) as :class:`SensedTraffic` (see the module
    docstring: parked cars dropped, the respawn artefact corrected, lane changes read from d)."""
    if not len(rows):
        empty = np.empty(0)
        return SensedTraffic(np.empty(0, dtype=np.int64), *([empty] * 8))
    s, d = road.to_frenet(rows[:, 1], rows[:, 2])
    half_lane = 0.5 * road.lane_width
    on_road = (d > -half_lane) & (d < road.width + half_lane)
    rows, s, d = rows[on_road], s[on_road], d[on_road]
    _, _, heading, kappa = road.frame(s, d)
    vx, vy = rows[:, 3], rows[:, 4]
    v = np.hypot(vx, vy)
    scale = np.where(v > RESPAWN_SPEED_FACTOR * v_limit, 1.0 / SIM_SPEED, 1.0)
    vx, vy, v = vx * scale, vy * scale, v * scale
    sane = v <= RESPAWN_SPEED_FACTOR * v_limit  # still too fast once corrected: a row that cannot be a car
    if not sane.all():
        rows, s, d, heading, kappa = rows[sane], s[sane], d[sane], heading[sane], kappa[sane]
        vx, vy, v = vx[sane], vy[sane], v[sane]
    cos_h, sin_h = np.cos(heading), np.sin(heading)
    s_dot = (vx * cos_h + vy * sin_h) / (1.0 + kappa * d)
    d_dot = vx * sin_h - vy * cos_h  # along the right-hand normal (sin h, -cos h): d grows to the right
    heading_for = road.lane_center(road.lane_of(d + d_dot * LANE_CHANGE_LOOKAHEAD))
    changing = ((heading_for - d) * d_dot > 0.0) & (np.abs(heading_for - d) > LANE_SETTLED)
    d_goal = np.where(changing, heading_for, road.lane_center(road.lane_of(d)))
    d_dot = np.where(changing, d_dot, 0.0)  # not on its way to a lane centre: noise, it keeps its offset
    n = len(s)
    return SensedTraffic(rows[:, 0].astype(np.int64), road.wrap(s), d, v, s_dot, d_dot, d_goal,
                         np.full(n, car_size[0]), np.full(n, car_size[1]))


def sensed_car_size() -> tuple[float, float]:
    """The size every sensed car is taken to have: the largest of ``configs/traffic.yaml`` (m)."""
    drivers = load_yaml("traffic.yaml")["drivers"]
    return float(drivers["length"][1]), float(drivers["width"][1])


# --- the session ------------------------------------------------------------------------------

class Reply(NamedTuple):
    """What :meth:`UdacitySession.answer` made of one telemetry."""

    next_x: list[float]          # m: the previous path as received, then the new points
    next_y: list[float]
    consumed: int                # points the car drove since the last telemetry
    kept: int                    # points of the previous path kept before the new ones
    new: int                     # new points (0: the previous path as it was)
    requested: Behaviour | None  # the driver's behaviour, when it decided at this telemetry
    executed: Behaviour | None   # what the plan executes, when there was a plan
    reason: str | None           # why the behaviour was overridden, or why nothing was planned
    restart: str | None          # why the session started afresh from the car's telemetry, or None


class UdacitySession:
    """One drive of the simulator's car with a driver, the planner and its safety filter.

    :param road: the road of the simulator's map (``envs.sim.road.load_road`` of its file).
    :param config: a resolved env config (``envs.config.env_config``): the planner's sections,
        ``dt``, ``decision_period``, ``latency_ticks`` (the points of the previous path kept before
        a new trajectory starts), ``ego`` (its size), ``observation`` and the speed limit.
    :param agent: a driver (``agents.make``) with ``reset(seed)`` and ``act(obs, info)``.
    :param seed: the driver's seed at each fresh start.

    The session outlives connections: a simulator that reconnects (and keeps its car and path)
    carries on where it was.
    """

    def __init__(self, road, config: dict, agent, *, seed: int | None = 0) -> None:
        ex = config["executor"]
        self.road, self.config, self.agent, self.seed = road, config, agent, seed
        ego = config["ego"]
        self.planner = Planner(road, config, ego["length"], ego["width"])
        self.dt = float(config["dt"])
        self.v_limit = self.planner.v_limit
        self.latency = int(config["latency_ticks"])
        self.decision_ticks = int(round(config["decision_period"] / self.dt))
        self.replan_ticks = max(int(round(ex["replan_period"] / self.dt)), 1)
        self.min_tail = 2 * self.replan_ticks  # replan before the path ahead gets shorter than this
        self.watch_range, self.brake_trigger = float(ex["watch_range"]), float(ex["brake_trigger"])
        self.traffic_range = float(config["safety"]["range"])
        self.sensor_range = float(config["observation"]["sensor_range"])
        self.flow_cars = int(config["observation"]["flow_cars"])
        self.observation = SceneObservation(config, self.v_limit)
        self.car_size = sensed_car_size()
        self.vehicle_size = (float(ego["length"]), float(ego["width"]))
        self.ticks = 0                 # points driven since the session began (the simulator's time / dt)
        self.plans = self.decisions = self.restarts = 0
        self._states: np.ndarray | None = None  # (n, 6) Frenet states; row 0 the point the car is on
        self._xy: np.ndarray | None = None      # (n, 2) their map points (as planned, float64)
        self._history = np.zeros((DRIVEN_POINTS, 2))  # the points driven, newest (the car's) last
        self._straddle = 0             # ticks in a row the car has been across a lane line
        self._since_plan = self._since_decision = 0
        self._retry = True             # the last plan failed (or there was none): plan at once
        self._seen: dict[int, tuple[float, float]] = {}  # car id -> (d, v) at the last telemetry
        self.manoeuvre: Manoeuvre | None = None
        self.home_lane = 1
        self.goal: Goal | None = None
        self._restart_reason: str | None = None
        self.off_map: float | None = None  # d [m] of a car that started off this map's road (a wrong --map?)

    # --- where the car is ---------------------------------------------------------------------

    def _car_row(self, tel: Telemetry) -> int | None:
        """The row of the points sent that the car is on, or None when the previous path is not
        a tail of them (the first telemetry, a path run out, another planner's path)."""
        n = len(tel.previous_x)
        if self._xy is None or n == 0 or n > len(self._xy) - 1:
            return None
        tail = self._xy[len(self._xy) - n:]
        if np.max(np.abs(tail[:, 0] - tel.previous_x)) > MATCH_TOLERANCE or \
                np.max(np.abs(tail[:, 1] - tel.previous_y)) > MATCH_TOLERANCE:
            return None
        return len(self._xy) - 1 - n

    def _drive_to(self, row: int) -> None:
        """The car has driven the points up to ``row``: into the history; the record from it on."""
        if row > 0:
            driven = self._xy[1:row + 1]
            self._history = np.vstack([self._history, driven])[-DRIVEN_POINTS:]
            self._straddle = straddle_ticks_at_start(self._straddle, self._states[1:row + 1, 3], self.road.lane_width,
                                                     self.road.lanes, 0.5 * self.vehicle_size[1])
            self.ticks += row
            self._since_plan += row
            self._since_decision += row
            self._states, self._xy = self._states[row:], self._xy[row:]

    def _start_fresh(self, tel: Telemetry, why: str) -> None:
        """Begin from the car's telemetry alone: its place, heading and speed, no acceleration;
        the points before it as if it had come along its lane at that speed."""
        road = self.road
        s, d = (float(v) for v in road.to_frenet(tel.x, tel.y))
        _, _, heading, kappa = road.frame(s, d)
        s_dot = tel.speed * math.cos(tel.yaw - heading) / (1.0 + kappa * d)
        d_dot = tel.speed * math.sin(heading - tel.yaw)
        back = self.dt * np.arange(DRIVEN_POINTS - 1, -1, -1)
        hx, hy = road.to_xy(s - s_dot * back, d - d_dot * back)
        self._history = np.column_stack([hx, hy])
        self._history[-1] = tel.x, tel.y
        self._states = np.array([[s, s_dot, 0.0, d, d_dot, 0.0]])
        self._xy = np.array([[tel.x, tel.y]])
        self._straddle = 0
        self.manoeuvre, self.goal = None, None
        self.home_lane = int(road.lane_of(d))
        self._retry = True
        self._since_decision = self.decision_ticks  # the driver decides at once
        self.restarts += 1
        self.agent.reset(self.seed)
        self._restart_reason = why
        half_lane = 0.5 * road.lane_width
        self.off_map = None if -half_lane < d < road.width + half_lane else d

    # --- one telemetry ------------------------------------------------------------------------

    def answer(self, tel: Telemetry) -> Reply:
        """The reply to one full telemetry: the previous path as received, plus new points when
        a plan is due (a decision, a replan, a trigger, a short path, or a failed plan before)."""
        row = self._car_row(tel)
        self._restart_reason = None
        if row is None:
            self._start_fresh(tel, "the first telemetry" if self._xy is None else
                              "the previous path is empty" if not tel.previous_x else
                              "the previous path is not the one sent (a new scene, or another planner's path)")
            row = 0
        self._drive_to(row)
        consumed = row
        sensed = sense_traffic(tel.sensor_fusion, self.road, self.v_limit, self.car_size)
        triggered = self._triggered(sensed, consumed)
        ahead = len(self._xy) - 1
        keep = min(self.latency, ahead)
        decide = self._since_decision >= self.decision_ticks
        if not (decide or self._retry or triggered or self._since_plan >= self.replan_ticks
                or ahead - keep < self.min_tail):
            return Reply(tel.previous_x, tel.previous_y, consumed, ahead, 0, None, None, None, self._restart_reason)
        state = self._planning_state(sensed, keep, tel.speed)
        requested = None
        if decide or self.goal is None:
            scene = self._scene(sensed, tel.speed)
            requested = self.agent.act(self._observe(scene), self._info(scene, tel.speed))
            decision = self.planner.decide(state, requested, scene)
            self._since_decision = 0
            self.decisions += 1
        else:
            decision = self.planner.replan(state, self.goal)
        return self._commit(decision, tel, consumed, keep, requested)

    def _commit(self, decision: Decision, tel: Telemetry, consumed: int, keep: int,
                requested: Behaviour | None) -> Reply:
        """Take the decision's lane state; append its plan after the ``keep`` kept points."""
        self.manoeuvre, self.home_lane = decision.manoeuvre, decision.home_lane
        plan = decision.plan
        if plan is None:  # nothing legal to add: the previous path as it is, and try again next time
            self._retry = True
            return Reply(tel.previous_x, tel.previous_y, consumed, len(self._xy) - 1, 0, requested,
                         decision.executed, decision.reason, self._restart_reason)
        self._states = np.vstack([self._states[:keep + 1], plan.states])
        self._xy = np.vstack([self._xy[:keep + 1], plan.xy])
        self._since_plan, self._retry = 0, False
        self.goal = plan.goal
        self.plans += 1
        new = np.round(plan.xy, 4)  # 0.1 mm: as fine as the 7 digits the simulator keeps from 100 m on
        return Reply(tel.previous_x[:keep] + new[:, 0].tolist(), tel.previous_y[:keep] + new[:, 1].tolist(),
                     consumed, keep, len(new), requested, decision.executed, decision.reason, self._restart_reason)

    def _planning_state(self, sensed: SensedTraffic, keep: int, speed: float) -> PlanningState:
        """The planner's view now: the car on row 0, the new trajectory from row ``keep``."""
        kept = self._states[1:keep + 1]
        straddle = straddle_ticks_at_start(self._straddle, kept[:, 3], self.road.lane_width, self.road.lanes,
                                           0.5 * self.vehicle_size[1])
        now = self._states[0]
        return PlanningState(
            now=now, start=self._states[keep], lead_time=keep * self.dt,
            history_xy=np.vstack([self._history, self._xy[1:keep + 1]]), straddle_ticks=straddle,
            speed=speed, home_lane=self.home_lane, manoeuvre=self.manoeuvre,
            traffic=sensed.snapshot(self.road, float(self.road.wrap(now[0])), self.traffic_range),
            committed=self._states[keep + 1:])

    def _triggered(self, sensed: SensedTraffic, consumed: int) -> bool:
        """A car within ``executor.watch_range`` that has entered the goal lane since the last
        telemetry (a cut-in or a respawn), or that brakes harder than ``executor.brake_trigger``
        ahead in it. Remembers every car's d and speed for the next telemetry."""
        seen, self._seen = self._seen, {int(i): (float(d), float(v)) for i, d, v in zip(sensed.ids, sensed.d, sensed.v, strict=True)}
        if self._states is None or not len(sensed.ids):
            return False
        lane = self.goal.lane if self.goal is not None else self.home_lane
        centre = float(self.road.lane_center(lane))
        gap = self.road.ds(sensed.s, self.road.wrap(self._states[0, 0]))
        half_lane = 0.5 * self.road.lane_width
        elapsed = consumed * self.dt
        for k in np.flatnonzero((np.abs(gap) < self.watch_range) & (np.abs(sensed.d - centre) < half_lane)):
            before = seen.get(int(sensed.ids[k]))
            if before is None or abs(before[0] - centre) >= half_lane:
                return True
            if gap[k] > 0 and elapsed > 0 and (before[1] - sensed.v[k]) / elapsed > self.brake_trigger:
                return True
        return False

    # --- what the driver sees -----------------------------------------------------------------

    def _scene(self, sensed: SensedTraffic, speed: float) -> Scene:
        now = self._states[0]
        return build_scene(sensed, self.road, float(self.road.wrap(now[0])), float(now[3]), speed,
                           self.vehicle_size[0], self.sensor_range, self.flow_cars)

    def action_mask(self) -> np.ndarray:
        """The behaviours that make sense now (as ``HighwayLoopEnv.action_masks``)."""
        free = self.manoeuvre is None
        sides = [free and self.planner.lane_available(self.home_lane, b.lane_shift) if b.is_lane_change else True
                 for b in Behaviour]
        return np.array(sides, dtype=bool)

    def _info(self, scene: Scene, speed: float) -> dict:
        """The part of the env's ``info`` the drivers read."""
        now = self._states[0]
        return {"scene": scene.as_dict(), "speed": speed, "vehicle_size": self.vehicle_size,
                "speed_limit": self.v_limit, "in_manoeuvre": self.manoeuvre is not None,
                "reuse_time": self.latency * self.dt, "action_mask": self.action_mask(),
                "lane": int(self.road.lane_of(float(now[3]))), "s": float(self.road.wrap(now[0])), "d": float(now[3])}

    def _observe(self, scene: Scene) -> np.ndarray:
        """The env's ``scene`` observation (the acceleration from the last three points driven)."""
        p = self._history[-3:]
        accel = float(np.hypot(*(p[2] - 2.0 * p[1] + p[0]))) / self.dt ** 2
        return self.observation(scene, accel, self.manoeuvre.shift if self.manoeuvre is not None else 0)


def warm_up(road, config: dict, agent) -> None:
    """Answer one telemetry on a throwaway session: numba loads (or compiles) the planner's kernels
    and the driver acts once, so that the simulator's first telemetry is answered in milliseconds."""
    session = UdacitySession(road, config, agent)
    ego = config["ego"]
    s0, d0 = float(ego["initial_s"]), float(road.lane_center(ego["initial_lane"]))
    x, y, heading, _ = road.frame(s0, d0)
    ax, ay, _, _ = road.frame(s0 + 30.0, d0)
    car = [0.0, ax, ay, 20.0 * math.cos(heading), 20.0 * math.sin(heading), 0.0, 0.0]
    session.answer(Telemetry(x, y, heading, 0.0, [], [], np.array([car]), 0))


__all__ = ["DEG", "MATCH_TOLERANCE", "REQUIRED_FIELDS", "Reply", "SensedTraffic", "Telemetry", "TelemetryError",
           "UdacitySession", "parse_telemetry", "sense_traffic", "sensed_car_size", "warm_up"]
