"""Behaviours: the agent's action space, and what each behaviour asks of the executor.

An agent chooses one of five behaviours (the states of the design's FSM). Here each becomes a
*goal* for the planner: the lane to end in, the speed to aim for, and whether to follow that
lane's leader. The planner then searches jerk-minimising trajectories around that goal. A lane
change in progress is a *manoeuvre*.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class Behaviour(IntEnum):
    """The action space ``Discrete(5)``; numbers are part of the public contract."""

    ACC = 0                        # keep lane, adaptive cruise control
    ACCEL_LANE_CHANGE_LEFT = 1     # change lane left while reaching a target speed
    ACCEL_LANE_CHANGE_RIGHT = 2
    LANE_CHANGE_LEFT = 3           # change lane left at constant speed
    LANE_CHANGE_RIGHT = 4

    @property
    def lane_shift(self) -> int:
        """−1 for a change to the left (towards the yellow line), +1 right, 0 keep lane."""
        return _LANE_SHIFT[int(self)]

    @property
    def accelerating(self) -> bool:
        return self in (Behaviour.ACCEL_LANE_CHANGE_LEFT, Behaviour.ACCEL_LANE_CHANGE_RIGHT)

    @property
    def is_lane_change(self) -> bool:
        return self.lane_shift != 0


_LANE_SHIFT = (0, -1, 1, -1, 1)  # by action number


def lane_change(shift: int, accelerating: bool) -> Behaviour:
    """The lane-change behaviour to the side ``shift`` (−1 left, +1 right)."""
    if shift < 0:
        return Behaviour.ACCEL_LANE_CHANGE_LEFT if accelerating else Behaviour.LANE_CHANGE_LEFT
    return Behaviour.ACCEL_LANE_CHANGE_RIGHT if accelerating else Behaviour.LANE_CHANGE_RIGHT


def as_behaviour(action) -> Behaviour:
    """An action (int, numpy integer or Behaviour) as a Behaviour; ValueError if out of range."""
    try:
        value = int(action)
    except (TypeError, ValueError):
        raise ValueError(f"action must be an integer in 0..4 (envs.Behaviour), got {action!r}") from None
    if value != action or not 0 <= value < len(Behaviour):
        raise ValueError(f"action must be an integer in 0..4 (envs.Behaviour), got {action!r}")
    return Behaviour(value)


@dataclass(frozen=True)
class Goal:
    """What the executor is asked to reach."""

    behaviour: Behaviour
    lane: int                  # lane to end in
    target_speed: float        # m/s, Cartesian
    keep_speed: bool = False   # a plain lane change: hold the current speed


@dataclass(frozen=True)
class Manoeuvre:
    """A lane change in progress: carried through by later decisions until it is complete."""

    from_lane: int           # the lane it left (the home lane until it is complete)
    to_lane: int             # the lane it ends in
    behaviour: Behaviour     # the behaviour that began it

    @property
    def shift(self) -> int:
        """−1 for a change to the left, +1 to the right."""
        return (self.to_lane > self.from_lane) - (self.to_lane < self.from_lane)
