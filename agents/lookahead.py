"""``lookahead``: a *privileged* reference driver that searches behaviour plans on copies of the env.

Every other driver decides from what its sensors report (``obs`` and ``info["scene"]``). This one
also knows how the traffic will move: it snapshots the env it drives
(:meth:`envs.env.HighwayLoopEnv.get_state`), restores the snapshot into a copy of that env and
drives the copy ahead, as often as it likes, before it commits to a behaviour. The traffic is
deterministic given the snapshot, so a plan tried on the copy is exactly what would happen; what
it finds is an estimate of how much better than the rule-based drivers a driver *could* be, not a
driver that could be built from the sensors. Its ``name`` says so: ``"lookahead (privileged)"``.

How one decision is made (a receding horizon over behaviour plans)
------------------------------------------------------------------
A *plan* is one behaviour per decision (every ``decision_period``) and what it led to on the
copy: the distance driven (the Cartesian metres the mean speed is measured on), the penalties it
collected (``penalties.*``: collisions, off road, no legal trajectory, safety-filter overrides,
lane changes begun, hard brakes imposed on the follower) and the speed, at every decision. Its
*score* at decision k is ``distance − penalties + terminal_time × speed`` there; its *outcome*,
once driven to the end of the episode, is its mean speed (and that less the penalties per second).
On a route the task counts: a plan that takes the exit has finished (like one that completes its
laps), a missed exit costs ``penalties.missed_exit`` metres and entering a closed lane
``penalties.closure``, and the outcome's speed is that of reaching the exit (:meth:`Plan.outcome`),
so the ratchet below never trades a success for a failure nor a sooner exit for a later one.

1. *Start from the rollout driver* (``rollout_driver``, the FSM by default): the first plan is the
   FSM driving the copy to the end of the episode — exactly the episode the FSM would drive.
2. *Deviations* (a local search over plans): a candidate leaves the plan at decision point j of
   the next ``depth`` with another unmasked behaviour b (``info["action_mask"]`` there) and lets
   the rollout driver drive on from there. It is driven to the horizon (``horizon`` seconds
   ahead) and *screened*: its score there must beat the plan's, at the same moment, by
   ``min_gain`` metres. A rollout stops early once even the speed limit from there to the horizon
   could not make it pass (exact: the executor never exceeds the limit, and penalties only lower
   a score). A candidate that passes is *confirmed* (``confirm``): driven on to the end of the
   episode, its outcome must be at least the plan's mean speed and more once the penalties are
   taken off (``plan``: a ratchet, no plan change ever lowers the mean speed the episode will end
   with), or at least the rollout driver's own episode's (``driver``: a floor; above it the
   horizon alone judges). Only then does it replace the plan. So a plan can be "keep the lane
   for three seconds, then change left", later deviations building on earlier ones.
3. *The next decision*: every unmasked behaviour at the next decision is tried, each followed by
   the rollout driver — the FSM's own choice among them, which is the FSM from here on — and the
   best screened one that is confirmed replaces the plan.
4. *Commit and re-plan*: the driver returns the plan's first behaviour; at the next decision the
   plan's second node *is* the env's state (the copy is the env, bit for bit), so the plan and
   every candidate still valid carry over and are only driven one decision further to the new
   horizon. Candidates deviating after a point where the plan changed are dropped. If the env is
   not where the plan said it would be (another env, a reset, a step the driver did not choose),
   the search starts again from step 1.

Because the copy is exact and the episode is the last plan followed to its end, the episode's
mean speed is never below that of the rollout driver's own episode from the same seed (with
``confirm: plan`` or ``driver``; with ``off`` the screen alone judges over the horizon, which can
trade the rest of the episode for the next 30 s: a lane that is faster for a minute and slower for
the rest of the lap). With ``plan`` this is Bertsekas' *fortified rollout* (the rollout algorithm
that keeps the best complete trajectory found so far, and so is never worse than its base
heuristic, here the FSM), its alternatives screened over a truncated horizon and searched at
several deviation points. The ratchet judges each change with the rollout driver's future, not
the search's, so it also refuses some changes the search would have turned into gains later.

What a decision costs: the alternatives of the next decision are mostly carried over from when
they were deeper deviations, so each decision drives the copy one decision further per cached
candidate plus at most ``rollouts_per_decision`` new rollouts (deviations entering the
``depth`` window, or replacing those a plan change dropped), every alternative of the next
decision that was not cached, and the drive to the end of the episode of each candidate that
passes the screen. A deviation the safety filter overrode into the plan's own period
(``drop_merged``: same executed behaviour, same node) is dropped after that period: from there it
is the plan less an override's penalty, so it could never replace it, and the decisions are the
same without driving it on (in heavy traffic a third of the deviations, half the periods). The
Two options cut the confirmations, which cost the most (a candidate driven to the end of the
episode, most of them refused there): ``confirm_screen`` drives a screened candidate first to
that many horizons and refuses it there unless it still beats the plan (whose score there is
known: it is driven to the end); ``refusal_memory`` does not confirm again a move refused at
most that many decision points earlier. Both change decisions but not the guarantee, since no
change is ever made unconfirmed. The
copy records no trace (the harness's env does), which makes a period
about a third cheaper; the dynamics do not depend on it (``tests/test_lookahead.py`` checks
that every plan the copy predicted is what the env then did). ``stats`` counts decisions,
rollouts, periods driven on the copy, plan changes and candidates refused at the end. With the
shipped settings a decision cost 5–27 ms of CPU (a lap 2–7 s) over the scenarios of
``configs/scenarios.yaml`` (``benchmarks/lookahead_gain.py``, 6 laps each), the most in heavy traffic
and the exit scenarios.

The harness gives the driver the env it drives: ``agents.make("lookahead", env=env)`` or
``driver.bind(env)`` (``training.evaluation.rollout.run_episode`` binds every driver that has
``bind``). A ``copy.deepcopy`` of the driver drives the same env (the env is what it drives, not
what it is); a pickled copy must be bound again.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from agents.baselines import IdmAgent
from agents.fsm import FsmAgent
from agents.mobil import MobilAgent
from envs.config import ConfigError, choice, flag, integer, load_yaml, number, resolve
from envs.env import EnvState, HighwayLoopEnv
from envs.planning.behaviour import Behaviour

END = math.inf
"""A horizon past the end of any episode: drive to where the episode ends."""

ROLLOUT_DRIVERS = {"fsm": FsmAgent, "mobil": MobilAgent, "idm": IdmAgent}
"""The drivers ``rollout_driver`` may name: each drives a plan on after its last deviation."""

LOOKAHEAD_SCHEMA = {
    "horizon": number(gt=0),                    # s
    "depth": integer(ge=1),                     # decision points
    "rollouts_per_decision": integer(ge=0),
    "min_gain": number(ge=0),                   # m
    "terminal_time": number(ge=0),              # s
    "rollout_driver": choice(*ROLLOUT_DRIVERS),
    "confirm": choice("plan", "driver", "off"),
    "drop_merged": flag(),
    "confirm_screen": number(ge=0),             # horizons (0: off)
    "refusal_memory": integer(ge=0),            # decisions
    "penalties.*": number(ge=0),                # m (per event)
}
"""Every key of ``configs/lookahead.yaml`` and what it allows."""


def lookahead_config(overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """``configs/lookahead.yaml`` with ``overrides`` merged and checked (ConfigError naming the key)."""
    return resolve(load_yaml("lookahead.yaml"), overrides, LOOKAHEAD_SCHEMA, where="lookahead")


# --- plans -----------------------------------------------------------------------------------------

@dataclass
class Plan:
    """Behaviours from decision ``start`` on, and what they led to on the copy.

    Node i is the env before decision ``start + i`` (i = 0 … len(actions)): its ``info`` (what the
    drivers read), the distance driven, the penalties collected so far, the speed, and its
    snapshot — kept at the first node, the last (to drive on from) and the deviation points in
    use; None elsewhere (:meth:`LookaheadAgent._state_at` replays it from an earlier one).
    """

    start: int
    infos: list[dict]
    states: list[EnvState | None]
    distance: list[float]
    penalty: list[float]
    speed: list[float]
    actions: list[int] = field(default_factory=list)
    driver_from: int = 0          # decisions from this one on are the rollout driver's
    finished: bool = False        # the laps were completed at the last node
    ended: bool = False           # the episode ended at the last node (finished, crashed, timed out)
    refused: bool = False         # driven to the end of the episode, it fell short of the bar (``confirm``)
    merged: bool = False          # its deviation was overridden into the plan's own period: it only trails the plan

    @property
    def end(self) -> int:
        """The decision index of the last node."""
        return self.start + len(self.actions)

    def outcome(self, goal: float | None = None) -> tuple[float, float]:
        """Of a plan driven to the end of the episode: its mean speed and its mean speed less the
        penalties spread over its time (m/s). On a route (``goal``: the metres from the
        episode's start to the first pass of its exit) the speed is that of reaching the goal,
        ``goal / time_to_goal``, and 0 if the exit was never taken: a success beats a failure,
        a sooner one a later one (a lap more to take the exit on its second pass is slower)."""
        time = max(float(self.infos[-1]["time"]), 1e-9)
        if goal is None:
            return self.distance[-1] / time, (self.distance[-1] - self.penalty[-1]) / time
        reached = self.infos[-1].get("time_to_goal")
        speed = goal / max(float(reached), 1e-9) if reached is not None else 0.0
        return speed, speed - self.penalty[-1] / time

    def branch(self, j: int) -> "Plan":
        """A plan that starts at node j of this one (nothing driven yet)."""
        return Plan(self.start + j, [self.infos[j]], [self.states[j]], [self.distance[j]], [self.penalty[j]],
                    [self.speed[j]], driver_from=self.start + j)

    def drop_first(self) -> None:
        """The first decision was taken: the plan starts at its second node."""
        for nodes in (self.infos, self.states, self.distance, self.penalty, self.speed, self.actions):
            del nodes[0]
        self.start += 1

    def splice(self, other: "Plan") -> None:
        """Follow ``other`` from its first node (a node of this plan) on."""
        j = other.start - self.start
        for name in ("infos", "states", "distance", "penalty", "speed", "actions"):
            setattr(self, name, getattr(self, name)[:j] + getattr(other, name))
        self.driver_from, self.finished, self.ended = other.driver_from, other.finished, other.ended
        self.refused = False


NODE_KEYS = ("time", "distance", "progress", "s", "d", "speed", "behaviour_requested", "behaviour_executed",
             "overridden", "in_manoeuvre")
"""The entries of ``info`` that tell whether the env is at the node a plan expected."""


MERGE_KEYS = tuple(key for key in NODE_KEYS if key not in ("behaviour_requested", "overridden"))
"""The entries that tell two nodes reached by different requests apart once the filter overrode one."""


def same_node(info: Mapping[str, Any], expected: Mapping[str, Any], keys: tuple[str, ...] = NODE_KEYS) -> bool:
    """Whether the env's ``info`` is the one a plan expected at this node (bit for bit, on ``keys``)."""
    return all(info.get(key) == expected.get(key) for key in keys)


# --- the driver --------------------------------------------------------------------------------------

class LookaheadAgent:
    """Privileged reference: behaviour plans searched on copies of the env (see the module docstring).

    :param config: overrides of ``configs/lookahead.yaml`` (also as keyword arguments).
    :param env: the env it will drive (or ``bind(env)`` later): a ``HighwayLoop-v0`` env or a
        wrapper of one.
    """

    name = "lookahead (privileged)"

    def __init__(self, config: Mapping[str, Any] | None = None, *, env: Any = None, **kwargs: Any) -> None:
        overrides = dict(config or {})
        overrides.update(kwargs)
        self.config = lookahead_config(overrides)
        self.driver = ROLLOUT_DRIVERS[self.config["rollout_driver"]]()
        self.stats = dict.fromkeys(("decisions", "restarts", "rollouts", "periods", "plan_changes", "refused",
                                    "merged"), 0)
        """Counts since construction: decisions, searches started afresh (the first of each episode
        included), rollouts (new candidate plans), decision periods driven on the copy, plan changes,
        candidates that won at the horizon but lost by the end of the episode, and rollouts dropped
        after one period because the filter had turned them into the plan's own."""
        self._env: HighwayLoopEnv | None = None
        self._sim: HighwayLoopEnv | None = None
        self._plan: Plan | None = None
        self._floor: tuple[float, float] | None = None  # the rollout driver's own outcome (confirm: driver)
        self._candidates: dict[tuple[int, int], Plan] = {}
        self._refusals: list[tuple[int, int]] = []  # (deviation point, behaviour) of the candidates refused
        self._now = -1
        self.first_periods: dict[int, dict] = {}
        """At the last decision, every allowed behaviour -> the env's ``info`` after one decision period
        of it (what the search drove on the copy anyway): whether the safety filter overrode it, for one."""
        if env is not None:
            self.bind(env)

    # --- the agent protocol ---------------------------------------------------------------------

    def bind(self, env: Any) -> None:
        """Drive ``env`` (a ``HighwayLoop-v0`` env or a wrapper of one): the env whose snapshots
        are searched. Its copy is made again only when the config differs."""
        unwrapped = getattr(env, "unwrapped", env)
        if not isinstance(unwrapped, HighwayLoopEnv):
            raise ConfigError(f"lookahead: it searches copies of a HighwayLoop-v0 env, got {type(unwrapped).__name__}")
        self._env = unwrapped
        if self._sim is None or self._sim.config != unwrapped.config:
            self._sim = HighwayLoopEnv(copy.deepcopy(unwrapped.config))
            self._sim.record_trace = False  # its info carries no trace (and see _restore)
        self._plan, self._candidates = None, {}

    def reset(self, seed: int | None = None) -> None:
        self._plan, self._candidates, self._now, self.first_periods = None, {}, -1, {}
        self._refusals = []
        self.driver.reset(seed)

    def act(self, obs: np.ndarray, info: dict) -> Behaviour:
        """The first behaviour of the best plan found from the env's current state."""
        if self._env is None:
            raise ConfigError("lookahead: bind it to the env it drives first: agents.make('lookahead', env=env) "
                              "or driver.bind(env) (training.evaluation.rollout.run_episode does this)")
        self._now += 1
        self.stats["decisions"] += 1
        horizon = self._now + self._periods()
        self._follow_or_restart(info, horizon)
        self._grow(self._plan, horizon)
        self._search(horizon)
        self._choose_next(horizon)
        action = self._plan.actions[0]
        if not self._env.action_masks()[action]:  # not expected: every plan is made of allowed moves
            self._plan = None
            return Behaviour.ACC
        return Behaviour(action)

    # --- carrying the plan over -------------------------------------------------------------------

    def _periods(self) -> int:
        """N, the decisions to the horizon."""
        return max(int(round(self.config["horizon"] / self._env.decision_period)), 1)

    def _follow_or_restart(self, info: Mapping[str, Any], horizon: int) -> None:
        """Carry the plan over when the env is at its second node; else start from the rollout
        driver's plan from the env's state, to the end of the episode when plan changes are
        confirmed there (its outcome is then the floor of ``confirm: driver``)."""
        p = self._plan
        if p is not None and p.start == self._now - 1 and p.actions and same_node(info, p.infos[1]):
            p.drop_first()
            if p.states[0] is None:
                p.states[0] = self._env.get_state()  # the same state (the copy is the env)
            self._candidates = {key: c for key, c in self._candidates.items() if key[0] >= self._now}
            return
        self.stats["restarts"] += 1
        self._plan = Plan(self._now, [dict(info)], [self._env.get_state()], [float(info["distance"])], [0.0],
                          [float(info["speed"])], driver_from=self._now)
        self._candidates = {}
        confirmed = self.config["confirm"] != "off"
        self._grow(self._plan, END if confirmed else horizon)
        self._floor = self._plan.outcome(self._goal()) if confirmed else None

    # --- the search --------------------------------------------------------------------------------

    def _search(self, horizon: int) -> None:
        """New deviations at decision points 1 … ``depth`` − 1, nearest first, within the budget;
        each replaces the plan if it beats it."""
        p = self._plan
        budget = self.config["rollouts_per_decision"]
        for j in range(1, min(self.config["depth"], len(p.actions))):
            for b in self._alternatives(p, j):
                key = (p.start + j, b)
                if key in self._candidates:
                    continue
                if budget == 0:
                    return
                budget -= 1
                candidate = self._deviate(p, j, b, horizon, self._to_beat(horizon))
                if not self._consider(candidate, horizon):
                    self._candidates[key] = candidate

    def _choose_next(self, horizon: int) -> None:
        """Every alternative of the next decision, driven to the full horizon (carried over or
        new) unless it cannot beat the plan; the best that replaces the plan does."""
        p = self._plan
        to_beat = self._to_beat(horizon)
        options = []
        for b in self._alternatives(p, 0):
            candidate = self._candidates.get((p.start, b))
            if candidate is None:
                candidate = self._candidates[(p.start, b)] = self._deviate(p, 0, b, horizon, to_beat)
            else:
                self._grow(candidate, horizon, to_beat)
            options.append(candidate)
        self.first_periods = {p.actions[0]: p.infos[1], **{c.actions[0]: c.infos[1] for c in options}}
        ranked = sorted((c for c in options if self._complete(c, horizon)), key=lambda c: -self.score(c, horizon))
        any(self._consider(c, horizon) for c in ranked)  # the first that is taken ends it

    def _alternatives(self, p: Plan, j: int) -> list[int]:
        """The allowed behaviours at node j of ``p`` whose plan (b, then the rollout driver) is not ``p``."""
        mask = self._env.action_masks() if j == 0 else p.infos[j]["action_mask"]
        same = p.driver_from <= p.start + j + 1
        return [b for b in range(len(Behaviour)) if mask[b] and not (same and b == p.actions[j])]

    def _to_beat(self, horizon: int) -> float:
        """The score a candidate must exceed at the horizon to replace the plan."""
        return self.score(self._plan, horizon) + self.config["min_gain"]

    @staticmethod
    def _complete(p: Plan, horizon: int) -> bool:
        """Driven to the horizon (or the episode's end), not stopped early as hopeless."""
        return p.ended or p.end >= horizon

    def _consider(self, candidate: Plan, horizon: int) -> bool:
        """Make ``candidate`` the plan if it beats the plan by ``min_gain`` at the horizon and
        (``confirm``) does well enough by the end of the episode; the candidates that deviate
        after it are then dropped."""
        if (candidate.refused or candidate.merged or not self._complete(candidate, horizon)
                or self.score(candidate, horizon) <= self._to_beat(horizon)):
            return False
        if self.config["confirm"] != "off" and (self._refused_lately(candidate) or not self._holds_to_the_end(candidate)):
            return False
        first = (candidate.start, candidate.actions[0])
        self._candidates = {key: c for key, c in self._candidates.items()
                            if key[0] < candidate.start or (key[0] == candidate.start and key != first)}
        self._plan.splice(candidate)
        self.stats["plan_changes"] += 1
        return True

    def _holds_to_the_end(self, candidate: Plan) -> bool:
        """Driven on by the rollout driver to the end of the episode, does ``candidate`` end with
        a mean speed at least the plan's (``confirm: plan``; and more of it once the penalties are
        taken off), or at least the rollout driver's own episode (``confirm: driver``; and as much
        with the penalties off)? If not, it is marked refused: the answer never changes, since
        the plan's outcome only rises and the driver's is fixed. With ``confirm_screen`` it is
        first driven to that many horizons and refused there unless it still beats the plan by
        ``min_gain`` (the plan is driven to the end, so its score there is known)."""
        if self.config["confirm_screen"] > 0 and not self._still_ahead(candidate):
            return self._refuse(candidate)
        self._grow(candidate, END)
        speed, value = candidate.outcome(self._goal())
        if self.config["confirm"] == "plan":
            bar_speed, bar_value = self._plan.outcome(self._goal())
            holds = value > bar_value and speed >= bar_speed
        else:
            bar_speed, bar_value = self._floor
            holds = value >= bar_value and speed >= bar_speed
        return holds or self._refuse(candidate)

    def _still_ahead(self, candidate: Plan) -> bool:
        """Driven on to ``confirm_screen`` horizons, does ``candidate`` still beat the plan there?"""
        at = self._now + max(int(round(self.config["confirm_screen"] * self._periods())), 1)
        self._grow(candidate, at)
        return candidate.ended or self.score(candidate, at) > self.score(self._plan, at) + self.config["min_gain"]

    def _refuse(self, candidate: Plan) -> bool:
        """Mark ``candidate`` refused (and remember its deviation for ``refusal_memory``); False."""
        candidate.refused = True
        self.stats["refused"] += 1
        self._refusals.append((candidate.start, candidate.actions[0]))
        return False

    def _refused_lately(self, candidate: Plan) -> bool:
        """Was the same behaviour refused at a deviation point at most ``refusal_memory`` decisions
        before this candidate's? A later start of the same move is then not driven to the end
        again (the decisions change; the guarantee does not: no change is made unconfirmed)."""
        memory = self.config["refusal_memory"]
        if memory == 0:
            return False
        self._refusals = [(k, b) for k, b in self._refusals if k >= self._now - memory]
        b = candidate.actions[0]
        return any(move == b and candidate.start - memory <= k <= candidate.start for k, move in self._refusals)

    def _goal(self) -> float | None:
        """The route's goal for :meth:`Plan.outcome` (None without a route)."""
        route = getattr(self._env, "route", None)
        return None if route is None else route.first_pass

    def score(self, p: Plan, at: int) -> float:
        """``distance − penalties + terminal_time × speed`` of ``p`` at decision ``at``; past the end
        of an ended plan what it had there, for completed laps as if driven on at the speed limit."""
        i = at - p.start
        t_end = self.config["terminal_time"]
        if i < len(p.distance):
            return p.distance[i] - p.penalty[i] + t_end * p.speed[i]
        if not p.ended:
            raise ValueError(f"lookahead: the plan from decision {p.start} is not driven to decision {at}")
        base = p.distance[-1] - p.penalty[-1]
        if not p.finished:
            return base
        v_limit = self._env.v_limit
        return base + v_limit * (at - p.end) * self._env.decision_period + t_end * v_limit

    # --- driving the copy ---------------------------------------------------------------------------

    def _deviate(self, p: Plan, j: int, b: int, horizon: int, to_beat: float) -> Plan:
        """Leave ``p`` at node j with behaviour b, then the rollout driver towards the horizon."""
        candidate = p.branch(j)
        candidate.states[0] = self._state_at(p, j)
        self._restore(candidate.states[0])
        self._drive(candidate, b)
        candidate.driver_from = candidate.start + 1
        self.stats["rollouts"] += 1
        if (self.config["drop_merged"] and candidate.infos[1]["overridden"] and j + 1 < len(p.infos)
                and same_node(candidate.infos[1], p.infos[j + 1], MERGE_KEYS)):
            # the filter turned b into the plan's own period: from here it is the plan less an override
            # penalty (the rollout driver does not read the override flag), so it can never beat it
            candidate.merged = True
            self.stats["merged"] += 1
            return candidate
        self._grow(candidate, horizon, to_beat, restored=True)
        return candidate

    def _grow(self, p: Plan, horizon: float, to_beat: float | None = None, restored: bool = False) -> None:
        """The rollout driver drives ``p`` on to decision ``horizon`` (or the episode's end), or
        until it could no longer score more than ``to_beat`` there even at the speed limit
        (the rest of the way is then driven only if it is grown again, against a lower bar).
        ``restored``: the copy is at ``p``'s last node already."""
        if p.merged:
            return
        while not self._complete(p, horizon) and (to_beat is None or self._best_case(p, horizon) > to_beat):
            if not restored:
                self._restore(p.states[-1])
                restored = True
            self._drive(p, self.driver.act(None, p.infos[-1]))
        if p.states[-1] is None:
            p.states[-1] = self._sim.get_state()

    def _best_case(self, p: Plan, horizon: int) -> float:
        """The most ``p`` could score at the horizon: at the speed limit from its last node on
        (the executor never exceeds it, and penalties only ever lower a score)."""
        v_limit, t_end = self._env.v_limit, self.config["terminal_time"]
        return (p.distance[-1] - p.penalty[-1] + v_limit * (horizon - p.end) * self._env.decision_period
                + t_end * v_limit)

    def _drive(self, p: Plan, action: int) -> None:
        """One decision period of the copy (which is at ``p``'s last node), appended to ``p``. The
        snapshot of the node left is dropped unless it is a deviation point (memory: ~0.2 MB each)."""
        _, _, terminated, truncated, info = self._sim.step(int(action))
        self.stats["periods"] += 1
        if p.end > self._now + self.config["depth"] and len(p.states) > 1:
            p.states[-1] = None
        p.actions.append(int(action))
        p.infos.append(info)
        p.states.append(None)
        p.distance.append(float(info["distance"]))
        p.penalty.append(p.penalty[-1] + self._penalty(info, p.infos[-2]))
        p.speed.append(float(info["speed"]))
        # an exit taken ends the episode as completed laps do: as if driven on at the limit
        p.finished = bool(info["lap_complete"] or info.get("exit_taken", False))
        p.ended = bool(terminated or truncated)

    def _penalty(self, info: Mapping[str, Any], before: Mapping[str, Any]) -> float:
        """Metres off the score for what happened in one decision period (``before``: the info
        it started from)."""
        pen = self.config["penalties"]
        reason = info.get("termination_reason") or ""
        began_change = bool(info["in_manoeuvre"]) and not before["in_manoeuvre"]
        return (pen["collision"] * bool(info["collision"]) + pen["off_road"] * bool(info["off_road"])
                + pen["no_legal_trajectory"] * reason.startswith("no legal trajectory")
                + pen["override"] * bool(info["overridden"]) + pen["lane_change"] * began_change
                + pen["follower_hard_brake"] * int(info["follower_hard_brakes"])
                + pen["closure"] * bool(info.get("closure_incursion", False))
                + pen["missed_exit"] * (int(info.get("missed_exits", 0)) - int(before.get("missed_exits", 0))))

    def _state_at(self, p: Plan, j: int) -> EnvState:
        """The snapshot of node j of ``p``, replayed (and kept) from the nearest kept one before it."""
        if p.states[j] is not None:
            return p.states[j]
        k = max(i for i in range(j) if p.states[i] is not None)
        self._restore(p.states[k])
        for i in range(k, j):
            _, _, _, _, info = self._sim.step(p.actions[i])
            self.stats["periods"] += 1
            if not same_node(info, p.infos[i + 1]):
                raise RuntimeError(f"lookahead: replaying decision {p.start + i} gave another state "
                                   "than driving it did (the env is not deterministic given its snapshot)")
            p.states[i + 1] = self._sim.get_state()
        return p.states[j]

    def _restore(self, state: EnvState) -> None:
        """Put the copy at ``state``, recording no trace. Besides the snapshot API this is the one
        thing set inside the copy: ``set_state`` wants the env's own config (``record_trace``
        included), and a traced period costs about 1.5 times an untraced one."""
        self._sim.set_state(state)
        self._sim.world.recording = False

    # --- copies ------------------------------------------------------------------------------------

    def __deepcopy__(self, memo: dict) -> "LookaheadAgent":
        if self._env is not None:
            memo[id(self._env)] = self._env  # a copy drives the same env
        twin = object.__new__(type(self))
        memo[id(self)] = twin
        twin.__dict__.update(copy.deepcopy(self.__dict__, memo))
        return twin

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_env"] = None  # the env it drives is not part of it: bind the unpickled copy
        return state
