"""The TTC/TIV finite-state machine of ``seed/path-planning-design.md`` (§4 and §6), as an agent.

The FSM decides only from what the sensors report: ``info["scene"]`` (per relative lane −1 left,
0 own, +1 right: leader, follower and the lane's flow ahead), the ego's ``speed``, ``lane``,
``vehicle_size``, ``in_manoeuvre``, ``reuse_time`` and ``speed_limit``. Its three states are the
design's: Adaptive Cruise Control (``Behaviour.ACC``), Acceleration Lane Change left/right
(``ACCEL_LANE_CHANGE_*``) and Non-Acceleration ("normal") Lane Change left/right
(``LANE_CHANGE_*``).

How one decision is made
------------------------
1. *Predict* (§6 step 1). The new trajectory can only start ``reuse_time`` seconds from now, so
   every reported car is moved to that moment at constant speed, and so is the ego. Every
   check below uses the predicted positions. Positions are kept as signed centre offsets
   ``x_b − x_E`` along the lane, so the design's inequalities read literally: with
   ``half = ½L_E + ½L_b``, B is *ahead* when ``x_b − x_E > half``, *"slightly" behind* (alongside)
   when ``|x_b − x_E| ≤ half`` and *far behind* when ``x_b − x_E < −half``; the bumper-to-bumper
   gap ``|x_b − x_E| − half`` is the numerator of the design's TTC and TIV.
2. *Is vehicle A a constraint?* A (the own-lane leader) must be within a look-ahead
   (``constraint.lookahead_distance`` + ``lookahead_time``·V_E) and the own lane's *prospect*
   (below) must be under V_des by ``constraint.margin``. Otherwise: ACC towards V_des.
3. *Each adjacent lane* that exists is run through the design's scenario list, with its nearest
   car behind as "B far behind" (the TTC/TIV test) and its nearest car ahead as "B ahead" (which
   sets the manoeuvre and its target speed). The first rule that applies names the case:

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

from dataclasses import dataclass, field
from numbers import Real
from typing import Any, Mapping

import numpy as np

from agents.base import RuleBasedAgent
from envs.planning.behaviour import Behaviour, lane_change
from envs.config import load_yaml, merge, require


@dataclass(frozen=True)
class Decision:
    """What the FSM chose and why."""

    behaviour: Behaviour
    target_speed: float        # m/s: the speed the case sets (V_b, V_des, V_a, V_E or the limit)
    case: str                  # the design's case, e.g. "faster-1.3", or "acc-free", "in-manoeuvre"
    reason: str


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


def fsm_config(overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """``configs/fsm.yaml`` with ``overrides`` merged and checked (ValueError naming the key)."""
    cfg = merge(load_yaml("fsm.yaml"), overrides, where="fsm")
    for key in ("desired_speed", "relative_speed_limit"):
        value = cfg[key]
        require(value is None or (isinstance(value, Real) and not isinstance(value, bool) and value > 0),
                f"fsm.{key}", f"must be null or a speed > 0 (m/s), got {value!r}")
    for key in ("ttc_min", "tiv_min", "end_tiv_min", "manoeuvre_time", "min_gain", "plain_speed_tolerance",
                "right_gain_over_left", "leader_relevance_distance", "leader_relevance_time", "gap_margin"):
        require(cfg[key] >= 0, f"fsm.{key}", f"must be >= 0, got {cfg[key]!r}")
    require(cfg["manoeuvre_time"] > 0, "fsm.manoeuvre_time", f"must be > 0, got {cfg['manoeuvre_time']!r}")
    pr = cfg["prospect"]
    require(pr["horizon"] > 0, "fsm.prospect.horizon", f"must be > 0, got {pr['horizon']!r}")
    for key in ("headway", "min_gap"):
        require(pr[key] >= 0, f"fsm.prospect.{key}", f"must be >= 0, got {pr[key]!r}")
    for key in ("lookahead_distance", "lookahead_time", "margin"):
        require(cfg["constraint"][key] >= 0, f"fsm.constraint.{key}", f"must be >= 0, got {cfg['constraint'][key]!r}")
    return cfg


def predict_lane(scene_lane: dict, v_ego: float, ego_length: float, tau: float) -> Lane:
    """Sort one lane's reported cars into ahead / alongside / behind, ``tau`` seconds from now."""
    if not scene_lane.get("exists", False):
        return Lane(False)
    reported: list[tuple[dict, float]] = []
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


class FsmAgent(RuleBasedAgent):
    """The design's TTC/TIV FSM: ``decide(info) -> Decision``; ``act`` returns its behaviour."""

    name = "fsm"

    configure = staticmethod(fsm_config)

    # --- the decision ---------------------------------------------------------------------------

    def decide(self, info: Mapping[str, Any]) -> Decision:
        """One decision from ``info`` (the scene and the ego's own state) alone."""
        cfg = self.config
        v_limit = float(info["speed_limit"])
        v_des = min(float(cfg["desired_speed"] or v_limit), v_limit)
        if info["in_manoeuvre"]:
            return Decision(Behaviour.ACC, v_des, "in-manoeuvre",
                            "a lane change is under way: carry it through (no abort decision)")
        v_e = float(info["speed"])
        ego_length = float(info["vehicle_size"][0])
        tau = float(info["reuse_time"]) if cfg["predict_to_reuse_time"] else 0.0
        scene = info["scene"]
        lanes = {rel: predict_lane(scene[rel], v_e, ego_length, tau) for rel in (-1, 0, 1)}

        own = lanes[0]
        a = own.leader
        p_own = self._prospect(own, v_des)
        cons = cfg["constraint"]
        reach = cons["lookahead_distance"] + cons["lookahead_time"] * v_e
        if a is None or a.gap > reach or p_own >= v_des - cons["margin"]:
            why = ("no vehicle A ahead" if a is None else
                   f"vehicle A is no constraint (gap {a.gap:.1f} m, lane prospect {p_own:.1f} m/s)")
            home = self._keep_left(lanes, a, v_e, v_des, v_limit, p_own)
            if home is not None:
                return home
            return Decision(Behaviour.ACC, v_des, "acc-free", f"{why}: cruise at V_des")
        v_a = a.speed
        follow = min(v_a, v_des)

        options: dict[int, tuple[Decision, float]] = {}
        refusals: list[Decision] = []
        for rel in (-1, 1):
            if not lanes[rel].exists:
                continue
            decision = self._side(rel, lanes[rel], v_e, v_a, v_des, v_limit)
            if decision.behaviour == Behaviour.ACC:
                refusals.append(decision)
                continue
            p_side = self._prospect(lanes[rel], v_des)
            if p_side < p_own + cfg["min_gain"]:
                refusals.append(Decision(Behaviour.ACC, follow, decision.case,
                                         f"{decision.reason}; but the lane is no better "
                                         f"(prospect {p_side:.1f} vs {p_own:.1f} m/s)"))
                continue
            options[rel] = (decision, p_side)
        if -1 in options and 1 in options:
            left, right = options[-1], options[1]
            pick = right if right[1] > left[1] + cfg["right_gain_over_left"] else left
            return pick[0]
        if options:
            return next(iter(options.values()))[0]
        if refusals:
            first = refusals[0]
            reason = "; ".join(r.reason for r in refusals)
            return Decision(Behaviour.ACC, follow, first.case, f"wait behind A: {reason}")
        return Decision(Behaviour.ACC, follow, "acc-no-lane", "no adjacent lane: follow vehicle A")

    def _side(self, rel: int, lane: Lane, v_e: float, v_a: float, v_des: float, v_limit: float) -> Decision:
        """The design's scenario list for the lane on side ``rel``: a lane change or a wait (ACC)."""
        cfg = self.config
        side = "left" if rel < 0 else "right"
        follow = min(v_a, v_des)
        margin = cfg["gap_margin"]

        def wait(case: str, why: str) -> Decision:
            return Decision(Behaviour.ACC, follow, case, f"{side}: {why}")

        # B "slightly" behind: alongside, within half the two car lengths
        for b in lane.alongside:
            if b.speed > v_e:
                return wait("faster-1.2" if b.speed > v_des else "faster-2.2",
                            f"B alongside ({b.offset:+.1f} m) and faster: let it pass")
            leading_slower = b.offset >= 0 and b.speed <= v_a
            return wait("slower-1.1" if leading_slower else "slower-2.2",
                        f"B alongside ({b.offset:+.1f} m) and slower: wait until it is behind")

        # B far behind: the TTC / TIV / V_Limit conditions
        fol = lane.follower
        v_rel_limit = float(cfg["relative_speed_limit"] or v_limit)
        if fol is not None:
            gap = fol.gap - margin
            if fol.speed > v_e:
                ttc = gap / (fol.speed - v_e)
                tiv = gap / fol.speed
                case = "faster-1.4" if fol.speed > v_des else "faster-2.4"
                if ttc <= cfg["ttc_min"]:
                    return wait(case, f"B behind closing in: TTC {ttc:.2f} s <= {cfg['ttc_min']} s")
                if tiv <= cfg["tiv_min"]:
                    return wait(case, f"B behind too close: TIV {tiv:.2f} s <= {cfg['tiv_min']} s")
                if fol.speed - v_a >= v_rel_limit:
                    return wait(case, f"V_b - V_a = {fol.speed - v_a:.1f} m/s >= V_Limit {v_rel_limit:.1f} m/s")
            elif fol.speed > 1e-6 and gap / fol.speed <= cfg["tiv_min"]:
                case = "slower-1.2" if fol.speed < v_a else "slower-2.3"
                return wait(case, f"slower B behind too close: TIV {gap / fol.speed:.2f} s <= {cfg['tiv_min']} s")

        # the manoeuvre and its target speed
        lead = lane.leader
        relevant = cfg["leader_relevance_distance"] + cfg["leader_relevance_time"] * v_e
        if lead is not None and lead.gap <= relevant:
            if lead.speed > v_e:
                if lead.speed > v_des:
                    case, (behaviour, target) = "faster-1.1", self._normal(rel, v_e, v_des)
                else:
                    case, behaviour, target = "faster-2.1", lane_change(rel, True), lead.speed
            elif lead.speed <= v_a:
                return wait("slower-1.1", f"B ahead ({lead.speed:.1f} m/s) is slower than A ({v_a:.1f} m/s)")
            else:
                case, behaviour, target = "slower-2.1", lane_change(rel, True), lead.speed
        elif fol is not None:
            if fol.speed > v_e:
                if fol.speed > v_des:
                    case, behaviour, target = "faster-1.3", lane_change(rel, True), min(fol.speed, v_limit)
                else:
                    case, behaviour, target = "faster-2.3", lane_change(rel, True), v_des
            elif fol.speed < v_a:
                case, (behaviour, target) = "slower-1.2", self._normal(rel, v_e, v_des)
            else:
                case, behaviour, target = "slower-2.3", lane_change(rel, True), v_des
        else:
            case, (behaviour, target) = "free", self._normal(rel, v_e, v_des)

        # the end of the manoeuvre (and, with check_during, every moment of it): the ego's speed
        # goes linearly from V_E to the target over T
        T = cfg["manoeuvre_time"]
        times = np.linspace(0.0, T, 7) if cfg["check_during"] else np.array([T])
        travel = v_e * times + 0.5 * (target - v_e) * times**2 / T
        speed = v_e + (target - v_e) * times / T
        if lead is not None:
            tiv = (lead.gap - margin + lead.speed * times - travel) / np.maximum(speed, 1e-6)
            k = int(np.argmin(tiv))
            if tiv[k] <= cfg["end_tiv_min"]:
                when = "at the end of the change" if times[k] == T else f"{times[k]:.1f} s into the change"
                return wait(case, f"new leader too close {when}: TIV {tiv[k]:.2f} s <= {cfg['end_tiv_min']} s")
        if cfg["end_check_follower"] and fol is not None and fol.speed > 1e-6:
            tiv = (fol.gap - margin + travel - fol.speed * times) / fol.speed
            k = int(np.argmin(tiv))
            if tiv[k] <= cfg["tiv_min"]:
                end_case = case if case.startswith("slower") else ("faster-1.4" if fol.speed > v_des else "faster-2.4")
                when = "at the end of the change" if times[k] == T else f"{times[k]:.1f} s into the change"
                return wait(end_case, f"new follower too close {when}: TIV {tiv[k]:.2f} s <= {cfg['tiv_min']} s")
        kind = "accelerating" if behaviour.accelerating else "normal"
        return Decision(behaviour, target, case, f"{side}: {kind} lane change, target {target:.1f} m/s")

    def _keep_left(self, lanes: dict[int, Lane], a: Car | None, v_e: float, v_des: float, v_limit: float,
                   p_own: float) -> Decision | None:
        """With no constraint ahead, move one lane left when that lane is as good and the change is safe."""
        kl = self.config["keep_left"]
        if not kl["enabled"] or not lanes[-1].exists:
            return None
        if self._prospect(lanes[-1], v_des) < p_own - kl["tolerance"]:
            return None
        decision = self._side(-1, lanes[-1], v_e, a.speed if a is not None else v_des, v_des, v_limit)
        if decision.behaviour == Behaviour.ACC:
            return None
        return Decision(decision.behaviour, decision.target_speed, "keep-left",
                        f"no constraint ahead and the left lane is as good ({decision.case}): {decision.reason}")

    def _normal(self, rel: int, v_e: float, v_des: float) -> tuple[Behaviour, float]:
        """A normal lane change at V_E, or, when the ego is well under V_des, the accelerating one."""
        if v_e >= v_des - self.config["plain_speed_tolerance"]:
            return lane_change(rel, False), v_e
        return lane_change(rel, True), v_des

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
