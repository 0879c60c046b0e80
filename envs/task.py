"""Tasks on the loop: a route that ends at an exit, and lane closures (work zones).

A scenario's ``task`` (``configs/env.yaml``; null = none) gives the ego something to do besides
driving fast:

* **A route** (``task.exits``): exits at stations ``s`` along the right edge (``side: right``, the
  outer lane) or the left edge (lane 0). An exit is *taken* by being in its edge lane at every
  decision inside its zone (the ``zone`` metres before the exit point) and when passing the
  point; the episode then ends as a success. An exit passed in any other lane is *missed*: the
  ego drives on round the loop and meets it again (one more lap), until ``max_misses`` misses end
  the episode as a failure. Where the ego starts can be drawn per episode (``task.start``: a
  distance before the first exit and a lane).
* **Lane closures** (``task.closures``): lane ``lane`` closed over ``s: [start, end]``, whose first
  ``taper`` metres narrow the lane gradually (the blocks there are narrower). A closure is a row
  of stationary blocks in the traffic (the last entries of its arrays), so the traffic's IDM stops
  before it, MOBIL merges out of it (``traffic.yaml``'s ``closure`` incentive), the safety filter
  vets every trajectory against it and the scene reports it like a stopped car. Entering one is a
  *closure incursion*: an incident of its own kind that ends the episode. Each closure is
  announced ``announce`` metres ahead (``info["task"]``, the observation), beyond the sensors.

* **Ramps** (``task.on_ramps``, ``task.off_ramps``), along the right edge. An on-ramp's
  acceleration lane runs beside the edge lane from ``s`` for ``length`` metres and then ends in a
  ``taper``; cars enter it at ``speed_mph`` at ``rate`` vehicles per hour and merge into the edge
  lane (MOBIL with the mandatory incentive, as out of a closure). Of the cars that pass an
  off-ramp's approach point (``approach`` metres before it), a ``share`` want to leave there: they
  move towards the edge lane and, alongside its deceleration lane (the ``length`` metres before
  ``s``), into it, and leave the road at ``s``. The cars that left wait off the road until an
  on-ramp lets them in again (``queue`` cars of the traffic wait at each on-ramp at reset), so the
  number of cars stays the traffic's.

This module validates the ``task`` entry (:func:`task_settings`, :class:`TaskSpec` once the road is
known), builds the blocks (:meth:`TaskSpec.blocks`) and keeps an episode's book of exits passed
(:class:`RouteBook`). It depends on no other layer of the env.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, NamedTuple

import numpy as np

from envs.errors import ConfigError, require
from envs.units import MPH

EXIT_SIDES = ("right", "left")
EXIT_DEFAULTS = {"side": "right", "zone": 150.0}
CLOSURE_DEFAULTS = {"taper": 40.0, "announce": 600.0}
ON_RAMP_DEFAULTS = {"length": 250.0, "taper": 40.0, "rate": 600.0, "speed_mph": 30.0, "queue": 4}
OFF_RAMP_DEFAULTS = {"length": 200.0, "share": 0.25, "approach": 800.0}
TASK_DEFAULTS = {"exits": [], "max_misses": 2, "start": None, "closures": [], "on_ramps": [], "off_ramps": [],
                 "block_length": 12.0, "block_clearance": 0.4}
"""The keys of ``task`` and their defaults; every exit and closure entry gets its own defaults."""

TASK_FEATURES = 10
"""Entries the task adds at the end of the scene observation (``observation.task_features``)."""


class Exit(NamedTuple):
    s: float      # m, the exit point on the reference line
    lane: int     # the edge lane it is taken from
    zone: float   # m before the point in which the ego must keep to that lane
    side: str


class Closure(NamedTuple):
    lane: int
    start: float     # m, where the closed stretch (and its taper) begins, in [0, L)
    length: float    # m along the reference line
    taper: float     # m at the start over which the blocks widen to the full lane
    announce: float  # m ahead at which the closure is announced


class OnRamp(NamedTuple):
    s: float          # m, where its acceleration lane begins
    length: float     # m of acceleration lane ...
    taper: float      # m, ... and of the taper that ends it
    rate: float       # vehicles per hour let in
    speed: float      # m/s at which they enter
    queue: int        # cars of the traffic waiting for it at reset


class OffRamp(NamedTuple):
    s: float          # m, where it leaves the road (its deceleration lane's end)
    length: float     # m of deceleration lane before s
    share: float      # of the cars passing the approach point, the share that want to leave here
    approach: float   # m, that point's distance before s


def _number(value: Any, key: str, *, gt: float | None = None, ge: float | None = None) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool) \
        and math.isfinite(float(value))
    require(ok, key, f"must be a finite number, got {value!r}")
    value = float(value)
    require(gt is None or value > gt, key, f"must be > {gt}, got {value!r}")
    require(ge is None or value >= ge, key, f"must be >= {ge}, got {value!r}")
    return value


def _integer(value: Any, key: str, lanes: int) -> int:
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
    require(ok and 0 <= int(value) < lanes, key, f"must be a lane index in [0, {lanes}), got {value!r}")
    return int(value)


def _entry(value: Any, key: str, defaults: Mapping[str, Any], required: tuple[str, ...]) -> dict:
    require(isinstance(value, Mapping), key, f"must be a mapping, got {value!r}")
    known = set(defaults) | set(required)
    unknown = sorted(str(k) for k in value if k not in known)
    require(not unknown, f"{key}.{unknown[0]}" if unknown else key,
            f"unknown key; known keys here: {', '.join(sorted(known))}")
    missing = [k for k in required if k not in value]
    require(not missing, f"{key}.{missing[0]}" if missing else key, "is required")
    return {**defaults, **value}


def task_settings(value: Any, lanes: int) -> dict | None:
    """The ``task`` entry with its defaults filled in and every value checked (ConfigError naming
    the key); what needs the road's length is checked by :class:`TaskSpec`. None: no task."""
    if value is None:
        return None
    cfg = _entry(value, "task", TASK_DEFAULTS, ())
    require(lanes >= 2 or not cfg["exits"], "task.exits", f"a route needs a road of 2 lanes or more, got {lanes}")
    for name in ("exits", "closures", "on_ramps", "off_ramps"):
        require(isinstance(cfg[name], (list, tuple)), f"task.{name}", f"must be a list, got {cfg[name]!r}")
    exits = []
    for i, raw in enumerate(cfg["exits"]):
        key = f"task.exits[{i}]"
        e = _entry(raw, key, EXIT_DEFAULTS, ("s",))
        require(e["side"] in EXIT_SIDES, f"{key}.side", f"must be one of {', '.join(EXIT_SIDES)}, got {e['side']!r}")
        exits.append({"s": _number(e["s"], f"{key}.s", ge=0.0), "side": e["side"],
                      "zone": _number(e["zone"], f"{key}.zone", gt=0.0)})
    closures = []
    for i, raw in enumerate(cfg["closures"]):
        key = f"task.closures[{i}]"
        c = _entry(raw, key, CLOSURE_DEFAULTS, ("lane", "s"))
        span = c["s"]
        require(isinstance(span, (list, tuple)) and len(span) == 2, f"{key}.s", f"must be [start, end] in m, got {span!r}")
        start, end = _number(span[0], f"{key}.s", ge=0.0), _number(span[1], f"{key}.s", ge=0.0)
        require(end > start, f"{key}.s", f"the end must lie beyond the start, got {list(span)!r}")
        taper = _number(c["taper"], f"{key}.taper", ge=0.0)
        require(taper < end - start, f"{key}.taper", f"must be shorter than the closure ({end - start:g} m), got {taper!r}")
        closures.append({"lane": _integer(c["lane"], f"{key}.lane", lanes), "s": [start, end], "taper": taper,
                         "announce": _number(c["announce"], f"{key}.announce", ge=0.0)})
    on_ramps = []
    for i, raw in enumerate(cfg["on_ramps"]):
        key = f"task.on_ramps[{i}]"
        r = _entry(raw, key, ON_RAMP_DEFAULTS, ("s",))
        queue = r["queue"]
        require(isinstance(queue, (int, np.integer)) and not isinstance(queue, bool) and queue >= 0, f"{key}.queue",
                f"must be an integer >= 0 (cars), got {queue!r}")
        on_ramps.append({"s": _number(r["s"], f"{key}.s", ge=0.0), "length": _number(r["length"], f"{key}.length", gt=0.0),
                         "taper": _number(r["taper"], f"{key}.taper", gt=0.0),
                         "rate": _number(r["rate"], f"{key}.rate", ge=0.0),
                         "speed_mph": _number(r["speed_mph"], f"{key}.speed_mph", gt=0.0), "queue": int(queue)})
    off_ramps = []
    for i, raw in enumerate(cfg["off_ramps"]):
        key = f"task.off_ramps[{i}]"
        r = _entry(raw, key, OFF_RAMP_DEFAULTS, ("s",))
        share = _number(r["share"], f"{key}.share", ge=0.0)
        require(share <= 1.0, f"{key}.share", f"must be a share in [0, 1], got {share!r}")
        length = _number(r["length"], f"{key}.length", gt=0.0)
        approach = _number(r["approach"], f"{key}.approach", gt=0.0)
        require(approach >= length, f"{key}.approach",
                f"the approach point must lie before the deceleration lane ({length:g} m), got {approach!r}")
        off_ramps.append({"s": _number(r["s"], f"{key}.s", ge=0.0), "length": length, "share": share,
                          "approach": approach})
    require(not on_ramps or off_ramps or any(r["queue"] > 0 for r in on_ramps), "task.on_ramps",
            "no car would ever enter: give an on-ramp a queue > 0 or add an off-ramp")
    max_misses = cfg["max_misses"]
    require(isinstance(max_misses, (int, np.integer)) and not isinstance(max_misses, bool) and max_misses >= 1,
            "task.max_misses", f"must be an integer >= 1, got {max_misses!r}")
    start = cfg["start"]
    if start is not None:
        require(bool(exits), "task.start", "places the ego before the route's first exit: give task.exits too")
        start = _entry(start, "task.start", {"lanes": None}, ("distance",))
        span = start["distance"]
        require(isinstance(span, (list, tuple)) and len(span) == 2, "task.start.distance",
                f"must be [low, high] in m, got {span!r}")
        low, high = (_number(x, "task.start.distance", gt=0.0) for x in span)
        require(low <= high, "task.start.distance", f"must be [low, high] with low <= high, got {list(span)!r}")
        start_lanes = start["lanes"]
        if start_lanes is not None:
            require(isinstance(start_lanes, (list, tuple)) and len(start_lanes) > 0, "task.start.lanes",
                    f"must be a non-empty list of lanes or null (any), got {start_lanes!r}")
            start_lanes = [_integer(k, "task.start.lanes", lanes) for k in start_lanes]
        start = {"distance": [low, high], "lanes": start_lanes}
    return {"exits": exits, "max_misses": int(max_misses), "start": start, "closures": closures,
            "on_ramps": on_ramps, "off_ramps": off_ramps,
            "block_length": _number(cfg["block_length"], "task.block_length", gt=0.0),
            "block_clearance": _number(cfg["block_clearance"], "task.block_clearance", ge=0.0)}


class TaskSpec:
    """A task on one road: its exits and closures checked against the loop, the blocks that close
    the lanes, the ego's start."""

    def __init__(self, settings: Mapping[str, Any], road_length: float, lanes: int, lane_width: float) -> None:
        self.settings = settings
        self.loop_length, self.lanes, self.lane_width = float(road_length), int(lanes), float(lane_width)
        L = self.loop_length
        self.exits = tuple(Exit(e["s"], lanes - 1 if e["side"] == "right" else 0, e["zone"], e["side"])
                           for e in settings["exits"])
        for i, e in enumerate(self.exits):
            require(e.s < L, f"task.exits[{i}].s", f"must lie on the loop, in [0, {L:.1f}) m, got {e.s!r}")
            require(e.zone < L, f"task.exits[{i}].zone", f"must be shorter than the loop ({L:.1f} m), got {e.zone!r}")
        self.closures = tuple(Closure(c["lane"], c["s"][0], c["s"][1] - c["s"][0], c["taper"], c["announce"])
                              for c in settings["closures"])
        for i, c in enumerate(self.closures):
            require(c.start < L, f"task.closures[{i}].s", f"must start on the loop, in [0, {L:.1f}) m, got {c.start!r}")
            require(c.length < L, f"task.closures[{i}].s",
                    f"a closure must be shorter than the loop ({L:.1f} m), got {c.length:g} m")
        self.on_ramps = tuple(OnRamp(r["s"], r["length"], r["taper"], r["rate"], r["speed_mph"] * MPH, r["queue"])
                              for r in settings.get("on_ramps", ()))
        self.off_ramps = tuple(OffRamp(r["s"], r["length"], r["share"], r["approach"])
                               for r in settings.get("off_ramps", ()))
        self.max_misses = int(settings["max_misses"])
        self.start = settings["start"]
        self._check_open_lane()
        self._check_ramps()
        self._check_exits_reachable()

    @classmethod
    def from_config(cls, config: Mapping[str, Any], road) -> "TaskSpec | None":
        """The task of an env config on its road (None without one)."""
        settings = task_settings(config.get("task"), int(road.lanes))
        return None if settings is None else cls(settings, road.length, road.lanes, road.lane_width)

    @property
    def has_route(self) -> bool:
        return bool(self.exits)

    # --- checks that need the loop -----------------------------------------------------------------

    def closed(self, lane: int, s: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether stations ``s`` lie on a closure of ``lane`` (grown by ``margin`` m at both ends)."""
        s = np.asarray(s, dtype=np.float64)
        out = np.zeros(s.shape, dtype=bool)
        for c in self.closures:
            if c.lane == lane:
                into = np.mod(s - c.start + margin, self.loop_length)
                out |= into <= c.length + 2.0 * margin
        return out

    def _check_open_lane(self) -> None:
        grid = np.arange(0.0, self.loop_length, 1.0)
        shut = np.ones(grid.shape, dtype=bool)
        for lane in range(self.lanes):
            shut &= self.closed(lane, grid)
        if shut.any():
            where = float(grid[np.argmax(shut)])
            raise ConfigError(f"task.closures: every lane is closed at s = {where:.0f} m; leave one lane open "
                              "everywhere")

    def ramp_sections(self) -> list[tuple[float, float, str]]:
        """The stretches along the edge the ramps take: (start, length, the key that sets it) of each
        acceleration lane with its taper and each deceleration lane."""
        return ([(r.s, r.length + r.taper, f"task.on_ramps[{i}]") for i, r in enumerate(self.on_ramps)]
                + [((r.s - r.length) % self.loop_length, r.length, f"task.off_ramps[{i}]")
                   for i, r in enumerate(self.off_ramps)])

    def _check_ramps(self) -> None:
        L, edge = self.loop_length, self.lanes - 1
        for i, r in enumerate(self.on_ramps):
            require(r.s < L, f"task.on_ramps[{i}].s", f"must lie on the loop, in [0, {L:.1f}) m, got {r.s!r}")
        for i, r in enumerate(self.off_ramps):
            require(r.s < L, f"task.off_ramps[{i}].s", f"must lie on the loop, in [0, {L:.1f}) m, got {r.s!r}")
            require(r.approach < L, f"task.off_ramps[{i}].approach",
                    f"must be shorter than the loop ({L:.1f} m), got {r.approach!r}")
        sections = self.ramp_sections()
        for a, (start, length, key) in enumerate(sections):
            require(length < L, key, f"its lanes ({length:g} m) must be shorter than the loop ({L:.1f} m)")
            along = np.mod(start + np.arange(0.0, length + 1.0, 1.0), L)
            require(not self.closed(edge, along).any(), key,
                    f"its lanes ({start:g} m on for {length:g} m) lie beside a closure of the edge lane {edge}")
            for other_start, other_length, other_key in sections[a + 1:]:
                into = np.mod(along - other_start, L)
                require(not (into <= other_length).any(), key, f"its lanes overlap those of {other_key}")

    def ramp_lane_closures(self, ramp_lane: int) -> list[Closure]:
        """The ramp lane as closures: closed everywhere but along the ramps' acceleration and
        deceleration lanes, each acceleration lane's closed stretch beginning with its taper (whose
        blocks end it; nobody drives on beyond a deceleration lane, so no blocks there)."""
        L = self.loop_length
        open_lanes = sorted([(r.s, r.length, r.taper) for r in self.on_ramps]
                            + [((r.s - r.length) % L, r.length, 0.0) for r in self.off_ramps])
        out = []
        for j, (start, length, taper) in enumerate(open_lanes):
            end = start + length
            next_start = open_lanes[(j + 1) % len(open_lanes)][0]
            span = (next_start - end) % L or L - length  # one ramp alone: closed round the rest of the loop
            out.append(Closure(ramp_lane, end % L, span, taper, 0.0))
        return out

    def _check_exits_reachable(self) -> None:
        for i, e in enumerate(self.exits):
            zone = np.mod(e.s - np.arange(0.0, e.zone + 1.0, 1.0), self.loop_length)
            require(not self.closed(e.lane, zone).any(), f"task.exits[{i}]",
                    f"its zone ({e.zone:g} m before s = {e.s:g} m) lies on a closure of its lane {e.lane}")
        if self.start is not None:
            first = self.exits[0]
            low, high = self.start["distance"]
            require(high < self.loop_length, "task.start.distance",
                    f"must stay shorter than the loop ({self.loop_length:.1f} m), got {self.start['distance']!r}")
            starts = np.mod(first.s - np.linspace(low, high, 64), self.loop_length)
            for lane in self.start_lanes():
                require(not self.closed(lane, starts, margin=50.0).any(), "task.start",
                        f"a start {low:g}-{high:g} m before task.exits[0] in lane {lane} can lie on (or within "
                        "50 m of) a closure of that lane")

    def start_lanes(self) -> list[int]:
        lanes = self.start["lanes"] if self.start is not None else None
        return list(range(self.lanes)) if lanes is None else list(lanes)

    # --- the episode's start --------------------------------------------------------------------------

    def draw_start(self, rng: np.random.Generator) -> tuple[float, int] | None:
        """(s, lane) of the ego at reset, drawn from ``task.start`` (None: the config's ``ego``)."""
        if self.start is None:
            return None
        low, high = self.start["distance"]
        distance = float(rng.uniform(low, high))
        lanes = self.start_lanes()
        lane = int(lanes[int(rng.integers(len(lanes)))])
        return float(np.mod(self.exits[0].s - distance, self.loop_length)), lane

    def check_ego_start(self, s: float, lane: int) -> None:
        """The ego must not start on (or right behind) a closure of its lane."""
        require(not bool(self.closed(lane, np.array([s]), margin=50.0)[0]), "ego.initial_s",
                f"the ego starts on (or within 50 m of) a closure of its lane {lane} at s = {s:.1f} m")

    # --- the blocks ------------------------------------------------------------------------------------

    def blocks(self, lane_width: float, closures: tuple[Closure, ...] | None = None,
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The stationary blocks that close the lanes (the task's closures, or those given): (s, lane,
        length, width) arrays, ``block_length`` apart along each closure; each block is a little
        longer than its share (so neighbours overlap on curves) and ``block_clearance`` narrower
        than the lane on either side, the taper's widening from a third of that to all of it."""
        s, lane, length, width = [], [], [], []
        full = lane_width - 2.0 * float(self.settings["block_clearance"])
        for c in self.closures if closures is None else closures:
            n = max(int(math.ceil(c.length / self.settings["block_length"])), 1)
            share = c.length / n
            centre = c.start + (np.arange(n) + 0.5) * share
            into = centre - c.start
            ramp = np.ones(n) if c.taper <= 0.0 else np.clip(into / c.taper, 0.0, 1.0)
            s.append(np.mod(centre, self.loop_length))
            lane.append(np.full(n, c.lane, dtype=np.int64))
            length.append(np.full(n, 1.1 * share))
            width.append(full * (1.0 + 2.0 * ramp) / 3.0)
        if not s:
            return np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0)
        return np.concatenate(s), np.concatenate(lane), np.concatenate(length), np.concatenate(width)

    # --- what the driver is told ---------------------------------------------------------------------

    def closures_near(self, ego_s: float, lane: int) -> list[dict]:
        """The closures announced to an ego at ``ego_s``: ahead within their ``announce`` distance,
        or alongside; each with its lane, the lane relative to the ego's, and the distances [m] to
        its start (0 once alongside) and its end."""
        near = []
        for c in self.closures:
            to_start = (c.start - ego_s) % self.loop_length
            inside = to_start > self.loop_length - c.length  # alongside: the start is behind, the end ahead
            if inside:
                to_end = to_start + c.length - self.loop_length
                to_start = 0.0
            else:
                to_end = to_start + c.length
            if inside or to_start <= c.announce:
                near.append({"lane": c.lane, "relative_lane": c.lane - lane, "distance": float(to_start),
                             "end": float(to_end)})
        return sorted(near, key=lambda item: item["distance"])


class RouteBook:
    """One episode's book of the route: where each exit will next be passed (in metres of the
    ego's progress since reset), whether the ego has kept to its lane in the zone so far, and the
    exits taken and missed."""

    def __init__(self, spec: TaskSpec, start_s: float) -> None:
        self.spec = spec
        L = spec.loop_length
        first = np.array([(e.s - start_s) % L for e in spec.exits])
        self.next_pass = np.where(first <= 0.0, L, first)
        self.first_pass = float(self.next_pass.min()) if len(first) else math.inf  # m to the first exit met
        self.kept_lane = np.ones(len(spec.exits), dtype=bool)
        self.misses = 0
        self.taken: int | None = None     # the exit taken (index into spec.exits)
        self.time_to_goal: float | None = None

    @property
    def failed(self) -> bool:
        return self.misses >= self.spec.max_misses

    def update(self, progress: float, lane: int, time: float) -> tuple[bool, int]:
        """The ego is ``progress`` metres on since reset, in ``lane``, at ``time``: (an exit taken
        now, exits missed now)."""
        missed = 0
        for i, e in enumerate(self.spec.exits):
            to_go = self.next_pass[i] - progress
            if 0.0 < to_go <= e.zone and lane != e.lane:
                self.kept_lane[i] = False
            if to_go <= 0.0 and self.taken is None:
                if self.kept_lane[i] and lane == e.lane:
                    self.taken, self.time_to_goal = i, float(time)
                    return True, missed
                missed += 1
                self.misses += 1
                self.next_pass[i] += self.spec.loop_length
                self.kept_lane[i] = True
        return False, missed

    def next_exit(self, progress: float) -> tuple[Exit, float] | None:
        """The exit the ego reaches next and the metres to it."""
        if not self.spec.exits or self.taken is not None:
            return None
        i = int(np.argmin(self.next_pass))
        return self.spec.exits[i], float(self.next_pass[i] - progress)

    def view(self, progress: float, lane: int) -> dict | None:
        """``info["task"]["exit"]``: the next exit's distance [m] and zone [m], its lane, the lane changes to it
        (negative: leftwards), whether the ego is in its zone, and the misses left."""
        nxt = self.next_exit(progress)
        if nxt is None:
            return None
        e, distance = nxt
        return {"distance": distance, "zone": e.zone, "lane": e.lane, "lanes_to_go": e.lane - lane, "side": e.side,
                "in_zone": bool(distance <= e.zone), "misses_left": self.spec.max_misses - self.misses}


def task_features(view: Mapping[str, Any] | None, lanes: int, exit_range: float, closure_range: float) -> np.ndarray:
    """The task's entries of the scene observation (``TASK_FEATURES`` of them, in [−1, 1]):

    | index | meaning (none: the value given) |
    |---|---|
    | 0 | a route: +1, else −1 |
    | 1 | the next exit's distance: 2·min(d, exit_range)/exit_range − 1 (none: 1) |
    | 2 | lane changes to its lane / (lanes − 1), negative leftwards (none: 0) |
    | 3 | in its zone: +1, else −1 |
    | 4, 6, 8 | the left / own / right lane's next closure: distance to its start, 2·min(d, R)/R − 1 (none: 1) |
    | 5, 7, 9 | the metres to its end, the same scale (none: −1) |

    with R = ``closure_range``.
    """
    out = np.array([-1.0, 1.0, 0.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
    if view is None:
        return out
    exit_view = view.get("exit")
    if exit_view is not None:
        out[0] = 1.0
        out[1] = 2.0 * min(max(exit_view["distance"], 0.0), exit_range) / exit_range - 1.0
        out[2] = exit_view["lanes_to_go"] / max(lanes - 1, 1)
        out[3] = 1.0 if exit_view["in_zone"] else -1.0
    for closure in view.get("closures", ()):
        rel = closure["relative_lane"]
        if -1 <= rel <= 1:
            i = 4 + 2 * (rel + 1)
            if out[i] == 1.0:  # the nearest per lane (they come sorted by distance)
                out[i] = 2.0 * min(closure["distance"], closure_range) / closure_range - 1.0
                out[i + 1] = 2.0 * min(closure["end"], closure_range) / closure_range - 1.0
    return np.clip(out, -1.0, 1.0)
