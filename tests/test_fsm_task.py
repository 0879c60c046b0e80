"""The FSM's task rows (agents/fsm.py TASK_ROWS and its vetoes) and MOBIL's mandatory bias: one
test per row, on ``info`` dicts built by hand with a route's exit and closures announced."""

from __future__ import annotations

import pytest

import agents
from agents.fsm import TASK_ROWS, FsmAgent, route_reach
from envs.planning.behaviour import Behaviour
from test_fsm import DESIGN, car, make_info  # the scene builder (pytest puts tests/ on sys.path)

V = 22.0  # m/s, the ego's speed in these tests


def with_task(info: dict, *, exit_in: float | None = None, lanes_to_go: int = 0, zone: float = 150.0,
              closed: tuple[tuple[int, float], ...] = ()) -> dict:
    """``info`` with ``info["task"]``: an exit ``exit_in`` metres ahead (its zone included) ``lanes_to_go``
    lanes away, and closures as (relative lane, metres to their start)."""
    exit_view = None if exit_in is None else {"distance": exit_in, "zone": zone, "lane": info["lane"] + lanes_to_go,
                                              "lanes_to_go": lanes_to_go, "side": "right",
                                              "in_zone": exit_in <= zone, "misses_left": 1}
    closures = [{"lane": info["lane"] + rel, "relative_lane": rel, "distance": d, "end": d + 300.0}
                for rel, d in closed]
    return {**info, "task": {"exit": exit_view, "closures": closures}}


@pytest.fixture
def fsm() -> FsmAgent:
    return FsmAgent(**DESIGN)


def test_the_rows_are_in_their_order():
    assert [row.case for row in TASK_ROWS] == ["closure-leave", "exit-approach", "exit-hold"]


def test_closure_leave_changes_out_of_a_closed_lane_left_first(fsm):
    info = with_task(make_info(V, ego_lane=1, left={}, right={}), closed=((0, 300.0),))
    decision = fsm.decide(info)
    assert decision.behaviour == Behaviour.LANE_CHANGE_LEFT and decision.case == "closure-leave/free"
    # with the exit to the right, towards it first
    info = with_task(make_info(V, ego_lane=1, left={}, right={}), closed=((0, 300.0),), exit_in=3000.0,
                     lanes_to_go=1)
    assert fsm.decide(info).behaviour == Behaviour.LANE_CHANGE_RIGHT


def test_closure_leave_does_not_take_a_lane_closed_too(fsm):
    info = with_task(make_info(V, ego_lane=1, left={}, right={}), closed=((0, 300.0), (-1, 200.0)))
    assert fsm.decide(info).behaviour == Behaviour.LANE_CHANGE_RIGHT


def test_closure_leave_waits_when_the_gates_refuse_both_sides(fsm):
    blocked = dict(follower=car(1.0, 30.0))  # a faster car right behind: TTC under 1 s
    info = with_task(make_info(V, ego_lane=1, left=blocked, right=blocked), closed=((0, 300.0),))
    decision = fsm.decide(info)
    assert decision.behaviour == Behaviour.ACC and decision.case == "closure-leave-wait"
    assert "TTC" in decision.reason


def test_closure_leave_is_not_due_far_from_the_closure(fsm):
    info = with_task(make_info(V, ego_lane=1, left={}, right={}), closed=((0, 500.0),))
    assert not fsm.decide(info).case.startswith("closure")  # 500 m > leave_distance + leave_time x V


def test_exit_approach_heads_for_the_exit_lane_in_time(fsm):
    reach = route_reach(2, V, fsm.config)
    info = with_task(make_info(V, ego_lane=0, left={}, right={}), exit_in=reach + 150.0 - 1.0, lanes_to_go=2)
    decision = fsm.decide(info)
    assert decision.behaviour == Behaviour.LANE_CHANGE_RIGHT and decision.case.startswith("exit-approach/")
    far = with_task(make_info(V, ego_lane=0, left={}, right={}), exit_in=reach + 150.0 + 50.0, lanes_to_go=2)
    assert not fsm.decide(far).case.startswith("exit")


def test_exit_approach_follows_a_slower_car_into_the_exit_lane(fsm):
    # the design would wait (slower-1.1: B ahead no faster than A); a mandatory change takes B's speed
    info = with_task(make_info(V, a=car(30.0, 15.0), ego_lane=1, right=dict(leader=car(40.0, 14.0))),
                     exit_in=400.0, lanes_to_go=1)
    decision = fsm.decide(info)
    assert decision.behaviour == Behaviour.ACCEL_LANE_CHANGE_RIGHT and decision.target_speed == 14.0
    assert decision.case == "exit-approach/mandatory-slower-1.1"


def test_exit_approach_waits_for_a_gap(fsm):
    info = with_task(make_info(V, ego_lane=1, right=dict(leader=car(-1.0, 22.0))), exit_in=400.0, lanes_to_go=1)
    decision = fsm.decide(info)  # B alongside
    assert decision.behaviour == Behaviour.ACC and decision.case == "exit-approach-wait"


def test_exit_hold_keeps_the_exit_lane_behind_a_slow_car(fsm):
    slow_a = car(20.0, 10.0)
    info = make_info(V, a=slow_a, ego_lane=2, left={})
    assert fsm.decide(info).behaviour.is_lane_change  # the design passes A
    held = with_task(info, exit_in=500.0, lanes_to_go=0)
    decision = fsm.decide(held)
    assert decision.behaviour == Behaviour.ACC and decision.case == "exit-hold"


def test_closure_avoid_vetoes_a_change_into_a_closed_lane(fsm):
    info = make_info(V, a=car(20.0, 10.0), ego_lane=2, left={})
    assert fsm.decide(info).behaviour == Behaviour.LANE_CHANGE_LEFT
    decision = fsm.decide(with_task(info, closed=((-1, 550.0),)))
    assert decision.behaviour == Behaviour.ACC and decision.case == "closure-avoid"


def test_exit_keep_vetoes_a_change_away_from_a_near_exit(fsm):
    info = make_info(V, a=car(20.0, 10.0), ego_lane=1, left={}, right=dict(leader=car(10.0, 9.0)))
    assert fsm.decide(info).behaviour == Behaviour.LANE_CHANGE_LEFT
    one, two = route_reach(1, V, fsm.config), route_reach(2, V, fsm.config)
    near = with_task(info, exit_in=150.0 + 0.5 * (one + two), lanes_to_go=1)  # not yet due, but near
    decision = fsm.decide(near)
    assert decision.behaviour == Behaviour.ACC and decision.case == "exit-keep"
    far = with_task(info, exit_in=150.0 + two + 100.0, lanes_to_go=1)
    assert fsm.decide(far).behaviour == Behaviour.LANE_CHANGE_LEFT


def test_mobil_never_changes_into_a_closed_lane_and_leans_towards_the_exit():
    mobil = agents.make("mobil")
    info = make_info(V, a=car(15.0, 8.0), ego_lane=1, left={}, right={})
    assert mobil.decide(info).behaviour.is_lane_change
    closed = with_task(info, closed=((-1, 100.0), (1, 100.0)))
    decision = mobil.decide(closed)
    assert decision.behaviour == Behaviour.ACC and decision.incentives == {}
    free = make_info(V, ego_lane=1, left={}, right={})
    assert mobil.decide(free).behaviour == Behaviour.ACC
    to_exit = mobil.decide(with_task(free, exit_in=600.0, lanes_to_go=1))
    assert to_exit.behaviour.lane_shift == 1
    assert to_exit.incentives[1] - to_exit.incentives[-1] == pytest.approx(2 * mobil.config["task"]["route_bias"])
