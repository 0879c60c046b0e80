"""The TTC/TIV finite-state machine of ``seed/path-planning-design.md`` (§4 and §6), as an agent.

The FSM decides only from what the sensors report: ``info["scene"]`` (per relative lane −1 left,
0 own, +1 right: leader, follower and the lane's flow ahead), the ego's ``speed``, ``lane``,
``vehicle_size``, ``in_manoeuvre``, ``reuse_time`` and ``speed_limit``. Its three states are the
design's: Adaptive Cruise Control (``Behaviour.ACC``), Acceleration Lane Change left/right
(``ACCEL_LANE_CHANGE_*``) and Non-Acceleration ("normal") Lane Change left/right
(``LANE_CHANGE_*``).

How one decision is made
------------------------
1. *Perceive and predict* (§6 step 1, ``agents.perception``): the new trajectory can only start
   ``reuse_time`` seconds from now, so every reported car is moved to that moment at constant
   speed, and so is the ego. Every check below uses the predicted positions, as signed centre
   offsets ``x_b − x_E``: with ``half = ½L_E + ½L_b``, B is *ahead* when ``x_b − x_E > half``,
   *"slightly" behind* (alongside) when ``|x_b − x_E| ≤ half`` and *far behind* when
   ``x_b − x_E < −half``; the bumper-to-bumper gap ``|x_b − x_E| − half`` is the numerator of the
   design's TTC and TIV.
2. *Is vehicle A a constraint?* A (the own-lane leader) must be within a look-ahead
   (``constraint.lookahead_distance`` + ``lookahead_time``·V_E) and the own lane's *prospect*
   (below) must be under V_des by ``constraint.margin``. Otherwise: ACC towards V_des.
3. *Each adjacent lane* that exists is run through the design's scenario list, with its nearest
   car behind as "B far behind" (the TTC/TIV test) and its nearest car ahead as "B ahead" (which
   sets the manoeuvre and its target speed). The first rule that applies names the case; each
   line is a row of ``B_ALONGSIDE``, ``B_FAR_BEHIND`` or ``B_AHEAD`` below:

   ========================  =====================================================================
   a car alongside           faster-1.2 / faster-2.2 / slower-2.2 (slower-1.1 if it is a slower
                             leader than A): wait (ACC behind A)
   faster car behind         TTC = gap/(V_b − V_E) > ``ttc_min``, TIV = gap/V_b > ``tiv_min`` and
                             V_b − V_a < V_Limit, else faster-1.4 / faster-2.4: wait
   car ahead (relevant)      faster, V_b > V_des: faster-1.1, normal lane change (keeps V_E)
                             faster, V_b ≤ V_des: faster-2.1, accelerating change to V_b
                             slower, V_b ≤ V_a:   slower-1.1, wait (the lane is worse)
                             slower, V_b > V_a:   slower-2.1, accelerating change to V_b
   car behind only           faster, V_b > V_des: faster-1.3, accelerating change to min(V_b, limit)
                             faster, V_b ≤ V_des: faster-2.3, accelerating change to V_des
                             slower, V_b < V_a:   slower-1.2, normal lane change
                             slower, V_b ≥ V_a:   slower-2.3, accelerating change to V_des
   nothing reported          free: normal lane change
   (a "normal" change becomes the accelerating one to V_des when V_E is well under V_des, below)
   ========================  =====================================================================

   Then the end of the manoeuvre is predicted (``manoeuvre_time`` T, the ego moving from V_E to
   its target speed linearly): the new leader must be at TIV > ``end_tiv_min`` (case 2.1's
   condition, applied to every change; see ``check_during`` below).
4. *Is the change worth it?* Only when the target lane's prospect beats the own lane's by
   ``min_gain``. Left has priority when both sides qualify (§1.1) unless the right one is better
   by ``right_gain_over_left``. One lane at a time; right passes are allowed.
5. *Mid-manoeuvre*: ACC, which the executor reads as "carry the change on". The design explains
   why there is no abort decision: going back half-way through a change, when the car in front
   cuts into the same lane, makes things worse; the executor's safety filter is the only one that
   may abort.

Additions to the design (all in ``configs/fsm.yaml``)
-----------------------------------------------------
- *The prospect of a lane* (``prospect.*``): the mean speed the ego could hold over ``horizon``
  seconds if it drove at V_des and then followed, at ``headway`` + ``min_gap``, each car the
  scene reports ahead in that lane (with ``use_flow``: all the flow cars, not only the nearest).
  It is what makes "vehicle A is a constraint" and "the adjacent lane is better" concrete, and
  the flow keeps the FSM out of a lane that is free for 40 m and blocked behind that.
- *Keep left* (``keep_left``): with no constraint ahead, the FSM moves one lane left when that
  lane's prospect is as good and the change passes every test above (case ``keep-left``). The
  design gives left changes priority; on the default loop (counter-clockwise, d to the right)
  lane 0 is also the inner lane, 25 m shorter per lap than lane 1.
- *The whole manoeuvre* (``check_during``): the end-of-manoeuvre TIV tests (new leader, and with
  ``end_check_follower`` the new follower) hold at every moment of the predicted change, not only
  at its end: a B that is 2 m ahead and pulling away passes the design's end test, but the
  executor would have to brake the ego hard during the change to keep its time gap.
- ``gap_margin`` metres off every gap before TTC/TIV (0 keeps the design's formulas; the default
  is the executor's standstill gap), and the TIV test also for a *slower* car behind.
- A normal (non-accelerating) change only when V_E ≥ V_des − ``plain_speed_tolerance`` (the
  design's cases assume V_E = V_des); a slower ego takes the accelerating change to V_des, the
  substitution the design allows in "slower, case 1.2".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping, NamedTuple, Sequence

import numpy as np

from agents.base import RuleBasedAgent
from agents.perception import Car, Lane, Perception, TaskSeen, perceive
from envs.planning.behaviour import Behaviour, lane_change
from envs.config import flag, load_yaml, number, resolve
from envs.sim.primitives import CLOSING_EPS, tiv, ttc


@dataclass(frozen=True)
class Decision:
    """What the FSM chose and why."""

    behaviour: Behaviour
    target_speed: float        # m/s: the speed the case sets (V_b, V_des, V_a, V_E or the limit)
    case: str                  # the design's case, e.g. "faster-1.3", or "acc-free", "in-manoeuvre"
    reason: str


@dataclass(frozen=True)
class Speeds:
    """The design's speeds for one decision, m/s."""

    ego: float       # V_E
    a: float         # V_a, vehicle A (the own-lane leader)
    desired: float   # V_des
    limit: float     # the road's speed limit

    @property
    def follow(self) -> float:
        """What waiting means: ACC behind A, at min(V_a, V_des)."""
        return min(self.a, self.desired)


class Refusal(NamedTuple):
    """Why a lane change is not taken: the case that refuses it and the reason."""

    case: str
    why: str


# --- the case table ------------------------------------------------------------------------------
# Each row is one case of the design's "Highway Generic Scenario" (§4): the speed (and position)
# conditions on vehicle B under which it applies, and what the ego does. The rows of a table
# partition the speeds, so exactly one applies; their order is the design's.

BCondition = Callable[[Car, Speeds], bool]
TargetSpeed = Callable[[Car | None, Speeds], float]


@dataclass(frozen=True)
class Wait:
    """A row whose answer is to stay in lane behind A (ACC at ``Speeds.follow``)."""

    case: str
    applies: BCondition
    why: str                   # the reason, a format string of ``b`` (the Car) and ``v`` (Speeds)


@dataclass(frozen=True)
class Change:
    """A row whose answer is a lane change with the target speed ``target(b, v)``."""

    case: str
    applies: BCondition
    target: TargetSpeed
    accelerating: bool = True  # False: the design's normal lane change (see FsmAgent._manoeuvre)
    refused: str = ""          # B far behind: the case when ``gap_test`` fails (1.3 → 1.4, ...)
    gap_test: Callable[[Car, Speeds, Mapping[str, Any]], str | None] | None = None


def keep_ego_speed(b: Car | None, v: Speeds) -> float:
    """The normal lane change's target: V_E."""
    return v.ego


def speed_of_b(b: Car | None, v: Speeds) -> float:
    """Follow B at its speed: V_E_final = V_b."""
    return b.speed


def speed_of_b_within_limit(b: Car | None, v: Speeds) -> float:
    """Lead B at its speed, but never above the limit: min(V_b, limit)."""
    return min(b.speed, v.limit)


def desired_speed(b: Car | None, v: Speeds) -> float:
    """V_E_final = V_des."""
    return v.desired


def faster_b_gap_test(b: Car, v: Speeds, cfg: Mapping[str, Any]) -> str | None:
    """Cases 1.3 / 2.3 against 1.4 / 2.4: TTC = gap/(V_b − V_E) > ``ttc_min``, TIV = gap/V_b >
    ``tiv_min`` and V_b − V_a < V_Limit; None when all hold, else the one that fails."""
    gap = b.gap - cfg["gap_margin"]
    b_ttc, b_tiv = ttc(gap, b.speed, v.ego), tiv(gap, b.speed)
    if b_ttc is not None and b_ttc <= cfg["ttc_min"]:
        return f"B behind closing in: TTC {b_ttc:.2f} s <= {cfg['ttc_min']} s"
    if b_tiv is not None and b_tiv <= cfg["tiv_min"]:
        return f"B behind too close: TIV {b_tiv:.2f} s <= {cfg['tiv_min']} s"
    v_rel_limit = float(cfg["relative_speed_limit"] or v.limit)
    if b.speed - v.a >= v_rel_limit:
        return f"V_b - V_a = {b.speed - v.a:.1f} m/s >= V_Limit {v_rel_limit:.1f} m/s"
    return None


def slower_b_gap_test(b: Car, v: Speeds, cfg: Mapping[str, Any]) -> str | None:
    """An addition to the design: the TIV test also for a *slower* car behind."""
    b_tiv = tiv(b.gap - cfg["gap_margin"], b.speed)
    if b_tiv is not None and b_tiv <= cfg["tiv_min"]:
        return f"slower B behind too close: TIV {b_tiv:.2f} s <= {cfg['tiv_min']} s"
    return None


_FASTER_ALONGSIDE = "B alongside ({b.offset:+.1f} m) and faster: let it pass"
_SLOWER_ALONGSIDE = "B alongside ({b.offset:+.1f} m) and slower: wait until it is behind"

B_ALONGSIDE: tuple[Wait, ...] = (
    # B "slightly" behind, |x_b − x_E| ≤ ½L_E + ½L_b: wait until it has passed (or is behind)
    Wait("faster-1.2", lambda b, v: b.speed > v.ego and b.speed > v.desired, _FASTER_ALONGSIDE),
    Wait("faster-2.2", lambda b, v: v.ego < b.speed <= v.desired, _FASTER_ALONGSIDE),
    # slower and leading (x_E ≤ x_b) and no faster than A: the lane is worse, stay behind A
    Wait("slower-1.1", lambda b, v: b.speed <= v.ego and b.offset >= 0 and b.speed <= v.a, _SLOWER_ALONGSIDE),
    Wait("slower-2.2", lambda b, v: b.speed <= v.ego and not (b.offset >= 0 and b.speed <= v.a), _SLOWER_ALONGSIDE),
)

B_FAR_BEHIND: tuple[Change, ...] = (
    # B far behind, x_b − x_E < −(½L_E + ½L_b): a change if the gap test holds, else wait
    Change("faster-1.3", lambda b, v: b.speed > v.ego and b.speed > v.desired, speed_of_b_within_limit,
           refused="faster-1.4", gap_test=faster_b_gap_test),
    Change("faster-2.3", lambda b, v: v.ego < b.speed <= v.desired, desired_speed,
           refused="faster-2.4", gap_test=faster_b_gap_test),
    Change("slower-1.2", lambda b, v: b.speed <= v.ego and b.speed < v.a, keep_ego_speed, accelerating=False,
           refused="slower-1.2", gap_test=slower_b_gap_test),
    Change("slower-2.3", lambda b, v: v.a <= b.speed <= v.ego, desired_speed,
           refused="slower-2.3", gap_test=slower_b_gap_test),
)

B_AHEAD: tuple[Change | Wait, ...] = (
    # B ahead, x_b − x_E > ½L_E + ½L_b (and within the relevance distance): it sets the target
    Change("faster-1.1", lambda b, v: b.speed > v.ego and b.speed > v.desired, keep_ego_speed, accelerating=False),
    Change("faster-2.1", lambda b, v: v.ego < b.speed <= v.desired, speed_of_b),
    Wait("slower-1.1", lambda b, v: b.speed <= v.ego and b.speed <= v.a,
         "B ahead ({b.speed:.1f} m/s) is slower than A ({v.a:.1f} m/s)"),
    Change("slower-2.1", lambda b, v: v.a < b.speed <= v.ego, speed_of_b),
)

FREE = Change("free", lambda b, v: True, keep_ego_speed, accelerating=False)
"""No car reported in the target lane: a normal lane change."""


# --- the task's rows (a route's exit, lane closures) ---------------------------------------------
# Before the design's cases, a task may make a lane change *mandatory* (leave a closed lane, head
# for the exit lane) or forbid one (into a closed lane, away from the exit lane). A mandatory
# change passes the design's safety gates (B alongside, B far behind, the new leader's TIV during
# the manoeuvre) but not its preferences (a slower B ahead is followed, not a reason to stay).

@dataclass(frozen=True)
class TaskRow:
    """A row of the task's table: when it applies, and the sides it changes to, in order of
    preference (none: hold the lane with ACC)."""

    case: str
    applies: Callable[[TaskSeen, Perception, Mapping[str, Any]], bool]
    sides: Callable[[TaskSeen, Perception, Mapping[str, Any]], tuple[int, ...]]
    why: str


def route_reach(lanes: int, speed: float, cfg: Mapping[str, Any]) -> float:
    """Metres before the exit's zone at which the changes towards the exit lane begin, for
    ``lanes`` lane changes at ``speed``: ``base_distance + lanes × (lane_distance + lane_time × v)``."""
    r = cfg["route"]
    return r["base_distance"] + abs(lanes) * (r["lane_distance"] + r["lane_time"] * speed)


def closure_reach(speed: float, cfg: Mapping[str, Any]) -> float:
    """Metres ahead within which a closure of the own lane makes leaving it mandatory."""
    c = cfg["closure"]
    return c["leave_distance"] + c["leave_time"] * speed


def _closure_ahead(task: TaskSeen, seen: Perception, cfg: Mapping[str, Any]) -> bool:
    return task.closed_within(0, closure_reach(seen.speed, cfg))


def _exit_due(task: TaskSeen, seen: Perception, cfg: Mapping[str, Any]) -> bool:
    return task.to_zone is not None and task.lanes_to_go != 0 \
        and task.to_zone <= route_reach(task.lanes_to_go, seen.speed, cfg)


def _exit_lane_held(task: TaskSeen, seen: Perception, cfg: Mapping[str, Any]) -> bool:
    return task.to_zone is not None and task.lanes_to_go == 0 and task.to_zone <= route_reach(1, seen.speed, cfg)


def _open_sides(task: TaskSeen, seen: Perception, cfg: Mapping[str, Any]) -> tuple[int, ...]:
    """The adjacent lanes not closed ahead: towards the exit lane first, then left before right."""
    avoid = cfg["closure"]["avoid_distance"]
    first = (1, -1) if task.lanes_to_go > 0 else (-1, 1)
    return tuple(rel for rel in first if seen.lanes[rel].exists and not task.closed_within(rel, avoid))


def _towards_exit(task: TaskSeen, seen: Perception, cfg: Mapping[str, Any]) -> tuple[int, ...]:
    rel = 1 if task.lanes_to_go > 0 else -1
    return () if task.closed_within(rel, cfg["closure"]["avoid_distance"]) else (rel,)


TASK_ROWS: tuple[TaskRow, ...] = (
    TaskRow("closure-leave", _closure_ahead, _open_sides, "the own lane is closed ahead: leave it"),
    TaskRow("exit-approach", _exit_due, _towards_exit, "the exit comes: head for its lane"),
    TaskRow("exit-hold", _exit_lane_held, lambda task, seen, cfg: (), "in the exit lane before the exit: keep it"),
)
"""The task's rows, first match wins: leave a closed lane, head for the exit lane, keep it. The
design's own decision then passes two vetoes (:meth:`FsmAgent._task_veto`): no change into a lane
closed within ``closure.avoid_distance`` (case ``closure-avoid``), and none away from the exit lane
once the exit is within the reach of one more lane change than it needs (``exit-keep``)."""


def case_row(rows: Sequence[Change | Wait], b: Car, v: Speeds) -> Change | Wait:
    """The row of ``rows`` that applies to vehicle B."""
    return next(row for row in rows if row.applies(b, v))


def _first_breach(time_gap: np.ndarray, limit: float, times: np.ndarray, T: float) -> str | None:
    """Where the TIVs ``time_gap`` over ``times`` are least, if that is not above ``limit``."""
    k = int(np.argmin(time_gap))
    if not time_gap[k] <= limit:
        return None
    when = "at the end of the change" if times[k] == T else f"{times[k]:.1f} s into the change"
    return f"{when}: TIV {time_gap[k]:.2f} s <= {limit} s"


# --- configuration ---------------------------------------------------------------------------------

FSM_SCHEMA = {
    "desired_speed": number(gt=0, null=True),           # m/s; null = the speed limit
    "relative_speed_limit": number(gt=0, null=True),    # m/s; null = the speed limit
    "ttc_min": number(ge=0), "tiv_min": number(ge=0), "end_tiv_min": number(ge=0),
    "manoeuvre_time": number(gt=0),
    "predict_to_reuse_time": flag(),
    "gap_margin": number(ge=0),
    "end_check_follower": flag(), "check_during": flag(),
    "plain_speed_tolerance": number(ge=0),
    "prospect.use_flow": flag(), "prospect.horizon": number(gt=0),
    "prospect.headway": number(ge=0), "prospect.min_gap": number(ge=0),
    "constraint.*": number(ge=0),
    "min_gain": number(ge=0), "right_gain_over_left": number(ge=0),
    "leader_relevance_distance": number(ge=0), "leader_relevance_time": number(ge=0),
    "keep_left.enabled": flag(), "keep_left.tolerance": number(ge=0),
    "route.*": number(ge=0), "closure.*": number(ge=0),
}
"""Every key of ``configs/fsm.yaml`` and what it allows."""


def fsm_config(overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """``configs/fsm.yaml`` with ``overrides`` merged and checked (ConfigError naming the key)."""
    return resolve(load_yaml("fsm.yaml"), overrides, FSM_SCHEMA, where="fsm")


# --- the agent -------------------------------------------------------------------------------------

class FsmAgent(RuleBasedAgent):
    """The design's TTC/TIV FSM: ``decide(info) -> Decision``; ``act`` returns its behaviour."""

    name = "fsm"

    configure = staticmethod(fsm_config)

    def decide(self, info: Mapping[str, Any]) -> Decision:
        """One decision from ``info`` (the scene and the ego's own state) alone."""
        seen = perceive(info, self.config["predict_to_reuse_time"])
        v_des = seen.capped(self.config["desired_speed"])
        if seen.in_manoeuvre:
            return Decision(Behaviour.ACC, v_des, "in-manoeuvre",
                            "a lane change is under way: carry it through (no abort decision)")
        a = seen.own.leader
        if seen.task is not None:
            row = next((r for r in TASK_ROWS if r.applies(seen.task, seen, self.config)), None)
            if row is not None:
                speeds = Speeds(seen.speed, a.speed if a is not None else v_des, v_des, seen.speed_limit)
                return self._task_row(row, seen, speeds)
        p_own = self._prospect(seen.own, v_des)
        if not self._a_is_constraint(a, seen.speed, v_des, p_own):
            decision = self._cruise(seen, a, v_des, p_own)
        else:
            decision = self._pass_a(seen, Speeds(seen.speed, a.speed, v_des, seen.speed_limit), p_own)
        return decision if seen.task is None else self._task_veto(decision, seen, v_des)

    # --- the task's rows ------------------------------------------------------------------------

    def _task_row(self, row: TaskRow, seen: Perception, v: Speeds) -> Decision:
        """A mandatory change to the first of the row's sides whose gates pass, else ACC (wait)."""
        refusals = []
        for rel in row.sides(seen.task, seen, self.config):
            decision = self._mandatory_side(rel, seen.lanes[rel], v)
            if decision.behaviour != Behaviour.ACC:
                return Decision(decision.behaviour, decision.target_speed, f"{row.case}/{decision.case}",
                                f"{row.why}: {decision.reason}")
            refusals.append(decision.reason)
        case = row.case if not refusals else f"{row.case}-wait"
        reason = row.why if not refusals else f"{row.why}, but wait: {'; '.join(refusals)}"
        return Decision(Behaviour.ACC, v.follow, case, reason)

    def _mandatory_side(self, rel: int, lane: Lane, v: Speeds) -> Decision:
        """The design's safety gates for a change to side ``rel``; its preferences do not refuse
        a mandatory change (a slower B ahead is followed at its speed)."""
        side = "left" if rel < 0 else "right"
        refusal = self._b_alongside(lane, v) or self._b_far_behind_too_close(lane, v)
        if refusal is None:
            row, b = self._manoeuvre_row(lane, v)
            if isinstance(row, Wait):
                behaviour, target, case = lane_change(rel, True), b.speed, f"mandatory-{row.case}"
            else:
                (behaviour, target), case = self._manoeuvre(rel, row, b, v), row.case
            refusal = self._during_manoeuvre(case, lane, v, target)
            if refusal is None:
                return Decision(behaviour, target, case, f"{side}: mandatory lane change, target {target:.1f} m/s")
        return Decision(Behaviour.ACC, v.follow, refusal.case, f"{side}: {refusal.why}")

    def _task_veto(self, decision: Decision, seen: Perception, v_des: float) -> Decision:
        """The design's decision unless it changes into a lane closed ahead, or away from the
        exit lane when the exit is near."""
        rel = decision.behaviour.lane_shift
        if rel == 0:
            return decision
        task, cfg = seen.task, self.config
        if task.closed_within(rel, cfg["closure"]["avoid_distance"]):
            return Decision(Behaviour.ACC, v_des, "closure-avoid",
                            f"{decision.case} refused: that lane is closed ahead")
        away = task.to_zone is not None and abs(task.lanes_to_go - rel) > abs(task.lanes_to_go)
        if away and task.to_zone <= route_reach(abs(task.lanes_to_go) + 1, seen.speed, cfg):
            return Decision(Behaviour.ACC, v_des, "exit-keep", f"{decision.case} refused: it leads away from the exit")
        return decision

    # --- step 2: is vehicle A a constraint? ----------------------------------------------------

    def _a_is_constraint(self, a: Car | None, v_e: float, v_des: float, p_own: float) -> bool:
        """A is near (within the look-ahead) and the own lane's prospect is under V_des by a margin."""
        cons = self.config["constraint"]
        reach = cons["lookahead_distance"] + cons["lookahead_time"] * v_e
        return not (a is None or a.gap > reach or p_own >= v_des - cons["margin"])

    def _cruise(self, seen: Perception, a: Car | None, v_des: float, p_own: float) -> Decision:
        """No constraint ahead: ACC towards V_des, or keep left."""
        home = self._keep_left(seen, a, v_des, p_own)
        if home is not None:
            return home
        why = ("no vehicle A ahead" if a is None else
               f"vehicle A is no constraint (gap {a.gap:.1f} m, lane prospect {p_own:.1f} m/s)")
        return Decision(Behaviour.ACC, v_des, "acc-free", f"{why}: cruise at V_des")

    def _keep_left(self, seen: Perception, a: Car | None, v_des: float, p_own: float) -> Decision | None:
        """With no constraint ahead, move one lane left when that lane is as good and the change is safe."""
        kl = self.config["keep_left"]
        left = seen.lanes[-1]
        if not kl["enabled"] or not left.exists:
            return None
        if self._prospect(left, v_des) < p_own - kl["tolerance"]:
            return None
        v = Speeds(seen.speed, a.speed if a is not None else v_des, v_des, seen.speed_limit)
        decision = self._side(-1, left, v)
        if decision.behaviour == Behaviour.ACC:
            return None
        return Decision(decision.behaviour, decision.target_speed, "keep-left",
                        f"no constraint ahead and the left lane is as good ({decision.case}): {decision.reason}")

    # --- steps 3 and 4: each adjacent lane, then the better one ----------------------------------

    def _pass_a(self, seen: Perception, v: Speeds, p_own: float) -> Decision:
        """Vehicle A is a constraint: a change to the better adjacent lane that allows one, or wait."""
        cfg = self.config
        options: dict[int, tuple[Decision, float]] = {}
        refusals: list[Decision] = []
        for rel in (-1, 1):
            lane = seen.lanes[rel]
            if not lane.exists:
                continue
            decision = self._side(rel, lane, v)
            if decision.behaviour == Behaviour.ACC:
                refusals.append(decision)
                continue
            p_side = self._prospect(lane, v.desired)
            if p_side < p_own + cfg["min_gain"]:
                refusals.append(Decision(Behaviour.ACC, v.follow, decision.case,
                                         f"{decision.reason}; but the lane is no better "
                                         f"(prospect {p_side:.1f} vs {p_own:.1f} m/s)"))
                continue
            options[rel] = (decision, p_side)
        if -1 in options and 1 in options:
            left, right = options[-1], options[1]
            return (right if right[1] > left[1] + cfg["right_gain_over_left"] else left)[0]
        if options:
            return next(iter(options.values()))[0]
        if refusals:
            reason = "; ".join(r.reason for r in refusals)
            return Decision(Behaviour.ACC, v.follow, refusals[0].case, f"wait behind A: {reason}")
        return Decision(Behaviour.ACC, v.follow, "acc-no-lane", "no adjacent lane: follow vehicle A")

    def _side(self, rel: int, lane: Lane, v: Speeds) -> Decision:
        """The design's scenario list for the lane on side ``rel``: a lane change or a wait (ACC)."""
        side = "left" if rel < 0 else "right"
        refusal = self._b_alongside(lane, v) or self._b_far_behind_too_close(lane, v)
        if refusal is None:
            row, b = self._manoeuvre_row(lane, v)
            if isinstance(row, Wait):
                refusal = Refusal(row.case, row.why.format(b=b, v=v))
            else:
                behaviour, target = self._manoeuvre(rel, row, b, v)
                refusal = self._during_manoeuvre(row.case, lane, v, target)
                if refusal is None:
                    kind = "accelerating" if behaviour.accelerating else "normal"
                    return Decision(behaviour, target, row.case,
                                    f"{side}: {kind} lane change, target {target:.1f} m/s")
        return Decision(Behaviour.ACC, v.follow, refusal.case, f"{side}: {refusal.why}")

    def _b_alongside(self, lane: Lane, v: Speeds) -> Refusal | None:
        """Cases faster-1.2, faster-2.2, slower-1.1, slower-2.2: B alongside, so wait."""
        if not lane.alongside:
            return None
        b = lane.alongside[0]
        row = case_row(B_ALONGSIDE, b, v)
        return Refusal(row.case, row.why.format(b=b, v=v))

    def _b_far_behind_too_close(self, lane: Lane, v: Speeds) -> Refusal | None:
        """Cases faster-1.4 and faster-2.4 (and the slower car's TIV): B behind fails its gap test."""
        b = lane.follower
        if b is None:
            return None
        row = case_row(B_FAR_BEHIND, b, v)
        why = row.gap_test(b, v, self.config)
        return None if why is None else Refusal(row.refused, why)

    def _manoeuvre_row(self, lane: Lane, v: Speeds) -> tuple[Change | Wait, Car | None]:
        """The row that sets the manoeuvre: B ahead when it is near enough to matter, else B far
        behind, else the free lane."""
        cfg = self.config
        lead = lane.leader
        relevant = cfg["leader_relevance_distance"] + cfg["leader_relevance_time"] * v.ego
        if lead is not None and lead.gap <= relevant:
            return case_row(B_AHEAD, lead, v), lead
        if lane.follower is not None:
            return case_row(B_FAR_BEHIND, lane.follower, v), lane.follower
        return FREE, None

    def _manoeuvre(self, rel: int, row: Change, b: Car | None, v: Speeds) -> tuple[Behaviour, float]:
        """The row's lane change and target speed. A normal change only when V_E is near V_des:
        a slower ego takes the accelerating one to V_des (the design's "slower, case 1.2")."""
        if row.accelerating:
            return lane_change(rel, True), row.target(b, v)
        if v.ego >= v.desired - self.config["plain_speed_tolerance"]:
            return lane_change(rel, False), row.target(b, v)
        return lane_change(rel, True), v.desired

    def _during_manoeuvre(self, case: str, lane: Lane, v: Speeds, target: float) -> Refusal | None:
        """Case 2.1's end-of-manoeuvre TIV, for every change: the new leader at TIV > ``end_tiv_min``
        and (``end_check_follower``) the new follower at TIV > ``tiv_min``, at the end of the change
        or, with ``check_during``, at every moment of it. The ego's speed goes linearly from V_E to
        the target over T."""
        cfg = self.config
        margin, T = cfg["gap_margin"], cfg["manoeuvre_time"]
        times = np.linspace(0.0, T, 7) if cfg["check_during"] else np.array([T])
        travel = v.ego * times + 0.5 * (target - v.ego) * times**2 / T
        speed = v.ego + (target - v.ego) * times / T
        lead, fol = lane.leader, lane.follower
        if lead is not None:
            time_gap = (lead.gap - margin + lead.speed * times - travel) / np.maximum(speed, CLOSING_EPS)
            breach = _first_breach(time_gap, cfg["end_tiv_min"], times, T)
            if breach is not None:
                return Refusal(case, f"new leader too close {breach}")
        if cfg["end_check_follower"] and fol is not None and fol.speed > CLOSING_EPS:
            time_gap = (fol.gap - margin + travel - fol.speed * times) / fol.speed
            breach = _first_breach(time_gap, cfg["tiv_min"], times, T)
            if breach is not None:
                end_case = case if case.startswith("slower") else ("faster-1.4" if fol.speed > v.desired
                                                                   else "faster-2.4")
                return Refusal(end_case, f"new follower too close {breach}")
        return None

    # --- the prospect of a lane ---------------------------------------------------------------------

    def _prospect(self, lane: Lane, v_des: float) -> float:
        """Mean speed the ego could hold over the horizon behind the cars reported ahead in ``lane``."""
        pr = self.config["prospect"]
        horizon = pr["horizon"]
        cars = lane.ahead if pr["use_flow"] else lane.ahead[:1]
        distance = v_des * horizon
        for car in cars:
            keep = pr["min_gap"] + pr["headway"] * min(car.speed, v_des)
            distance = min(distance, car.gap + car.speed * horizon - keep)
        return max(distance, 0.0) / horizon
