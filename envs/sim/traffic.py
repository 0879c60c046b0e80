"""Traffic: the other cars on the loop, driven by IDM along their lane and MOBIL across lanes.

The cars are a struct of arrays (one float64/int64/bool array per quantity, shape ``(N,)``) and
one 0.02 s tick of all of them is a single numba kernel, so a few hundred cars cost tens of
microseconds. The model:

* Longitudinal: the Intelligent Driver Model,
  ``a = a_max [1 - (v/v0)^δ - (s*/gap)^2]``, ``s* = s0 + max(0, v T + v Δv / (2 sqrt(a_max b)))``,
  with braking capped at ``idm.max_decel``. ``v`` is the car's true speed along its lane and the
  gap is measured in metres along the leader's lane (bumper to bumper), so on a curve the outer
  lane's gaps are longer than their Δs.
* Lateral: MOBIL. A car due for a decision changes to an adjacent lane when
  ``Δa_self + p (Δa_new_follower + Δa_old_follower) > threshold``, the gaps to its new leader and
  follower are positive, neither it nor its new follower must brake harder than
  ``mobil.safe_decel``, and - when the new follower is the ego - the ego, modelled as a careful
  standard IDM driver (``ego_model``), need not brake harder than ``mobil.ego_safe_decel``.
  The change is a quintic in d(t) from lane centre to lane centre (zero lateral speed and
  acceleration at both ends) over a per-car duration, stretched in time below the speed at which
  its peak lateral rate reaches ``v · tan(mobil.max_yaw_deg)``: a car that slows in mid-change
  slows its sideways motion as a steered car must, and its yaw stays bounded.
* Occupancy: a car occupies its lane, and while it changes lanes also the lane it came from; it
  is a leader / follower for cars in every lane it occupies, and it brakes for the nearer-acting
  of its leaders (the smaller IDM acceleration). The ego occupies every lane its footprint
  overlaps and is a leader / follower like any other car; the traffic never moves it.
  Decisions within a tick are sequential, so a car that starts a change is in its new lane for
  the next car's decision (two cars cannot claim one gap from both sides).

Geometry: ``s`` wraps at ``road.length``; a point at lateral offset d moving at true speed v has
``ds/dt = v / (1 + κ(s) d)``. Distances along lane k between two stations are exact integrals of
``1 + κ d_k`` from a table of the reference line's heading change θ(s) = ∫κ ds.

Where it lives: this module holds :class:`Traffic` (the Python side: drawing the drivers,
placing the cars at reset, closures and ramps, copies) and re-exports the kernels' names; the
kernels' named groups (``cars``, ``drivers``, ``geometry``, ``model``, ``scratch``, built once in
``Traffic.__init__`` and public on the traffic) are in :mod:`envs.sim.traffic_state`, one car's
IDM and MOBIL rules in :mod:`envs.sim.driving_rules`, and the tick kernel :func:`tick` with its
phases in :mod:`envs.sim.traffic_tick`. A tick costs ~15-20 ns a car: what is left is the
divisions of the model and one pass per phase.

All randomness comes from the ``np.random.Generator`` passed in: same seed, same traffic, bit for
bit. Every number of the model lives in ``configs/traffic.yaml``.
"""

from __future__ import annotations

import copy

import numpy as np
from numba import njit

from envs.errors import require
from envs.sim.primitives import idm_accel
from envs.sim.traffic_state import (
    NO_CLOSURES,
    NO_RUNTIME,
    CarState,
    Closures,
    DriverParams,
    LaneGeometry,
    ModelConstants,
    Scratch,
    lane_geometry,
)
from envs.sim.traffic_tick import (
    lateral_rates,
    lateral_rates_specialised,
    park,
    signalled_rates,
    signalled_rates_specialised,
    tick,
    tick_specialised,
)
from envs.units import MPH

__all__ = ["NO_CLOSURES", "NO_RUNTIME", "CarState", "Closures", "DriverParams", "LaneGeometry", "ModelConstants",
           "Scratch", "Traffic", "lateral_rates", "signalled_rates", "tick", "tick_specialised"]

# --- the traffic ----------------------------------------------------------------------------------

def _straddle_fraction(car_width: float, lane_shift: float) -> float:
    """Share of a lane change's duration during which the footprint crosses the lane line.

    The line lies halfway; the footprint touches it while the progress along the quintic is
    within car_width / (2 lane_shift) of one half. Solved by bisection (the quintic is monotone).
    """
    target = max(0.0, 0.5 - 0.5 * car_width / lane_shift)
    lo, hi = 0.0, 0.5
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if mid ** 3 * (10.0 + mid * (-15.0 + 6.0 * mid)) < target:
            lo = mid
        else:
            hi = mid
    return 1.0 - 2.0 * lo  # symmetric about tau = 1/2


@njit(cache=True, error_model="numpy")
def start_speeds(gap: np.ndarray, leader: np.ndarray, ego_speed: float, v0: np.ndarray,
                  headway: np.ndarray, s0: np.ndarray, a_max: np.ndarray, b_comf: np.ndarray,
                  delta: float, max_decel: float, start_decel: float) -> np.ndarray:
    """Reset speeds of one lane's cars: as fast as possible, but at most the IDM equilibrium.

    Car j (gap ``gap[j]`` behind car ``leader[j]``, or behind the ego at ``ego_speed`` when
    ``leader[j] < 0``) gets the largest speed at which (a) its IDM acceleration behind an equally
    fast leader is >= 0, i.e. at most the equilibrium speed of its gap, and (b) behind its actual
    leader it brakes no harder than ``start_decel``. Both are monotone in the speed, so each is a
    bisection; slowing a leader can slow its follower, so sweeps repeat from the front car back
    until nothing changes.
    """
    n = gap.shape[0]
    v = np.empty(n)
    for j in range(n):  # (a): equilibrium speed, the lower end of the bracket
        lo, hi = 0.0, v0[j]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if idm_accel(mid, v0[j], headway[j], s0[j], a_max[j], b_comf[j], gap[j], 0.0, delta,
                         max_decel) > 0.0:
                lo = mid
            else:
                hi = mid
        v[j] = lo
    for _ in range(n + 2):  # (b), Gauss-Seidel from the front back; two sweeps usually settle it
        changed = False
        for j in range(n - 1, -1, -1):
            v_lead = ego_speed if leader[j] < 0 else v[leader[j]]
            if idm_accel(v[j], v0[j], headway[j], s0[j], a_max[j], b_comf[j], gap[j], v[j] - v_lead,
                         delta, max_decel) >= -start_decel:
                continue
            lo, hi = 0.0, v[j]
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if idm_accel(mid, v0[j], headway[j], s0[j], a_max[j], b_comf[j], gap[j], mid - v_lead,
                             delta, max_decel) >= -start_decel:
                    lo = mid
                else:
                    hi = mid
            v[j] = lo
            changed = True
        if not changed:
            break
    return v


def _state_view(group: str, field: str, doc: str, ego_slot: bool = False) -> property:
    """A read-only attribute for one array of a kernel group: the array itself, or for arrays with
    the ego's slot the view of the first N entries. Built on every read, so a copy (deepcopy,
    pickle) of the traffic reads the copy's own group."""
    if ego_slot:
        def get(self) -> np.ndarray:
            return getattr(getattr(self, group), field)[:-1]
    else:
        def get(self) -> np.ndarray:
            return getattr(getattr(self, group), field)
    return property(get, doc=doc)


class Traffic:
    """The other cars: arrays of shape (N,) moved one tick at a time by :meth:`step`.

    The state lives in the kernel's named groups, built here once and public for callers that
    run :func:`tick` inside their own compiled loop (the world): ``cars`` (:class:`CarState`),
    ``drivers`` (:class:`DriverParams`), ``geometry`` (:class:`LaneGeometry`), ``model``
    (:class:`ModelConstants`) and ``scratch`` (:class:`Scratch`). Every array is stored once, so
    ``copy.deepcopy`` and pickle give a traffic that drives on exactly like the original.

    Read-only attributes, each an array of a group (write into them, do not rebind them; float64
    unless noted): ``s`` station [m, in [0, L)], ``d`` lateral offset [m], ``v`` true speed along
    the lane [m/s], ``a`` last acceleration [m/s²], ``lane`` (int64: the lane it is in or heading
    to), ``lane_from`` (int64: the lane it is leaving; equals ``lane`` unless changing),
    ``changing`` (bool), ``began_change`` (bool: began a change during the last step),
    ``length``, ``width`` [m], the driver ``desired_speed`` [m/s], ``time_headway`` [s],
    ``min_gap`` [m], ``max_accel``, ``comfort_decel`` [m/s²], ``politeness``, ``assertive``
    (bool), ``truck`` (bool: long and slow, kept to the right lanes), and the lane-change state ``lane_change_time`` (nominal seconds done) / ``lane_change_duration``
    [s], ``cooldown_left`` [s] and ``next_decision`` [s until the car next considers a change];
    ``lane_centres`` [m] of the lanes.
    """

    s = _state_view("cars", "s", "m, station of each car in [0, L)", ego_slot=True)
    v = _state_view("cars", "v", "m/s, true speed along the lane", ego_slot=True)
    length = _state_view("cars", "length", "m", ego_slot=True)
    d = _state_view("cars", "d", "m, lateral offset")
    a = _state_view("cars", "a", "m/s², acceleration of the last tick")
    lane = _state_view("cars", "lane", "int64, the lane each car is in or heading to")
    lane_from = _state_view("cars", "lane_from", "int64, the lane it is leaving (= lane unless changing)")
    changing = _state_view("cars", "changing", "bool, in a lane change")
    began_change = _state_view("cars", "began_change", "bool, began a change during the last step")
    lane_change_time = _state_view("cars", "lane_change_time", "s of the nominal quintic done in the current change")
    cooldown_left = _state_view("cars", "cooldown_left", "s until the car may change again")
    next_decision = _state_view("cars", "next_decision", "s until the car next considers a change")
    width = _state_view("cars", "width", "m")
    desired_speed = _state_view("drivers", "desired_speed", "m/s, IDM v0", ego_slot=True)
    time_headway = _state_view("drivers", "time_headway", "s, IDM T", ego_slot=True)
    min_gap = _state_view("drivers", "min_gap", "m, IDM s0", ego_slot=True)
    max_accel = _state_view("drivers", "max_accel", "m/s², IDM a", ego_slot=True)
    comfort_decel = _state_view("drivers", "comfort_decel", "m/s², IDM b", ego_slot=True)
    politeness = _state_view("drivers", "politeness", "MOBIL p")
    lane_change_duration = _state_view("drivers", "lane_change_duration", "s, lateral motion of a change")
    lane_centres = _state_view("geometry", "centre", "m, d of each lane's centre")

    def __init__(self, road, config: dict, rng: np.random.Generator, ego_s: float, ego_lane: int,
                 clear_behind: float = 120.0, clear_ahead: float = 30.0, ego_speed: float = 0.0,
                 closures: Closures | None = None):
        self.road = road
        self.config = config
        self.loop_length = float(road.length)
        self.lanes = int(road.lanes)
        self.lane_width = float(road.lane_width)
        n = int(config["vehicles_count"])
        drv, mob, idm = config["drivers"], config["mobil"], config["idm"]
        require(0 <= ego_lane < self.lanes, "ego_lane", f"must be in [0, {self.lanes}), got {ego_lane!r}")
        require(self.lanes <= 62, "road.lanes", f"the traffic keeps lane sets as bits of an int64: at most 62 lanes, "
                f"got {self.lanes}")
        require(clear_behind >= 0 and clear_ahead >= 0, "clear_zone",
                f"must be >= 0, got behind={clear_behind!r}, ahead={clear_ahead!r}")
        require(drv["width"][1] < self.lane_width, "traffic.drivers.width",
                f"must stay below the lane width {self.lane_width}, got {drv['width']!r}")
        straddle = mob["duration"][1] * _straddle_fraction(drv["width"][1], self.lane_width)
        require(straddle <= mob["max_straddle_time"], "traffic.mobil.duration",
                f"a {mob['duration'][1]} s change keeps a {drv['width'][1]} m car across the line "
                f"{straddle:.2f} s, above mobil.max_straddle_time")

        closures = NO_CLOSURES if closures is None else closures
        self.geometry = lane_geometry(road, self.lanes, self.lane_width, closures)
        self.model = ModelConstants(
            delta=float(idm["delta"]), max_decel=float(idm["max_decel"]), threshold=float(mob["threshold"]),
            safe_decel=float(mob["safe_decel"]), ego_safe_decel=float(mob["ego_safe_decel"]),
            decision_interval=float(mob["decision_interval"]), cooldown=float(mob["cooldown"]),
            min_speed=float(mob["min_speed"]), max_lateral_slope=float(np.tan(np.radians(mob["max_yaw_deg"]))),
            first_block=n, closure_bias=float(config["closure"]["bias"]),
            closure_lookahead=float(config["closure"]["lookahead"]))
        zones, room = self._lane_rooms(int(ego_lane), float(clear_behind), float(clear_ahead))
        lane_of_car = np.repeat(np.arange(self.lanes), _cars_per_lane(n, room))  # placement fills lanes in order
        self.assertive, self.truck, self.drivers, length, width = _draw_drivers(config, rng, n, lane_of_car,
                                                                                self.lanes)
        self.cars = CarState(
            s=np.zeros(n + 1), v=np.zeros(n + 1), length=length, d=np.empty(n), a=np.zeros(n),
            lane=np.empty(n, dtype=np.int64), lane_from=np.empty(n, dtype=np.int64),
            changing=np.zeros(n, dtype=bool), began_change=np.zeros(n, dtype=bool),
            lane_change_time=np.zeros(n), cooldown_left=np.zeros(n),
            next_decision=rng.uniform(0.0, mob["decision_interval"], n),  # staggered decisions
            width=width, lane_changes=np.zeros(1, dtype=np.int64), exit_wish=np.full(n, -1, dtype=np.int64),
            ramp_clock=np.zeros(closures.on_s.size), ramp_seed=np.zeros(1, dtype=np.uint64))
        self._place(rng, float(ego_s) % self.loop_length, int(ego_lane), float(clear_behind),
                    float(clear_ahead), float(ego_speed))
        if closures.has_ramps:
            self._open_ramps(closures, rng)
        if closures.block_s.size:
            self._close_lanes(closures)
            n = self.count
        kernel_lanes = self.geometry.centre.size
        self.scratch = Scratch(order=np.argsort(self.s, kind="stable").astype(np.int64),
                               lists=np.zeros((kernel_lanes, n + 1), dtype=np.int64),
                               counts=np.zeros(kernel_lanes, dtype=np.int64),
                               theta=np.zeros(n + 1), kappa=np.zeros(n), d_dot=np.zeros(n),
                               lane_sets=np.zeros(n, dtype=np.int64), lists_key=np.zeros(3, dtype=np.int64),
                               two_root_ab=np.zeros(n + 1), root_of=np.zeros((2, n + 1)),
                               travel=np.zeros(n), leader=np.full(n, -1, dtype=np.int64),
                               leader_from=np.full(n, -1, dtype=np.int64), gap=np.zeros(n), closing=np.zeros(n))

    # -- set-up ------------------------------------------------------------------------------------

    def _place(self, rng: np.random.Generator, ego_s: float, ego_lane: int, clear_behind: float,
               clear_ahead: float, ego_speed: float) -> None:
        """Spread the cars over all lanes round the loop, jittered, leaving the ego's zone free.

        Works in metres along each lane: the room outside the ego's zone (``clear_behind`` /
        ``clear_ahead`` in its lane, ``placement.adjacent_clear`` either side in the others) is
        shared out in proportion to lane length; in each lane the spare room beyond the cars and
        the least gaps is split into jittered shares. Each car starts at the IDM equilibrium speed
        it can keep behind the next car (or the ego, assumed at ``ego_speed``) braking no harder
        than ``placement.start_decel``, and at most the IDM equilibrium speed of its gap.
        """
        n = self.count
        place, idm = self.config["placement"], self.config["idm"]
        min_gap, jitter = place["min_gap"], place["jitter"]
        lane_total, theta_nodes = self.geometry.total, self.geometry.theta_nodes
        zones, room = self._lane_rooms(ego_lane, clear_behind, clear_ahead)
        per_lane = _cars_per_lane(n, room)

        first = 0
        for k in range(self.lanes):
            members = np.arange(first, first + per_lane[k])
            first += per_lane[k]
            self.lane[members] = k
            if members.size == 0:
                continue
            lengths = self.length[members]
            spare = room[k] - lengths.sum() - (members.size - 1) * min_gap
            require(spare >= 0.0, "vehicles_count",
                    f"{n} cars do not fit round the loop outside the ego's clear zone")
            weights = rng.uniform(1.0 - jitter, 1.0 + jitter, members.size + 1)
            shares = spare * weights / weights.sum()
            gaps_between = min_gap + shares[1:-1]
            rear = shares[0] + np.concatenate([[0.0], np.cumsum(lengths[:-1] + gaps_between)])
            centre = rear + 0.5 * lengths
            # from metres past the zone's front edge to stations on the reference line
            lane_d = self.lane_centres[k]
            nodes_s = np.arange(theta_nodes.size) * self.geometry.grid_step
            nodes_pos = nodes_s + lane_d * theta_nodes
            ego_pos = float(np.interp(ego_s, nodes_s, nodes_pos))
            pos = np.mod(ego_pos + zones[k, 1] + centre, lane_total[k])
            self.s[members] = np.mod(np.interp(pos, nodes_pos, nodes_s), self.loop_length)
            # gap to the next car; the last one's leader is the ego (its lane) or the first car
            gap = np.empty(members.size)
            gap[:-1] = gaps_between
            if k == ego_lane:
                gap[-1] = shares[-1] + zones[k, 0]
            else:
                gap[-1] = shares[-1] + zones[k].sum() + shares[0]
            leader = np.arange(1, members.size + 1)
            leader[-1] = -1 if k == ego_lane else 0
            self.v[members] = start_speeds(gap, leader, ego_speed, self.desired_speed[members],
                                            self.time_headway[members], self.min_gap[members],
                                            self.max_accel[members], self.comfort_decel[members],
                                            idm["delta"], idm["max_decel"], place["start_decel"])
        self.lane_from[:] = self.lane
        self.d[:] = self.lane_centres[self.lane]

    def _open_ramps(self, closures: Closures, rng: np.random.Generator) -> None:
        """The ramps' state at reset: each on-ramp's clock drawn over its interval, the generator of
        the exit wishes seeded, and ``on_queue`` cars of the edge lane (spread along it) parked."""
        cars = self.cars
        cars.ramp_clock[:] = rng.uniform(0.0, 1.0, closures.on_s.size) * np.where(
            np.isfinite(closures.on_interval), closures.on_interval, 0.0)
        cars.ramp_seed[0] = np.uint64(rng.integers(0, 2 ** 63))
        queue = int(np.sum(closures.on_queue))
        edge = np.flatnonzero(self.lane == self.lanes - 1)
        require(queue <= edge.size, "task.on_ramps.queue",
                f"{queue} cars to wait at the on-ramps, but only {edge.size} start in the edge lane")
        for c in edge[np.round(np.linspace(0, edge.size - 1, queue)).astype(np.int64)] if queue else ():
            park(int(c), cars, self.geometry)

    def _close_lanes(self, closures: Closures) -> None:
        """Add a closure's blocks as the last cars, stationary: the cars placed on a closed stretch
        (or right behind it) are taken off, and the cars behind one in its lane start no faster
        than they can stop before it at their comfortable braking."""
        geometry = self.geometry
        s, lane, length = self.s, self.lane, self.length
        to_start = np.full(s.shape, np.inf)
        for k, start, span in zip(closures.lane, closures.start, closures.length, strict=True):
            ahead = np.mod(start - s, self.loop_length)
            on = ahead > self.loop_length - span - 0.5 * length  # on the stretch (or touching its end)
            ahead = np.where(on, 0.0, ahead)
            to_start = np.where(lane == k, np.minimum(to_start, ahead), to_start)
        room = to_start - 0.5 * length - self.config["placement"]["min_gap"]
        keep = room > 0.0
        v_cap = np.sqrt(2.0 * self.comfort_decel * np.maximum(room - self.min_gap, 0.0))
        self.v[:] = np.where(np.isfinite(to_start), np.minimum(self.v, v_cap), self.v)
        b = closures.block_s.size
        cars, drivers = self.cars, self.drivers

        def joined(values: np.ndarray, block_values, ego_slot: bool = False) -> np.ndarray:
            body = values[:-1] if ego_slot else values
            parts = [body[keep], np.broadcast_to(block_values, (b,)).astype(values.dtype)]
            return np.concatenate(parts + ([values[-1:]] if ego_slot else []))

        block_d = geometry.centre[closures.block_lane]
        self.cars = CarState(
            s=joined(cars.s, closures.block_s, True), v=joined(cars.v, 0.0, True),
            length=joined(cars.length, closures.block_length, True), d=joined(cars.d, block_d),
            a=joined(cars.a, 0.0), lane=joined(cars.lane, closures.block_lane),
            lane_from=joined(cars.lane_from, closures.block_lane), changing=joined(cars.changing, False),
            began_change=joined(cars.began_change, False), lane_change_time=joined(cars.lane_change_time, 0.0),
            cooldown_left=joined(cars.cooldown_left, 0.0), next_decision=joined(cars.next_decision, np.inf),
            width=joined(cars.width, closures.block_width), lane_changes=cars.lane_changes,
            exit_wish=joined(cars.exit_wish, -1), ramp_clock=cars.ramp_clock, ramp_seed=cars.ramp_seed)
        self.drivers = DriverParams(
            desired_speed=joined(drivers.desired_speed, 1.0, True), time_headway=joined(drivers.time_headway, 1.0, True),
            min_gap=joined(drivers.min_gap, 1.0, True), max_accel=joined(drivers.max_accel, 1.0, True),
            comfort_decel=joined(drivers.comfort_decel, 1.0, True), politeness=joined(drivers.politeness, 0.0),
            lane_change_duration=joined(drivers.lane_change_duration, 3.0),
            lowest_lane=joined(drivers.lowest_lane, 0), keep_right_bias=joined(drivers.keep_right_bias, 0.0))
        self.assertive, self.truck = joined(self.assertive, False), joined(self.truck, False)
        self.model = self.model._replace(first_block=int(keep.sum()))

    @property
    def first_block(self) -> int:
        """Index of the first of the closures' blocks (the count N when there are none)."""
        return int(self.model.first_block)

    @property
    def parked(self) -> np.ndarray:
        """(N,) bool: the cars off the road, waiting for an on-ramp (none without ramps)."""
        ramp = self.geometry.ramp_lane
        return self.cars.lane == ramp + 1 if ramp >= 0 else np.zeros(self.count, dtype=bool)

    @property
    def is_block(self) -> np.ndarray:
        """(N,) bool: which entries are a closure's stationary blocks rather than cars."""
        return np.arange(self.count) >= self.model.first_block

    def _lane_rooms(self, ego_lane: int, clear_behind: float, clear_ahead: float) -> tuple[np.ndarray, np.ndarray]:
        """Each lane's zone kept free around the ego (behind, ahead) [m] and the room left round
        the loop outside it [m]."""
        adjacent = self.config["placement"]["adjacent_clear"]
        zones = np.array([(clear_behind, clear_ahead) if k == ego_lane else (adjacent, adjacent)
                          for k in range(self.lanes)])
        room = self.geometry.total[:self.lanes] - zones.sum(axis=1)
        require(bool(np.all(room > 0.0)), "clear_zone", "the ego's clear zone is longer than the loop")
        return zones, room

    # -- stepping ----------------------------------------------------------------------------------

    def step(self, dt: float, ego_s: float, ego_d: float, ego_v: float, ego_length: float,
             ego_width: float, ego_goal_d: float | None = None) -> None:
        """Advance the traffic by ``dt`` seconds around an ego at (s, d) moving at ``ego_v``.

        The ego is a leader / follower in every lane its footprint overlaps and in the lane of
        ``ego_goal_d`` (the end of its plan; its own lane when None); it is not moved.
        """
        if not dt > 0.0:
            raise ValueError(f"dt: must be > 0, got {dt!r}")
        goal_d = ego_d if ego_goal_d is None else ego_goal_d
        tick_specialised(float(dt), float(ego_s), float(ego_d), float(goal_d), float(ego_v), float(ego_length),
                         float(ego_width), self.cars, self.drivers, self.geometry, self.model, self.scratch)

    # -- read-outs ---------------------------------------------------------------------------------

    @property
    def count(self) -> int:
        """Number of traffic cars N."""
        return int(self.cars.d.shape[0])

    @property
    def lane_change_count(self) -> int:
        """Lane changes begun since reset."""
        return int(self.cars.lane_changes[0])

    def arrays(self) -> tuple[np.ndarray, ...]:
        """(s, d, v, lane, length, width) of the N cars, the arrays the properties give, built
        once for the groups the traffic holds (the planner reads them twice a decision)."""
        views = self.__dict__.get("_views")
        if views is None or views[0] is not self.cars:
            cars = self.cars
            views = self._views = (cars, (cars.s[:-1], cars.d, cars.v[:-1], cars.lane, cars.length[:-1], cars.width))
        return views[1]

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("_views", None)  # views of this traffic's arrays: a copy makes its own
        return state

    def __deepcopy__(self, memo: dict) -> Traffic:
        # the state is two tuples of arrays: copied array by array, about three times faster than
        # deepcopy's generic walk (the lookahead search snapshots the env thousands of times a lap)
        twin = object.__new__(type(self))
        memo[id(self)] = twin
        state = self.__getstate__()
        for key in ("cars", "scratch"):
            arrays = state.pop(key)
            twin.__dict__[key] = type(arrays)(*(a.copy() for a in arrays))
        twin.__dict__.update(copy.deepcopy(state, memo))
        return twin

    def d_dot(self) -> np.ndarray:
        """Lateral velocity dd/dt [m/s] of every car (positive towards larger d, i.e. rightwards)."""
        out = np.empty(self.count)
        lateral_rates_specialised(self.cars, self.drivers, self.geometry, self.model, out)
        return out

    def signalled_d_dot(self) -> np.ndarray:
        """:meth:`d_dot` as the other drivers read it (:func:`signalled_rates`: a merge out of a
        closed lane shows its intent); equal to it without closures."""
        out = np.empty(self.count)
        signalled_rates_specialised(self.cars, self.drivers, self.geometry, self.model, out)
        return out

    def heading_offset(self) -> np.ndarray:
        """Yaw of each car relative to the road tangent at its (s, d) [rad], counter-clockwise positive.

        ``atan(dd/dσ)`` with σ the distance along the car's offset line, negated because d grows to
        the right: a car moving rightwards points clockwise of the tangent. The map yaw is
        ``road.heading(s) + heading_offset()``. A stopped car mid-change points sideways.
        """
        return -np.arctan2(self.d_dot(), self.v)

    def lane_distance(self, lane, s_from, s_to) -> np.ndarray:
        """Metres along lane ``lane``'s centre from station ``s_from`` forward to ``s_to`` (wraps)."""
        geometry = self.geometry
        lane_d = geometry.centre[np.asarray(lane)]
        nodes_s = np.arange(geometry.theta_nodes.size) * geometry.grid_step
        s_from = np.mod(np.asarray(s_from, dtype=np.float64), self.loop_length)
        s_to = np.mod(np.asarray(s_to, dtype=np.float64), self.loop_length)
        pos_from = s_from + lane_d * np.interp(s_from, nodes_s, geometry.theta_nodes)
        pos_to = s_to + lane_d * np.interp(s_to, nodes_s, geometry.theta_nodes)
        return pos_to - pos_from + np.where(s_to < s_from, geometry.total[np.asarray(lane)], 0.0)


def _cars_per_lane(n: int, room: np.ndarray) -> np.ndarray:
    """Cars per lane in proportion to each lane's room (largest remainder; no randomness)."""
    share = n * room / room.sum()
    per_lane = np.floor(share).astype(np.int64)
    rest = n - int(per_lane.sum())
    per_lane[np.argsort(-(share - per_lane), kind="stable")[:rest]] += 1
    return per_lane


def _draw_drivers(config: dict, rng: np.random.Generator, n: int, lane_of_car: np.ndarray,
                  lanes: int) -> tuple[np.ndarray, np.ndarray, DriverParams, np.ndarray, np.ndarray]:
    """The drivers and bodies of n cars, in a fixed sequence of draws (a seed gives the same cars
    bit for bit): (assertive (N,) bool, truck (N,) bool, the driver parameters with the ego model
    in slot N, length (N+1,) and width (N,) [m]).

    Trucks (``drivers.trucks_share`` of all cars) are drawn among the cars that start in the
    ``drivers.trucks.lanes`` rightmost lanes (``lane_of_car``), after every other draw and only
    when the share is above 0, so a config without trucks draws exactly the cars it always did."""
    drv, mob, ego_model = config["drivers"], config["mobil"], config["ego_model"]

    def draw(pair) -> np.ndarray:
        return rng.uniform(pair[0], pair[1], n)

    def with_ego(values: np.ndarray, ego_value: float) -> np.ndarray:
        return np.append(values, ego_value)

    assertive = rng.random(n) < drv["assertive_share"]
    desired_speed = draw(drv["desired_speed_mph"]) * MPH
    time_headway = np.where(assertive, draw(drv["assertive"]["time_headway"]), draw(drv["time_headway"]))
    politeness = np.where(assertive, draw(drv["assertive"]["politeness"]), draw(drv["politeness"]))
    min_gap = draw(drv["min_gap"])
    max_accel = draw(drv["max_accel"])
    comfort_decel = draw(drv["comfort_decel"])
    length = draw(drv["length"])
    width = draw(drv["width"])
    lane_change_duration = draw(mob["duration"])
    truck = np.zeros(n, dtype=bool)
    lowest_lane, keep_right_bias = np.zeros(n, dtype=np.int64), np.zeros(n)
    trucks = drv["trucks"]
    if drv["trucks_share"] > 0.0:
        first_truck_lane = max(lanes - int(trucks["lanes"]), 0)
        may_be_truck = lane_of_car >= first_truck_lane
        share = min(drv["trucks_share"] * n / max(int(may_be_truck.sum()), 1), 1.0)
        truck = may_be_truck & (rng.random(n) < share)
        assertive &= ~truck
        desired_speed = np.where(truck, draw(trucks["desired_speed_mph"]) * MPH, desired_speed)
        length = np.where(truck, draw(trucks["length"]), length)
        max_accel = np.where(truck, draw(trucks["max_accel"]), max_accel)
        time_headway = np.where(truck, draw(trucks["time_headway"]), time_headway)
        lowest_lane = np.where(truck, first_truck_lane, 0).astype(np.int64)
        keep_right_bias = np.where(truck, float(trucks["keep_right_bias"]), 0.0)
    drivers = DriverParams(
        desired_speed=with_ego(desired_speed, ego_model["desired_speed_mph"] * MPH),
        time_headway=with_ego(time_headway, ego_model["time_headway"]),
        min_gap=with_ego(min_gap, ego_model["min_gap"]),
        max_accel=with_ego(max_accel, ego_model["max_accel"]),
        comfort_decel=with_ego(comfort_decel, ego_model["comfort_decel"]),
        politeness=politeness, lane_change_duration=lane_change_duration, lowest_lane=lowest_lane,
        keep_right_bias=keep_right_bias)
    return assertive, truck, drivers, with_ego(length, 0.0), width  # the ego's length slot is set every tick
