"""The MOBIL baseline: the executor's ACC, plus lane changes by MOBIL's criterion.

MOBIL ("Minimizing Overall Braking Induced by Lane changes", Kesting, Treiber and Helbing) judges a
lane change by the IDM accelerations it would cause. With ego c, its new follower n (the car behind
in the target lane) and its old follower o (the car behind in its own lane), and ã the
accelerations after the change:

    safety     ã_n ≥ −b_safe                     (and here also ã_c ≥ −b_safe for the ego)
    incentive  ã_c − a_c + p·[(ã_n − a_n) + (ã_o − a_o)] > a_th

Every acceleration is computed from ``info["scene"]`` (predicted, like the FSM, to the moment the
new trajectory can start), with one IDM parameter set for every car (``configs/mobil.yaml``); the
others' desired speed is taken as the larger of v0 and their current speed, so a car already
faster than v0 is not thought to want to brake. A car alongside in the target lane makes the change
unsafe. When both sides qualify the larger incentive wins (``left_bias`` can tilt it).

MOBIL takes the *accelerating* lane change by default: its decision rests on the acceleration the
ego would have in the new lane, i.e. on taking up that lane's speed at once; a constant-speed
change would hold the ego at the speed it had behind its old leader for the whole manoeuvre.
While a change is under way it returns ACC (the executor carries the change through).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from numbers import Real
from typing import Any, Mapping


from agents.fsm import Car, Lane, predict_lane
from agents.base import RuleBasedAgent
from envs.planning.behaviour import Behaviour, lane_change
from envs.config import load_yaml, merge, require


@dataclass(frozen=True)
class MobilDecision:
    """The behaviour chosen, the incentive of each side considered (m/s²) and why."""

    behaviour: Behaviour
    incentives: dict[int, float] = field(default_factory=dict)
    reason: str = ""


def mobil_config(overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """``configs/mobil.yaml`` with ``overrides`` merged and checked (ValueError naming the key)."""
    cfg = merge(load_yaml("mobil.yaml"), overrides, where="mobil")
    idm = cfg["idm"]
    v0 = idm["desired_speed"]
    require(v0 is None or (isinstance(v0, Real) and not isinstance(v0, bool) and v0 > 0), "mobil.idm.desired_speed",
            f"must be null or a speed > 0 (m/s), got {v0!r}")
    for key in ("time_headway", "min_gap"):
        require(idm[key] >= 0, f"mobil.idm.{key}", f"must be >= 0, got {idm[key]!r}")
    for key in ("max_accel", "comfort_decel", "delta"):
        require(idm[key] > 0, f"mobil.idm.{key}", f"must be > 0, got {idm[key]!r}")
    require(cfg["politeness"] >= 0, "mobil.politeness", f"must be >= 0, got {cfg['politeness']!r}")
    require(cfg["safe_decel"] > 0, "mobil.safe_decel", f"must be > 0, got {cfg['safe_decel']!r}")
    return cfg


class MobilAgent(RuleBasedAgent):
    """ACC plus MOBIL lane changes; ``decide(info) -> MobilDecision``, ``act`` returns its behaviour."""

    name = "mobil"

    configure = staticmethod(mobil_config)

    # --- IDM --------------------------------------------------------------------------------------

    def idm(self, v: float, v0: float, leader_speed: float | None, gap: float | None) -> float:
        """IDM acceleration of a car at speed v behind a leader (``gap`` bumper to bumper), or free."""
        p = self.config["idm"]
        free = 1.0 - (max(v, 0.0) / v0) ** p["delta"]
        if leader_speed is None or gap is None:
            return p["max_accel"] * free
        if gap <= 0.0:
            return -math.inf
        dv = v - leader_speed
        s_star = p["min_gap"] + max(0.0, v * p["time_headway"] + v * dv / (2.0 * math.sqrt(p["max_accel"] * p["comfort_decel"])))
        return p["max_accel"] * (free - (s_star / gap) ** 2)

    # --- the decision -----------------------------------------------------------------------------

    def decide(self, info: Mapping[str, Any]) -> MobilDecision:
        cfg = self.config
        if info["in_manoeuvre"]:
            return MobilDecision(Behaviour.ACC, {}, "a lane change is under way: carry it through")
        v_limit = float(info["speed_limit"])
        v0 = min(float(cfg["idm"]["desired_speed"] or v_limit), v_limit)
        v_e = float(info["speed"])
        ego_length = float(info["vehicle_size"][0])
        tau = float(info["reuse_time"]) if cfg["predict_to_reuse_time"] else 0.0
        lanes = {rel: predict_lane(info["scene"][rel], v_e, ego_length, tau) for rel in (-1, 0, 1)}
        own = lanes[0]
        a, old_f = own.leader, own.follower

        def other_v0(car: Car) -> float:
            return max(v0, car.speed)

        def behind(lead: Car | None, fol: Car) -> tuple[float | None, float | None]:
            """(leader speed, gap) of ``fol`` if it followed ``lead`` with the ego out of the way."""
            if lead is None:
                return None, None
            return lead.speed, fol.gap + ego_length + lead.gap

        a_c = self.idm(v_e, v0, *((a.speed, a.gap) if a else (None, None)))
        old_term = 0.0
        if old_f is not None:
            a_o = self.idm(old_f.speed, other_v0(old_f), v_e, old_f.gap)
            a_o_new = self.idm(old_f.speed, other_v0(old_f), *behind(a, old_f))
            old_term = a_o_new - a_o

        incentives: dict[int, float] = {}
        notes: list[str] = []
        for rel in (-1, 1):
            lane: Lane = lanes[rel]
            side = "left" if rel < 0 else "right"
            if not lane.exists:
                continue
            if lane.alongside:
                notes.append(f"{side}: a car alongside")
                continue
            lead, new_f = lane.leader, lane.follower
            a_c_new = self.idm(v_e, v0, *((lead.speed, lead.gap) if lead else (None, None)))
            if a_c_new < -cfg["safe_decel"]:
                notes.append(f"{side}: the ego would brake {a_c_new:.1f} m/s^2")
                continue
            new_term = 0.0
            if new_f is not None:
                a_n_new = self.idm(new_f.speed, other_v0(new_f), v_e, new_f.gap)
                if a_n_new < -cfg["safe_decel"]:
                    notes.append(f"{side}: unsafe, the new follower would brake {a_n_new:.1f} m/s^2")
                    continue
                a_n = self.idm(new_f.speed, other_v0(new_f), *behind(lead, new_f))
                new_term = a_n_new - a_n
            incentive = a_c_new - a_c + cfg["politeness"] * (new_term + old_term)
            if rel < 0:
                incentive += cfg["left_bias"]
            incentives[rel] = incentive
            notes.append(f"{side}: incentive {incentive:.2f} m/s^2")
        best = max(incentives, key=lambda r: (incentives[r], -r), default=None)
        if best is None or incentives[best] <= cfg["threshold"]:
            return MobilDecision(Behaviour.ACC, incentives, "; ".join(notes) or "no adjacent lane")
        return MobilDecision(lane_change(best, bool(cfg["accelerating"])), incentives, "; ".join(notes))
