"""The MOBIL baseline: the executor's ACC, plus lane changes by MOBIL's criterion.

MOBIL ("Minimizing Overall Braking Induced by Lane changes", Kesting, Treiber and Helbing) judges a
lane change by the IDM accelerations it would cause. With ego c, its new follower n (the car behind
in the target lane) and its old follower o (the car behind in its own lane), and ã the
accelerations after the change:

    safety     ã_n ≥ −b_safe                     (and here also ã_c ≥ −b_safe for the ego)
    incentive  ã_c − a_c + p·[(ã_n − a_n) + (ã_o − a_o)] > a_th

Every acceleration is computed from ``info["scene"]``, read by ``agents.perception`` (predicted,
like the FSM, to the moment the new trajectory can start), with the traffic's IDM
(``envs.sim.primitives.idm_accel``: braking capped at ``idm.max_decel``, an overlap asks for the
full cap) and one parameter set for every car (``configs/mobil.yaml``); the others' desired speed
is taken as the larger of v0 and their current speed, so a car already faster than v0 is not
thought to want to brake. A car alongside in the target lane makes the change unsafe. When both
sides qualify the larger incentive wins (``left_bias`` can tilt it).

MOBIL takes the *accelerating* lane change by default: its decision rests on the acceleration the
ego would have in the new lane, i.e. on taking up that lane's speed at once; a constant-speed
change would hold the ego at the speed it had behind its old leader for the whole manoeuvre.
While a change is under way it returns ACC (the executor carries the change through).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from agents.base import RuleBasedAgent
from agents.perception import Car, Lane, Perception, perceive
from envs.planning.behaviour import Behaviour, lane_change
from envs.schema import flag, load_yaml, number, resolve
from envs.sim.primitives import idm_accel


@dataclass(frozen=True)
class MobilDecision:
    """The behaviour chosen, the incentive of each side considered (m/s²) and why."""

    behaviour: Behaviour
    incentives: dict[int, float] = field(default_factory=dict)
    reason: str = ""


def _brakes_past_safe_decel(max_decel: float, cfg: Mapping[str, Any]) -> str | None:
    # with the cap at or under b_safe no acceleration could fall below −b_safe: the safety test would be void
    if max_decel <= cfg["safe_decel"]:
        return f"must be > mobil.safe_decel ({cfg['safe_decel']!r}), got {max_decel!r}"
    return None


MOBIL_SCHEMA = {
    "idm.desired_speed": number(gt=0, null=True),       # m/s; null = the speed limit
    "idm.time_headway": number(ge=0), "idm.min_gap": number(ge=0),
    "idm.max_accel": number(gt=0), "idm.comfort_decel": number(gt=0), "idm.delta": number(gt=0),
    "idm.max_decel": number(gt=0, check=_brakes_past_safe_decel),
    "politeness": number(ge=0), "threshold": number(), "left_bias": number(),
    "safe_decel": number(gt=0),
    "accelerating": flag(), "predict_to_reuse_time": flag(),
    "task.*": number(ge=0),
}
"""Every key of ``configs/mobil.yaml`` and what it allows."""


def mobil_config(overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """``configs/mobil.yaml`` with ``overrides`` merged and checked (ConfigError naming the key)."""
    return resolve(load_yaml("mobil.yaml"), overrides, MOBIL_SCHEMA, where="mobil")


class MobilAgent(RuleBasedAgent):
    """ACC plus MOBIL lane changes; ``decide(info) -> MobilDecision``, ``act`` returns its behaviour."""

    name = "mobil"

    configure = staticmethod(mobil_config)

    # --- IDM --------------------------------------------------------------------------------------

    def idm(self, v: float, v0: float, leader_speed: float | None, gap: float | None) -> float:
        """IDM acceleration of a car at speed v behind a leader (``gap`` bumper to bumper), or on a
        free road (``leader_speed``/``gap`` None): the traffic's own model,
        :func:`envs.sim.primitives.idm_accel`, so braking is capped at ``idm.max_decel``."""
        p = self.config["idm"]
        if leader_speed is None or gap is None:
            gap, leader_speed = math.inf, v
        return float(idm_accel(v, v0, p["time_headway"], p["min_gap"], p["max_accel"], p["comfort_decel"],
                               gap, v - leader_speed, p["delta"], p["max_decel"]))

    def _behind(self, v: float, v0: float, leader: Car | None) -> float:
        """IDM acceleration of a car at speed v behind ``leader`` (None: a free road)."""
        if leader is None:
            return self.idm(v, v0, None, None)
        return self.idm(v, v0, leader.speed, leader.gap)

    def _without_ego(self, fol: Car, v0: float, lead: Car | None, ego_length: float) -> float:
        """IDM acceleration of ``fol`` (behind the ego) if it followed ``lead`` (ahead of the ego)
        with the ego out of the way."""
        if lead is None:
            return self.idm(fol.speed, v0, None, None)
        return self.idm(fol.speed, v0, lead.speed, fol.gap + ego_length + lead.gap)

    # --- the decision -----------------------------------------------------------------------------

    def decide(self, info: Mapping[str, Any]) -> MobilDecision:
        """One decision from ``info`` (the scene and the ego's own state) alone."""
        cfg = self.config
        seen = perceive(info, cfg["predict_to_reuse_time"])
        if seen.in_manoeuvre:
            return MobilDecision(Behaviour.ACC, {}, "a lane change is under way: carry it through")
        v0 = seen.capped(cfg["idm"]["desired_speed"])
        # how the ego accelerates now, behind vehicle A
        a_c = self._behind(seen.speed, v0, seen.own.leader)
        # what the old follower gains when the ego leaves
        old_term = self._old_follower_gain(seen, v0)
        incentives: dict[int, float] = {}
        notes: list[str] = []
        for rel in (-1, 1):
            lane = seen.lanes[rel]
            if not lane.exists:
                continue
            if seen.task is not None and seen.task.closed_within(rel, cfg["task"]["closure_distance"]):
                notes.append(f"{'left' if rel < 0 else 'right'}: closed ahead")
                continue  # a lane that ends ahead is no lane to change into
            incentive, note = self._incentive(rel, lane, seen, v0, a_c, old_term)
            notes.append(f"{'left' if rel < 0 else 'right'}: {note}")
            if incentive is not None:
                incentives[rel] = incentive + self._mandatory(rel, seen)
        best = max(incentives, key=lambda r: (incentives[r], -r), default=None)
        if best is None or incentives[best] <= cfg["threshold"]:
            return MobilDecision(Behaviour.ACC, incentives, "; ".join(notes) or "no adjacent lane")
        return MobilDecision(lane_change(best, bool(cfg["accelerating"])), incentives, "; ".join(notes))

    def _mandatory(self, rel: int, seen: Perception) -> float:
        """The standard mandatory-change bias of a task (m/s², 0 without one): ``route_bias``
        towards the exit lane once the exit's zone is within ``route_distance`` per lane to
        cross (taken off a change away from it), and ``closure_bias`` for leaving a lane closed
        within ``closure_distance`` (a change into such a lane is never made: :meth:`decide`)."""
        task = seen.task
        if task is None:
            return 0.0
        cfg = self.config["task"]
        bias = 0.0
        if task.to_zone is not None and task.to_zone <= cfg["route_distance"] * max(abs(task.lanes_to_go), 1):
            closer = abs(task.lanes_to_go - rel) < abs(task.lanes_to_go)
            bias += cfg["route_bias"] if closer else -cfg["route_bias"]
        if task.closed_within(0, cfg["closure_distance"]):
            bias += cfg["closure_bias"]
        return bias

    def _old_follower_gain(self, seen: Perception, v0: float) -> float:
        """ã_o − a_o: the old follower's acceleration behind A once the ego has left, less its
        acceleration behind the ego now (0 with no old follower)."""
        own = seen.own
        old_f = own.follower
        if old_f is None:
            return 0.0
        v0_o = max(v0, old_f.speed)
        a_o = self.idm(old_f.speed, v0_o, seen.speed, old_f.gap)
        a_o_new = self._without_ego(old_f, v0_o, own.leader, seen.ego_length)
        return a_o_new - a_o

    def _incentive(self, rel: int, lane: Lane, seen: Perception, v0: float, a_c: float,
                   old_term: float) -> tuple[float | None, str]:
        """MOBIL's questions for the adjacent lane on side ``rel``: the incentive of a change to
        it, or None when the change is unsafe; and a note saying which."""
        cfg = self.config
        b_safe = cfg["safe_decel"]
        # is there room? a car alongside makes the change unsafe
        if lane.alongside:
            return None, "a car alongside"
        # is it safe for the ego, behind its new leader?
        lead, new_f = lane.leader, lane.follower
        a_c_new = self._behind(seen.speed, v0, lead)
        if a_c_new < -b_safe:
            return None, f"the ego would brake {a_c_new:.1f} m/s^2"
        # is it safe for the new follower, and what does it lose?
        new_term = 0.0
        if new_f is not None:
            v0_n = max(v0, new_f.speed)
            a_n_new = self.idm(new_f.speed, v0_n, seen.speed, new_f.gap)
            if a_n_new < -b_safe:
                return None, f"unsafe, the new follower would brake {a_n_new:.1f} m/s^2"
            a_n = self._without_ego(new_f, v0_n, lead, seen.ego_length)
            new_term = a_n_new - a_n
        # is it worth it? the ego's gain plus the followers' weighted by politeness
        incentive = a_c_new - a_c + cfg["politeness"] * (new_term + old_term)
        if rel < 0:
            incentive += cfg["left_bias"]
        return incentive, f"incentive {incentive:.2f} m/s^2"
