"""``HighwayLoop-v0``: the Gymnasium environment, a thin shell over the world and the executor.

One step is one decision period: the executor plans the agent's behaviour and drives the
world's ticks (:meth:`envs.planning.executor.Executor.run_period`); the shell turns what
happened into a reward, the episode's end and ``info``, highway-env's shape:
simulate → ``_rewards`` → ``_is_terminated`` / ``_is_truncated`` → ``_info``.
"""

from __future__ import annotations

import copy
import math
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.compile_ahead import start_if_cold
from envs.config import env_config
from envs.observation import KinematicsObservation, SceneObservation
from envs.planning.behaviour import Behaviour, as_behaviour
from envs.planning.executor import Executor, PeriodResult
from envs.render import TopDownRenderer
from envs.sim.road import load_road
from envs.sim.scene import Scene, build_scene
from envs.sim.traffic import Closures
from envs.sim.traffic_config import resolve_traffic_config
from envs.sim.world import World
from envs.task import RouteBook, TaskSpec
from envs.units import MPH
from envs.vector import PerEnvDict

REWARD_PARTS = ("progress", "collision", "off_road", "override", "lane_change", "exit_taken", "missed_exit",
                "closure")
TASK_REWARDS = ("exit_taken", "missed_exit", "closure")
"""The reward's parts that only a task can earn (0 without one)."""


class TaskOutcome(NamedTuple):
    """What a decision period did for the task: an exit taken, exits missed, a closed lane
    entered, and whether the ego touched a car (not a closure's block)."""

    exit_taken: bool
    missed_exits: int
    closure_incursion: bool
    collision: bool


class EnvState(NamedTuple):
    """A snapshot of a :class:`HighwayLoopEnv`'s episode (:meth:`HighwayLoopEnv.get_state`).

    Opaque to its users: pass it to :meth:`HighwayLoopEnv.set_state` of the env it came from or
    of one made with an equal config, as often as needed. It pickles (the road as its recipe).
    """

    config: dict          # the resolved config of the env it came from (set_state checks it)
    road_key: str         # the road's RoadRecipe.key()
    episode: dict         # the env's episode attributes (world, executor, ...), copied
    np_random: dict       # the env's bit-generator state
    action_random: dict   # the action space's bit-generator state (``action_space.sample()``)


class HighwayLoopEnv(gym.Env):
    """A 3-lane closed-loop highway (6946 m, 50 mph) on which an agent chooses behaviours.

    The executor turns each behaviour into jerk-minimising trajectories vetted by a safety
    filter and kept inside the hard limits (50 mph, 10 m/s², 50 m/s³ per 0.02 s tick); the
    traffic drives by IDM and MOBIL. One step is one decision period (``decision_period``, 1 s:
    50 ticks).

    ## Action Space

    ``Discrete(5)``, the :class:`envs.Behaviour` values:

    | action | behaviour | meaning |
    |---|---|---|
    | 0 | ``ACC`` | keep the lane, adaptive cruise control behind its leader |
    | 1 | ``ACCEL_LANE_CHANGE_LEFT`` | change lane left, reaching the target lane's speed |
    | 2 | ``ACCEL_LANE_CHANGE_RIGHT`` | the same to the right |
    | 3 | ``LANE_CHANGE_LEFT`` | change lane left at the current speed |
    | 4 | ``LANE_CHANGE_RIGHT`` | the same to the right |

    A lane change in progress is carried through, a lane change towards no lane becomes ACC, and
    the safety filter may override any behaviour; ``info`` says so. :meth:`action_masks` gives
    the behaviours that make sense now (sb3-contrib's MaskablePPO convention).

    ## Observation Space

    ``observation.type: scene`` (default): ``Box(-1, 1, (45,), float32)``, the scene the FSM
    reads (``info["scene"]``) normalised; every entry is clipped to [−1, 1], and a car that is
    not there reads as the far end of its range, never NaN or inf. With v_lim the speed limit,
    R = ``observation.sensor_range`` (150 m), TTC/TIV scaled as 2·min(x, cap)/cap − 1 with caps
    ``max_ttc`` (10 s) and ``max_tiv`` (5 s), none read as the cap:

    | index | meaning | min | max |
    |---|---|---|---|
    | 0 | ego speed: 2·v/v_lim − 1 | −1 | 1 |
    | 1 | ego acceleration magnitude / ``limits.max_accel`` | 0 | 1 |
    | 2 | ego lane: 2·lane/(lanes − 1) − 1 | −1 | 1 |
    | 3 | offset from the lane centre / half a lane width | −1 | 1 |
    | 4 | in a lane change: +1, else −1 | −1 | 1 |
    | 5 | its direction: −1 left, 0 none, +1 right | −1 | 1 |
    | 6, 19, 32 | lane left, own, right exists: +1, else −1 | −1 | 1 |
    | 7, 20, 33 | its leader's gap / R (none: 1) | −1 | 1 |
    | 8, 21, 34 | its leader's speed − ego speed, / v_lim (none: 0) | −1 | 1 |
    | 9, 22, 35 | its leader's TTC, scaled | −1 | 1 |
    | 10, 23, 36 | its leader's TIV, scaled | −1 | 1 |
    | 11, 24, 37 | its follower's gap / R (none: −1) | −1 | 1 |
    | 12, 25, 38 | its follower's speed − ego speed, / v_lim (none: 0) | −1 | 1 |
    | 13, 26, 39 | its follower's TTC, scaled | −1 | 1 |
    | 14, 27, 40 | its follower's TIV, scaled | −1 | 1 |
    | 15, 28, 41 | the second car ahead: gap / R (none: 1) | −1 | 1 |
    | 16, 29, 42 | its speed − ego speed, / v_lim (none: 0) | −1 | 1 |
    | 17, 30, 43 | the third car ahead: gap / R (none: 1) | −1 | 1 |
    | 18, 31, 44 | its speed − ego speed, / v_lim (none: 0) | −1 | 1 |

    (45 = 6 + 3 × 13 with ``observation.flow_cars: 3``; each further flow car adds two entries
    per lane.) With ``observation.task_features`` (default) 10 entries follow: the next exit and
    the closures per lane (:func:`envs.task.task_features`; "none" where there is no task), so
    every scenario has the same space, ``Box(-1, 1, (55,), float32)``. With
    ``observation.neighbour_offsets`` (off by default) 6 more follow: the left, own and right
    lane's leader and follower, each one's offset from its lane's centre in half lane widths (+ to
    the right, 0 for nobody; :func:`envs.observation.neighbour_offsets`).
    ``observation.type: kinematics``: ``Box(-1, 1, (10, 5), float32)``, the ego and
    its nearest cars, one row each: presence, Δs / R, Δd / road width, Δv / v_lim, lateral speed
    / ``max_lateral_speed`` (the ego's row: 1, 0, 2·d/width − 1, 2·v/v_lim − 1, 0; absent cars 0).

    ## Rewards

    The sum of ``info["rewards"]``, weights in ``reward.*``: ``progress`` × the metres driven
    along the road over those of a decision period at the speed limit (so about 1.0 per step at
    the limit); ``collision`` (−10) and ``off_road`` (−10) when they happen; ``override``
    (−0.05) when the safety filter changed the behaviour; ``lane_change`` (see :meth:`_rewards`);
    with a task (``task``, :mod:`envs.task`): ``exit_taken`` (+10) once when the route's exit is
    taken, ``missed_exit`` (−5) for each exit passed outside its lane, ``closure`` (−10) when the
    ego enters a closed lane.

    ## Episode End

    Terminated on a collision, on leaving the road, when the ego has driven ``laps`` loops (it
    stops on the finish line), or when no trajectory passes the limit checks and the points
    already committed have run out (the planner's last resort drives on along them and stops as
    gently as the limits allow; only if even that is illegal is the car left with nothing legal
    to drive). Truncated at ``time_limit`` seconds of simulated time. On the final step of every
    episode ``info["termination_reason"]`` says why it ended: ``"collision"``, ``"off_road"``,
    ``"laps complete"``, ``"time limit"`` (the truncation) or ``"no legal trajectory: ..."``
    (where, and the planner's last reason); on every other step it is None. Once a step has
    returned ``terminated=True``, ``step()`` raises ``gymnasium.error.ResetNeeded`` until the next
    ``reset()`` (as it does before the first one: a collision is paid once, not every step after);
    a snapshot taken before the end (:meth:`get_state`) can still be restored and stepped on.

    With a route (``task.exits``) the laps do not end the episode: taking the exit does
    (``"exit taken"``, a success), and so do ``task.max_misses`` exits missed (``"missed exits"``).
    Entering a closed lane ends it too (``"closure incursion"``; ``info["collision"]`` stays for
    cars). ``info["task"]`` reports the next exit and the closures announced ahead
    (:meth:`envs.task.TaskSpec.closures_near`), ``info["task_success"]`` on the last step whether
    the task was done (the route's first exit taken on its first pass; without a route, the laps
    completed without a closure incursion; None without a task), ``info["missed_exits"]``,
    ``info["time_to_goal"]`` (s, once the exit is taken) and ``info["closure_incursion"]``.

    ## Arguments

    ``gymnasium.make("HighwayLoop-v0", config={...}, render_mode=None)``: ``config`` is a nested
    dict merged over ``configs/env.yaml`` (unknown keys and bad values raise ``ValueError``
    naming the key; the resolved dict is ``env.unwrapped.config``); among its keys ``map``,
    ``traffic`` (``light``, ``medium``, ``heavy`` or a dict), ``vehicles_count``, ``laps``,
    ``decision_period``, ``latency_ticks``, ``safety_filter``, ``record_trace``.
    ``render_mode``: ``"rgb_array"`` (frames as arrays) or ``"human"`` (a window).

    ## Copies and snapshots

    ``copy.deepcopy(env)`` (of the wrapper stack or of ``env.unwrapped``) and a pickle round trip
    give an env that continues bit for bit like the original: the same observations, rewards and
    ``info`` (traces included) for the same actions, the same ``np_random`` and
    ``action_space.sample()`` draws. A deepcopy shares what never changes (the road, the
    planner, the traffic's drivers and lane tables); pickle writes the road as its recipe, and
    unpickling finds the live road of that recipe or rebuilds it (about a second, once per
    process). A copy opens its own window when it renders.

    For searches, :meth:`get_state` returns an :class:`EnvState`, a snapshot of everything that
    determines the future (the world and its traffic, the executor's committed plan and
    manoeuvre, the episode's time and counters, ``np_random`` and the action space's generator),
    and :meth:`set_state` restores it: about 0.13 ms for the pair in heavy traffic, a tenth of a
    step (``benchmarks/copy_cost.py``). A state does not alias the env (stepping on leaves it as
    it was) and can be restored any number of times, into its env or into one made with an equal
    config, even one never reset (another config: ``ValueError`` naming the keys that differ).
    Wrappers' own counters (a ``TimeLimit``'s steps) are not in it. ``set_state`` returns
    nothing: keep the observation and ``info`` that came with the state::

        env = gymnasium.make("HighwayLoop-v0", config={"traffic": "heavy"})
        obs, info = env.reset(seed=0)
        root, sim = env.unwrapped.get_state(), env.unwrapped
        returns = dict.fromkeys(range(env.action_space.n), 0.0)
        for action in returns:                       # try each behaviour for 3 s from the root
            sim.set_state(root)
            for _ in range(3):
                _, reward, terminated, truncated, _ = sim.step(action)
                returns[action] += reward
                if terminated or truncated:
                    break
        sim.set_state(root)                          # back where the episode was
        obs, reward, terminated, truncated, info = env.step(max(returns, key=returns.get))
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(self, config: dict | None = None, render_mode: str | None = None) -> None:
        self.config = env_config(config)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        start_if_cold()  # a new machine: the world's ticks compile in a helper while the first reset compiles the rest
        cfg = self.config
        road_cfg = cfg["road"]
        self.road = load_road(cfg["map"], road_cfg["lanes"], float(road_cfg["lane_width"]),
                          float(road_cfg["reference_step"]))
        self.v_limit = float(road_cfg["speed_limit_mph"]) * MPH
        self.dt = float(cfg["dt"])
        self.decision_period = float(cfg["decision_period"])
        self.decision_ticks = int(round(cfg["decision_period"] / self.dt))
        self.task = TaskSpec.from_config(cfg, self.road)  # ConfigError naming the task key, before any work
        self._closures = _closures_of(self.task, self.road.lane_width)
        if self.task is not None and self.task.start is None:
            self.task.check_ego_start(float(self.road.wrap(cfg["ego"]["initial_s"])), int(cfg["ego"]["initial_lane"]))
        # a route ends at its exit (or its misses), never at the laps
        self.goal_distance = math.inf if self.task is not None and self.task.has_route else cfg["laps"] * self.road.length
        self.time_limit = float(cfg["time_limit"])
        self.latency_ticks = int(cfg["latency_ticks"])
        self.record_trace = bool(cfg["record_trace"])
        self.reward_weights = {part: float(cfg["reward"][part]) for part in REWARD_PARTS}
        obs_cfg = cfg["observation"]
        self.sensor_range = float(obs_cfg["sensor_range"])
        self.flow_cars = int(obs_cfg["flow_cars"])
        self._scene_obs = SceneObservation(cfg, self.v_limit) if obs_cfg["type"] == "scene" else None
        self._kin_obs = KinematicsObservation(cfg, self.v_limit) if obs_cfg["type"] == "kinematics" else None
        self.observation_space = (self._scene_obs or self._kin_obs).space
        self.action_space = spaces.Discrete(len(Behaviour))
        self.world: World | None = None
        self.executor: Executor | None = None
        self._terminated = False  # the episode ended (a collision, off the road...): step() needs a reset first
        self._renderer = None
        self._seen: tuple[World, int, Scene] | None = None  # the last scene built, its world and tick
        self._traffic_config: dict | None = None  # the resolved traffic config, at the first reset

    # --- gymnasium API ---------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self.__dict__.get("_traffic_config") is None:  # fixed by the config: resolved once (ConfigError here, as before)
            self._traffic_config = resolve_traffic_config(self.config["traffic"], self.config["vehicles_count"],
                                                          self.road.length, self.road.lanes)
        start = self.task.draw_start(self.np_random) if self.task is not None else None
        self.world = World(self.road, self.config, self.np_random, self._traffic_config, ego_start=start,
                           closures=self._closures)
        self.route = RouteBook(self.task, self.world.s) if self.task is not None and self.task.has_route else None
        self.closure_incursions = 0
        self._terminated = False
        self.executor = Executor(self.world, self.config)
        scene = self._scene()
        result = PeriodResult.of_decision(Behaviour.ACC, self.executor.decide(Behaviour.ACC, scene))
        task = self.task_view()
        info = self._info(result, _NOTHING_DONE, scene, task, dict.fromkeys(REWARD_PARTS, 0.0))
        if self.record_trace:
            self.world.take_trace()  # nothing driven yet
        return self._observe(scene, task), info

    def step(self, action):
        if self.world is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if self.__dict__.get("_terminated"):
            raise gym.error.ResetNeeded("the episode is over (step() returned terminated=True); call reset() "
                                        "before step()")
        result = self._simulate(as_behaviour(action))
        outcome = self._task_outcome(result)
        rewards = self._rewards(result, outcome)
        terminated = self._is_terminated(result, outcome)
        self._terminated = terminated
        truncated = self._is_truncated(terminated)
        scene = self._scene()
        task = self.task_view()
        info = self._info(result, outcome, scene, task, rewards, self._termination_reason(result, outcome, truncated))
        if self.render_mode == "human":
            self.render()
        return self._observe(scene, task), self._reward(rewards), terminated, truncated, info

    def action_masks(self) -> np.ndarray:
        """Behaviours that make sense now (sb3-contrib MaskablePPO convention); ResetNeeded before
        the first reset (there is no lane to judge yet)."""
        if self.executor is None:
            raise gym.error.ResetNeeded("call reset() before action_masks()")
        free = not self.executor.in_manoeuvre
        left, right = free and self.executor.lane_available(-1), free and self.executor.lane_available(1)
        return _MASKS[left, right].copy()  # (a copy: the caller may write it)

    def render(self):
        if self.world is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self._renderer is None:
            self._renderer = TopDownRenderer(self.road, self.config)
        frame = self._renderer.draw(self.world)
        if self.render_mode == "human":
            self._renderer.show(frame)
            return None
        return frame

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # --- copies and snapshots -------------------------------------------------------------------

    CONFIGURATION = ("config", "render_mode", "road", "v_limit", "dt", "decision_period", "decision_ticks",
                     "task", "_closures",
                     "goal_distance", "time_limit", "latency_ticks", "record_trace", "reward_weights",
                     "sensor_range", "flow_cars", "_scene_obs", "_kin_obs", "observation_space", "action_space",
                     "spec", "_np_random", "_renderer", "_seen", "_traffic_config")
    """Attributes fixed by the config (or, ``_np_random``, saved as its bit-generator state; the
    renderer is a window, not state; ``_seen``, the last scene, is built again for any other
    world; ``_traffic_config`` is the config's traffic resolved): every other attribute is the
    episode's, saved by :meth:`get_state`."""

    def get_state(self) -> EnvState:
        """A snapshot of everything that determines the future (see "Copies and snapshots")."""
        if self.world is None:
            raise gym.error.ResetNeeded("call reset() before get_state()")
        memo = _share_fixed_parts({id(self.config): self.config, id(self.task): self.task}, self.world)
        episode = {key: copy.deepcopy(value, memo) for key, value in self.__dict__.items()
                   if key not in self.CONFIGURATION}
        return EnvState(self.config, self.road.recipe_key, episode, self.np_random.bit_generator.state,
                        self.action_space.np_random.bit_generator.state)

    def set_state(self, state: EnvState) -> None:
        """Restore a snapshot of :meth:`get_state`, of this env or of one with an equal config;
        the snapshot stays as it was, to be restored again. ValueError naming the config keys
        that differ for a state of another config."""
        if not isinstance(state, EnvState):
            raise TypeError(f"set_state needs a state from get_state(), got {type(state).__name__}")
        if state.config is not self.config and state.config != self.config:
            keys = ", ".join(_differences(state.config, self.config)) or "?"
            raise ValueError(f"set_state: the state comes from an env with another config (differing at {keys}); "
                             "restore a state only into an env made with an equal config")
        if state.road_key != self.road.recipe_key:
            raise ValueError(f"set_state: the state comes from another road than {self.road.name!r} (its map "
                             "file was rewritten in between?); restore a state only into an env on its road")
        memo = _share_fixed_parts({id(state.config): self.config, id(self.task): self.task},
                                  state.episode.get("world"))
        for key in [k for k in self.__dict__ if k not in self.CONFIGURATION and k not in state.episode]:
            del self.__dict__[key]  # begun after the state was taken
        self.__dict__.update(copy.deepcopy(state.episode, memo))
        self.np_random.bit_generator.state = state.np_random
        self.action_space.np_random.bit_generator.state = state.action_random

    def __deepcopy__(self, memo: dict) -> "HighwayLoopEnv":
        twin = object.__new__(type(self))
        memo[id(self)] = twin
        _share_fixed_parts(memo, self.world)
        twin.__dict__.update({key: None if key in ("_renderer", "_seen") else copy.deepcopy(value, memo)
                              for key, value in self.__dict__.items()})
        return twin

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_renderer"] = None  # a window: a copy opens its own when it renders
        state["_seen"] = None
        return state

    # --- the hooks of a step --------------------------------------------------------------------

    def _simulate(self, behaviour: Behaviour) -> PeriodResult:
        """One decision period: the executor plans the behaviour and drives the world's ticks."""
        return self.executor.run_period(behaviour, self._scene(), self.decision_ticks,
                                        goal_distance=self.goal_distance)

    def _task_outcome(self, result: PeriodResult) -> TaskOutcome:
        """What the period did for the task: a touch of a closure's block is an incursion, not a
        collision; the route's book of exits is kept at every decision."""
        if self.task is None:
            return TaskOutcome(False, 0, False, bool(result.collision))
        w = self.world
        incursion, collision = False, bool(result.collision)
        if collision and self.task.closures:
            touched = w.touching()
            blocks = touched >= w.traffic.first_block
            incursion = bool(blocks.any())
            collision = bool((~blocks).any()) or not touched.size
            self.closure_incursions += incursion
        taken, missed = False, 0
        if self.route is not None and not (collision or incursion):
            taken, missed = self.route.update(w.progress, int(self.road.lane_of(w.d)), w.time)
        return TaskOutcome(taken, missed, incursion, collision)

    def _rewards(self, result: PeriodResult, outcome: TaskOutcome) -> dict[str, float]:
        """The reward's parts (``info["rewards"]``): each weight times what happened."""
        w = self.reward_weights
        return {
            "progress": w["progress"] * result.progress / (self.v_limit * self.decision_period),
            "collision": w["collision"] * outcome.collision,
            "off_road": w["off_road"] * result.off_road,
            "override": w["override"] * result.overridden,
            "lane_change": w["lane_change"] * result.lane_change_began,
            "exit_taken": w["exit_taken"] * outcome.exit_taken,
            "missed_exit": w["missed_exit"] * outcome.missed_exits,
            "closure": w["closure"] * outcome.closure_incursion,
        }

    def _reward(self, parts: dict[str, float]) -> float:
        # summed in the grouping the reward has always had, so that it is the same float (the
        # task's parts only with a task)
        total = parts["progress"] + (parts["collision"] + parts["off_road"]) + (parts["override"] + parts["lane_change"])
        if self.task is not None:
            total += sum(parts[part] for part in TASK_REWARDS)
        return float(total)

    def _is_terminated(self, result: PeriodResult, outcome: TaskOutcome) -> bool:
        route_over = self.route is not None and (outcome.exit_taken or self.route.failed)
        return bool(outcome.collision or outcome.closure_incursion or result.off_road or result.finished
                    or result.no_legal_trajectory or route_over)

    def _termination_reason(self, result: PeriodResult, outcome: TaskOutcome, truncated: bool) -> str | None:
        """Why the episode ended on this step (``info["termination_reason"]``), or None."""
        if outcome.collision:
            return "collision"
        if outcome.closure_incursion:
            return "closure incursion"
        if result.off_road:
            return "off_road"
        if result.no_legal_trajectory:
            return f"no legal trajectory: {result.no_legal_trajectory}"
        if outcome.exit_taken:
            return "exit taken"
        if self.route is not None and self.route.failed:
            return "missed exits"
        if result.finished:
            return "laps complete"
        return "time limit" if truncated else None

    def _task_success(self, reason: str | None) -> bool | None:
        """Whether the task was done, on the last step (None before it, and without a task): the
        route's first exit taken on its first pass; without a route, the laps completed without
        entering a closure."""
        if self.task is None or reason is None:
            return None
        if self.route is not None:
            return self.route.taken is not None and self.route.misses == 0
        return reason == "laps complete" and self.closure_incursions == 0

    def task_view(self) -> dict | None:
        """``info["task"]``: the next exit of the route (:meth:`envs.task.RouteBook.view`, None
        without one) and the closures announced to the ego now; None without a task."""
        if self.task is None:
            return None
        w = self.world
        lane = int(self.road.lane_of(w.d))
        return {"exit": self.route.view(w.progress, lane) if self.route is not None else None,
                "closures": self.task.closures_near(w.s, lane)}

    def _is_truncated(self, terminated: bool) -> bool:
        return bool(not terminated and self.world.time >= self.time_limit - 1e-9)

    def _info(self, result: PeriodResult, outcome: TaskOutcome, scene: Scene, task: dict | None,
              rewards: dict[str, float], termination_reason: str | None = None) -> dict[str, Any]:
        w = self.world
        info = {
            "behaviour_requested": Behaviour(result.requested),
            "behaviour_executed": result.executed,
            "overridden": bool(result.overridden),
            "override_reason": result.reason,
            "action_mask": self.action_masks(),
            # kept whole per env by vector envs; built when read (with a task, its view under "task")
            "scene": PerEnvDict.later(scene.as_dict if task is None else lambda: {**scene.as_dict(), "task": task}),
            "speed": w.speed,
            "lane": int(self.road.lane_of(w.d)),
            "s": w.s,
            "d": w.d,
            "distance": w.distance,
            "progress": w.progress,
            "time": w.time,
            "lap_complete": bool(result.finished),
            "laps": int(w.progress // self.road.length),
            "collision": outcome.collision,
            "off_road": bool(result.off_road),
            "max_accel": float(result.max_accel),
            "max_jerk": float(result.max_jerk),
            "min_ttc": result.min_ttc,
            "min_tiv": result.min_tiv,
            "follower_hard_brakes": int(result.follower_hard_brakes),
            "in_manoeuvre": self.executor.in_manoeuvre,
            "latency_ticks": self.latency_ticks,
            "reuse_time": float(self.latency_ticks * self.dt),  # s until a new trajectory can start
            "vehicle_size": (w.ego_length, w.ego_width),
            "speed_limit": self.v_limit,
            "rewards": rewards,
            "termination_reason": termination_reason,
            "task": PerEnvDict(task) if task is not None else None,
            "task_success": self._task_success(termination_reason),
            "exit_taken": outcome.exit_taken,
            "missed_exits": self.route.misses if self.route is not None else 0,
            "time_to_goal": self.route.time_to_goal if self.route is not None else None,
            "closure_incursion": outcome.closure_incursion,
        }
        if self.record_trace:
            info["trace"] = PerEnvDict(w.take_trace())  # 50 ticks, fewer at the end, 0 at reset
            info["others_size"] = (w.traffic.length.copy(), w.traffic.width.copy())
            info["others_static"] = w.traffic.is_block  # a closure's blocks: touching one is an incursion
            info["others_parked"] = w.traffic.parked  # off the road, waiting for an on-ramp (ramps only)
        return info

    # --- pieces -------------------------------------------------------------------------------

    def _scene(self) -> Scene:
        """The scene now: the one the last step returned (what the agent saw) until the world ticks on."""
        w = self.world
        seen = self.__dict__.get("_seen")  # (an env unpickled from before the cache has none)
        if seen is not None and seen[0] is w and seen[1] == w.ticks:
            return seen[2]
        scene = build_scene(w.traffic, self.road, w.s, w.d, w.speed, w.ego_length, self.sensor_range, self.flow_cars)
        self._seen = (w, w.ticks, scene)
        return scene

    def _observe(self, scene: Scene, task: dict | None) -> np.ndarray:
        if self._scene_obs is not None:
            m = self.executor.manoeuvre
            return self._scene_obs(scene, self.world.accel, m.shift if m is not None else 0, task)
        return self._kin_obs(self.world)


_NOTHING_DONE = TaskOutcome(False, 0, False, False)
"""The task's outcome of a reset: nothing driven yet."""


def _closures_of(task: TaskSpec | None, lane_width: float) -> Closures | None:
    """The traffic's closed stretches, blocks and ramps of a task (None without closures or ramps).
    With ramps, the ramp lane (the road's lane count) is closed but along them, and blocks end
    each acceleration lane over its taper."""
    if task is None or not (task.closures or task.on_ramps or task.off_ramps):
        return None
    ramp_lane = task.ramp_lane_closures(task.lanes) if task.on_ramps or task.off_ramps else []
    closed = list(task.closures) + ramp_lane
    tapers = tuple(c._replace(length=c.taper) for c in ramp_lane if c.taper > 0.0)
    blocks = [np.concatenate(parts) for parts in zip(task.blocks(lane_width), task.blocks(lane_width, tapers), strict=True)]
    on, off = task.on_ramps, task.off_ramps

    def floats(values) -> np.ndarray:
        return np.array(values, dtype=np.float64)

    return Closures(lane=np.array([c.lane for c in closed], dtype=np.int64), start=floats([c.start for c in closed]),
                    length=floats([c.length for c in closed]), block_s=blocks[0],
                    block_lane=blocks[1].astype(np.int64), block_length=blocks[2], block_width=blocks[3],
                    on_s=floats([r.s for r in on]), on_length=floats([r.length for r in on]),
                    on_speed=floats([r.speed for r in on]),
                    on_interval=floats([3600.0 / r.rate if r.rate > 0.0 else np.inf for r in on]),
                    on_queue=np.array([r.queue for r in on], dtype=np.int64), off_s=floats([r.s for r in off]),
                    off_length=floats([r.length for r in off]), off_share=floats([r.share for r in off]),
                    off_approach=floats([r.approach for r in off]))


def _mask(left: bool, right: bool) -> np.ndarray:
    mask = np.ones(len(Behaviour), dtype=bool)
    mask[Behaviour.ACCEL_LANE_CHANGE_LEFT] = mask[Behaviour.LANE_CHANGE_LEFT] = left
    mask[Behaviour.ACCEL_LANE_CHANGE_RIGHT] = mask[Behaviour.LANE_CHANGE_RIGHT] = right
    return mask


_MASKS = {(left, right): _mask(left, right) for left in (False, True) for right in (False, True)}
"""The action masks by whether a change to the left / right is possible now."""


def _share_fixed_parts(memo: dict, world: World | None) -> dict:
    """``memo`` for ``copy.deepcopy``, seeded with what an episode never writes, so that copies
    share it: the world's rules and resolved traffic config, the traffic's drivers, lane geometry
    and model constants, all fixed at reset (the road and the planner share themselves)."""
    if world is not None:
        tr = world.traffic
        for part in (world.rules, world.traffic_config, tr.config, tr.geometry, tr.model, tr.drivers, tr.assertive,
                     tr.truck):
            memo[id(part)] = part
    return memo


def _differences(a: Any, b: Any, where: str = "") -> list[str]:
    """The dotted keys at which two configs differ."""
    if not (isinstance(a, dict) and isinstance(b, dict)):
        return [] if a == b else [where or "(the whole config)"]
    found = []
    for k in sorted(set(a) | set(b), key=str):
        key = f"{where}.{k}" if where else str(k)
        found += _differences(a[k], b[k], key) if k in a and k in b else [key]
    return found
