"""What the rule-based drivers perceive: the reported cars, sorted by lane, where they will be.

The FSM and MOBIL decide from the same things: ``info["scene"]`` (per relative lane −1 left,
0 own, +1 right: its leader, follower and flow ahead, gaps bumper to bumper), the ego's
``speed``, ``vehicle_size``, ``speed_limit``, ``in_manoeuvre`` and ``reuse_time``, and where a
scenario has a task its road signs (``info["task"]``: the route's next exit, the lane closures
announced ahead). This module reads them once, into a :class:`Perception`, for both.

*Prediction to the reuse time* (``seed/path-planning-design.md`` §6 step 1): a new trajectory
can only start ``reuse_time`` seconds from now (the points already sent are driven first), so
every reported car is moved to that moment at constant speed, and so is the ego. A car is kept as
its signed centre offset ``x_b − x_E`` along the lane, so the design's inequalities read
literally: with ``half = ½L_E + ½L_b``, B is *ahead* when ``x_b − x_E > half``, *alongside*
("slightly" behind) when ``|x_b − x_E| ≤ half`` and *behind* when ``x_b − x_E < −half``; the
bumper-to-bumper gap ``|x_b − x_E| − half`` is the numerator of the design's TTC and TIV.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

RELATIVE_LANES = (-1, 0, 1)
"""The scene's lanes, relative to the ego's: left, own, right."""


@dataclass(frozen=True)
class Car:
    """One reported car, predicted to the moment the new trajectory starts."""

    offset: float   # m, x_b − x_E along the lane (centre to centre)
    speed: float    # m/s
    length: float   # m
    half: float     # m, ½L_E + ½L_b

    @property
    def gap(self) -> float:
        """Bumper to bumper (negative: overlapping)."""
        return abs(self.offset) - self.half

    @property
    def ahead(self) -> bool:
        return self.offset > self.half

    @property
    def behind(self) -> bool:
        return self.offset < -self.half


@dataclass
class Lane:
    """The cars of one relative lane, sorted by where they are."""

    exists: bool
    ahead: list[Car] = field(default_factory=list)     # nearest first
    alongside: list[Car] = field(default_factory=list)
    behind: list[Car] = field(default_factory=list)    # nearest first

    @property
    def leader(self) -> Car | None:
        return self.ahead[0] if self.ahead else None

    @property
    def follower(self) -> Car | None:
        return self.behind[0] if self.behind else None


def predict_lane(scene_lane: Mapping[str, Any], v_ego: float, ego_length: float, tau: float) -> Lane:
    """Sort one lane's reported cars into ahead / alongside / behind, ``tau`` seconds from now.

    The scene may report a car twice (as the leader and in the flow); it is counted once, told
    apart by its ``(s, d)``.
    """
    if not scene_lane.get("exists", False):
        return Lane(False)
    reported: list[tuple[Mapping[str, Any], float]] = []
    seen: set[tuple[float, float]] = set()
    for n in [*scene_lane.get("flow", []), scene_lane.get("leader")]:
        if n is not None and (n["s"], n["d"]) not in seen:
            seen.add((n["s"], n["d"]))
            reported.append((n, +1.0))
    follower = scene_lane.get("follower")
    if follower is not None and (follower["s"], follower["d"]) not in seen:
        reported.append((follower, -1.0))
    lane = Lane(True)
    for n, sign in reported:
        half = 0.5 * (ego_length + float(n["length"]))
        offset = sign * (float(n["gap"]) + half) + (float(n["speed"]) - v_ego) * tau
        car = Car(offset, float(n["speed"]), float(n["length"]), half)
        (lane.ahead if car.ahead else lane.behind if car.behind else lane.alongside).append(car)
    lane.ahead.sort(key=lambda c: c.offset)
    lane.behind.sort(key=lambda c: -c.offset)
    return lane


@dataclass(frozen=True)
class Perception:
    """The ego's own state and the three relative lanes, predicted ``prediction_time`` ahead."""

    speed: float             # m/s, V_E
    ego_length: float        # m, L_E
    speed_limit: float       # m/s, the road's limit
    in_manoeuvre: bool       # a lane change is under way
    prediction_time: float   # s, how far ahead the cars were moved (the reuse time, or 0)
    lanes: dict[int, Lane]   # by relative lane: −1 left, 0 own, +1 right
    task: "TaskSeen | None" = None  # the route's exit and the closures announced (None: no task)

    @property
    def own(self) -> Lane:
        return self.lanes[0]

    def capped(self, desired_speed: float | None) -> float:
        """A driver's desired speed, never above the limit; None means the limit itself."""
        return min(float(desired_speed or self.speed_limit), self.speed_limit)


def perceive(info: Mapping[str, Any], predict_to_reuse_time: bool = True) -> Perception:
    """Read ``info`` (the env's step info) into a :class:`Perception`; with
    ``predict_to_reuse_time`` every car is moved to when the new trajectory can start."""
    try:
        v_ego = float(info["speed"])
        ego_length = float(info["vehicle_size"][0])
        tau = float(info["reuse_time"]) if predict_to_reuse_time else 0.0
        scene = info["scene"]
        lanes = {rel: predict_lane(scene[rel], v_ego, ego_length, tau) for rel in RELATIVE_LANES}
        return Perception(v_ego, ego_length, float(info["speed_limit"]), bool(info["in_manoeuvre"]), tau, lanes,
                          read_task(info.get("task")))
    except (KeyError, TypeError):
        missing = _missing_keys(info)
        if not missing:
            raise
        raise ValueError(f"the driver reads the env's info, which lacks {', '.join(map(repr, missing))}: pass it "
                         "the info that HighwayLoop-v0's reset() or step() returned") from None


INFO_KEYS = ("speed", "vehicle_size", "reuse_time", "scene", "speed_limit", "in_manoeuvre")
"""The keys of the env's ``info`` that :func:`perceive` reads (``scene`` per relative lane)."""


def _missing_keys(info: Any) -> list[str]:
    """The :data:`INFO_KEYS` (and ``scene[-1|0|1]``) that ``info`` lacks; all of them if it is no mapping."""
    if not isinstance(info, Mapping):
        return list(INFO_KEYS)
    missing = [key for key in INFO_KEYS if key not in info]
    scene = info.get("scene")
    if isinstance(scene, Mapping):
        missing += [f"scene[{rel}]" for rel in RELATIVE_LANES if rel not in scene]
    return missing


@dataclass(frozen=True)
class TaskSeen:
    """What the road signs and the route tell the driver (``info["task"]``, :mod:`envs.task`)."""

    exit_distance: float | None   # m to the next exit point of the route (None: no route)
    exit_zone: float              # m before it in which the ego must keep to the exit lane
    lanes_to_go: int              # lane changes to the exit lane (negative: leftwards)
    closures: tuple[Mapping[str, Any], ...]  # announced: relative_lane, distance (0 alongside), end [m]

    @property
    def to_zone(self) -> float | None:
        """m to where the exit's zone begins (None: no route)."""
        return None if self.exit_distance is None else self.exit_distance - self.exit_zone

    def closed_within(self, rel: int, reach: float) -> bool:
        """Whether the lane on side ``rel`` is closed within ``reach`` metres ahead (or alongside)."""
        return any(c["relative_lane"] == rel and c["distance"] <= reach for c in self.closures)


def read_task(task: Mapping[str, Any] | None) -> TaskSeen | None:
    """``info["task"]`` as a :class:`TaskSeen` (None: the scenario has no task)."""
    if task is None:
        return None
    exit_view = task.get("exit")
    if exit_view is None:
        return TaskSeen(None, 0.0, 0, tuple(task.get("closures", ())))
    return TaskSeen(float(exit_view["distance"]), float(exit_view["zone"]), int(exit_view["lanes_to_go"]),
                    tuple(task.get("closures", ())))
