"""The MOBIL baseline: takes a beneficial change, refuses an unsafe one, laps without incidents."""

from __future__ import annotations

import math

import numpy as np
import pytest

import agents
from agents.mobil import MobilAgent, mobil_config
from envs.planning.behaviour import Behaviour
from envs.sim.primitives import idm_accel
from test_fsm import car, make_info  # the scene builder (pytest puts tests/ on sys.path)


def test_takes_a_beneficial_lane_change():
    mobil = MobilAgent()
    # stuck 15 m behind a car at 15 m/s; the left lane is free
    info = make_info(20.0, a=car(15.0, 15.0), left={})
    decision = mobil.decide(info)
    assert decision.behaviour == Behaviour.ACCEL_LANE_CHANGE_LEFT
    assert decision.incentives[-1] > mobil.config["threshold"]
    assert mobil.act(np.zeros(3), info) == Behaviour.ACCEL_LANE_CHANGE_LEFT
    # the constant-speed change when configured so
    assert MobilAgent(accelerating=False).decide(info).behaviour == Behaviour.LANE_CHANGE_LEFT


def test_refuses_an_unsafe_lane_change():
    mobil = MobilAgent()
    # the same, but a car closes in fast 6 m behind in the left lane: it would have to brake hard
    info = make_info(20.0, a=car(15.0, 15.0), left=dict(follower=car(6.0, 26.0)))
    decision = mobil.decide(info)
    assert decision.behaviour == Behaviour.ACC
    assert -1 not in decision.incentives and "unsafe" in decision.reason
    # ... and a car alongside
    alongside = make_info(20.0, a=car(15.0, 15.0), left=dict(follower=car(-2.0, 20.0)))
    assert mobil.decide(alongside).behaviour == Behaviour.ACC


def test_no_change_without_incentive():
    mobil = MobilAgent()
    # free road ahead: nothing to gain; a slower target lane: negative incentive
    assert mobil.decide(make_info(22.0, a=None, left={})).behaviour == Behaviour.ACC
    slower = make_info(20.0, a=car(40.0, 19.0), left=dict(leader=car(50.0, 17.0)))
    decision = mobil.decide(slower)
    assert decision.behaviour == Behaviour.ACC and decision.incentives[-1] < 0


def test_politeness_weighs_the_new_follower():
    # the new follower (30 m behind at 21 m/s) would have to brake for the ego
    info = make_info(20.0, a=car(25.0, 17.0), left=dict(follower=car(30.0, 21.0)))
    selfish = MobilAgent(politeness=0.0).decide(info)
    polite = MobilAgent(politeness=1.0).decide(info)
    assert polite.incentives[-1] < selfish.incentives[-1]
    assert polite.behaviour == selfish.behaviour == Behaviour.ACCEL_LANE_CHANGE_LEFT  # still worth it
    reluctant = MobilAgent(politeness=1.0, threshold=selfish.incentives[-1] - 0.5).decide(info)
    assert reluctant.behaviour == Behaviour.ACC


def test_in_manoeuvre_and_missing_lanes():
    mobil = MobilAgent()
    info = make_info(20.0, a=car(15.0, 15.0), left={}, in_manoeuvre=True)
    assert mobil.decide(info).behaviour == Behaviour.ACC
    lane0 = make_info(20.0, a=car(15.0, 15.0), ego_lane=0, right={})
    assert mobil.decide(lane0).behaviour == Behaviour.ACCEL_LANE_CHANGE_RIGHT


def test_idm_is_the_traffics_with_its_braking_cap():
    mobil = MobilAgent()
    p = mobil.config["idm"]
    # 10 m behind a car 8 m/s slower: the uncapped IDM asks for far more than the cap
    approach = 20.0 * 8.0 / (2.0 * math.sqrt(p["max_accel"] * p["comfort_decel"]))
    s_star = p["min_gap"] + 20.0 * p["time_headway"] + approach
    uncapped = p["max_accel"] * (1.0 - (20.0 / 22.0) ** p["delta"] - (s_star / 10.0) ** 2)
    assert uncapped < -p["max_decel"]
    assert mobil.idm(20.0, 22.0, 12.0, 10.0) == -p["max_decel"]
    # an overlap asks for the full cap, not for −inf
    assert mobil.idm(20.0, 22.0, 12.0, -1.0) == -p["max_decel"]
    # the same numbers as the traffic's model, free road included
    for v, v0, lead, gap in ((18.0, 22.0, 15.0, 25.0), (22.0, 22.0, 25.0, 40.0), (5.0, 22.0, None, None)):
        dv, g = (0.0, math.inf) if lead is None else (v - lead, gap)
        assert mobil.idm(v, v0, lead, gap) == idm_accel(v, v0, p["time_headway"], p["min_gap"], p["max_accel"],
                                                        p["comfort_decel"], g, dv, p["delta"], p["max_decel"])
    assert mobil.idm(5.0, 22.0, None, None) == pytest.approx(p["max_accel"] * (1.0 - (5.0 / 22.0) ** 4))


def test_config_errors():
    assert agents.make("mobil", politeness=0.5).config["politeness"] == 0.5
    assert mobil_config({"idm": {"time_headway": 1.5}})["idm"]["time_headway"] == 1.5
    with pytest.raises(ValueError, match="mobil.politenes"):
        MobilAgent(politenes=0.5)
    with pytest.raises(ValueError, match="mobil.idm.max_accel"):
        MobilAgent(idm={"max_accel": 0.0})
    with pytest.raises(ValueError, match="mobil.idm.max_decel"):   # at b_safe the safety test could never fail
        MobilAgent(idm={"max_decel": 3.0}, safe_decel=3.0)


def test_mobil_laps_medium_traffic_without_incidents():
    from training.evaluation.rollout import run_episode

    result = run_episode(agents.make("mobil"), 0, {"traffic": "medium"})
    assert result.lap_complete
    assert result.incidents == 0 and result.collisions == 0
    assert result.lane_changes >= 1
