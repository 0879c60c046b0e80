"""``HighwayLoop-v0``: the Gymnasium environment, a thin shell over the world and the executor.

One step is one decision period (1 s, 50 ticks of 0.02 s by default): the agent picks a
behaviour, the executor plans it (replanning inside the period to keep following), the world
runs the ticks. The observation is built from the same scene the FSM reads (``info["scene"]``).
Reward: progress along the road, normalised so that a decision period at the speed limit earns
``reward.progress``; penalties for a collision, leaving the road, safety-filter overrides and
lane changes (weights in ``configs/env.yaml``). Terminated on a collision, off road, or when the
laps are complete; truncated at ``time_limit``.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.planning.behaviour import Behaviour, as_behaviour
from envs.config import env_config
from envs.planning.executor import Executor
from envs.observation import KinematicsObservation, SceneObservation
from envs.sim.road import Road
from envs.sim.scene import build_scene, lane_neighbours
from envs.sim.world import World
from envs.units import MPH



@lru_cache(maxsize=8)
def _road(map_name: str, lanes: int, lane_width: float, step: float) -> Road:
    """Roads are immutable and cost about a second to build: share them between envs."""
    return Road.from_config({"map": map_name, "road": {"lanes": lanes, "lane_width": lane_width,
                                                        "reference_step": step}})


class HighwayLoopEnv(gym.Env):
    """A 3-lane closed-loop highway; actions are :class:`envs.Behaviour` values."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(self, config: dict | None = None, render_mode: str | None = None) -> None:
        self.config = env_config(config)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        road_cfg = self.config["road"]
        self.road = _road(self.config["map"], road_cfg["lanes"], float(road_cfg["lane_width"]),
                          float(road_cfg["reference_step"]))
        self.v_limit = float(road_cfg["speed_limit_mph"]) * MPH
        self.dt = float(self.config["dt"])
        self.decision_ticks = int(round(self.config["decision_period"] / self.dt))
        obs_cfg = self.config["observation"]
        self._obs_kind = obs_cfg["type"]
        self._scene_obs = SceneObservation(self.config, self.v_limit)
        self._kin_obs = KinematicsObservation(self.config, self.v_limit)
        self.observation_space = self._scene_obs.space if self._obs_kind == "scene" else self._kin_obs.space
        self.action_space = spaces.Discrete(len(Behaviour))
        self.world: World | None = None
        self.executor: Executor | None = None
        self._renderer = None

    # --- gymnasium API ---------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.world = World(self.road, self.config, self.np_random)
        self.executor = Executor(self.world, self.config)
        scene = self._scene()
        outcome = self.executor.execute(Behaviour.ACC, scene)
        self._lap_done = False
        info = self._info(Behaviour.ACC, outcome, scene, {"max_accel": 0.0, "max_jerk": 0.0,
                                                           "min_ttc": None, "min_tiv": None,
                                                           "collision": False, "off_road": False,
                                                           "follower_hard_brakes": 0})
        if self.config["record_trace"]:
            self.world.take_trace()  # nothing driven yet
        return self._observe(scene), info

    def step(self, action):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        behaviour = as_behaviour(action)
        world, executor = self.world, self.executor
        scene = self._scene()
        outcome = executor.execute(behaviour, scene)
        progress0 = world.progress
        lane_changes0 = executor.lane_change is not None
        stats = {"max_accel": 0.0, "max_jerk": 0.0, "min_ttc": None, "min_tiv": None,
                 "collision": False, "off_road": False, "follower_hard_brakes": 0}
        overridden, reasons = outcome.overridden, [outcome.reason] if outcome.reason else []
        goal_distance = self.config["laps"] * self.road.length
        done = 0
        while done < self.decision_ticks:
            # run to the next replan, or sooner if a car starts to cut into the ego's path
            chunk = min(executor.ticks_to_replan(), self.decision_ticks - done)
            if world.progress + chunk * self.v_limit * self.dt >= goal_distance:
                chunk = 1  # near the finish line: tick by tick, to stop on it
            events = world.advance(chunk, watch_lane=executor.goal_lane, watch_range=executor.watch_range)
            done += events.ticks
            stats["max_accel"] = max(stats["max_accel"], world.max_accel_seen)
            stats["max_jerk"] = max(stats["max_jerk"], world.max_jerk_seen)
            stats["collision"] |= events.collision
            stats["off_road"] |= events.off_road
            stats["follower_hard_brakes"] += events.follower_hard_brakes
            if events.collision or events.off_road or world.progress >= goal_distance:
                break
            if done < self.decision_ticks and executor.wants_replan(events):
                self._watch_conflicts(stats)
                again = executor.replan(None)
                if again is not None and again.overridden:
                    overridden = True
                    reasons.append(again.reason)
        self._watch_conflicts(stats)
        self._lap_done = world.progress >= goal_distance
        began_change = executor.lane_change is not None and not lane_changes0 and behaviour.is_lane_change

        rw = self.config["reward"]
        reward = rw["progress"] * (world.progress - progress0) / (self.v_limit * self.config["decision_period"])
        reward += rw["collision"] * stats["collision"] + rw["off_road"] * stats["off_road"]
        reward += rw["override"] * overridden + rw["lane_change"] * began_change
        terminated = bool(stats["collision"] or stats["off_road"] or self._lap_done)
        truncated = bool(not terminated and world.time >= self.config["time_limit"] - 1e-9)

        scene = self._scene()
        outcome.overridden = overridden
        outcome.reason = "; ".join(r for r in reasons if r) or None
        info = self._info(behaviour, outcome, scene, stats)
        if self.render_mode == "human":
            self.render()
        return self._observe(scene), float(reward), terminated, truncated, info

    def action_masks(self) -> np.ndarray:
        """Behaviours that make sense now (sb3-contrib MaskablePPO convention)."""
        mask = np.ones(len(Behaviour), dtype=bool)
        if self.executor is None:
            return mask
        free = not self.executor.in_manoeuvre
        left, right = free and self.executor.lane_available(-1), free and self.executor.lane_available(1)
        mask[[Behaviour.ACCEL_LANE_CHANGE_LEFT, Behaviour.LANE_CHANGE_LEFT]] = left
        mask[[Behaviour.ACCEL_LANE_CHANGE_RIGHT, Behaviour.LANE_CHANGE_RIGHT]] = right
        return mask

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        from envs.render import TopDownRenderer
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

    # --- pieces -------------------------------------------------------------------------------

    def _scene(self):
        w = self.world
        return build_scene(w.traffic, self.road, w.s, w.d, w.speed, w.ego_length,
                           self.config["observation"]["sensor_range"], self.config["observation"]["flow_cars"])

    def _observe(self, scene) -> np.ndarray:
        if self._obs_kind == "scene":
            shift = self.executor.lane_change[1] - self.executor.lane_change[0] if self.executor.lane_change else 0
            return self._scene_obs(scene, self.world.accel, int(np.sign(shift)))
        return self._kin_obs(self.world)

    def _watch_conflicts(self, stats: dict) -> None:
        """Track the least TTC and TIV to the ego's leader and follower in its lane."""
        w = self.world
        tr = w.traffic
        ahead, ahead_gap, behind, behind_gap = lane_neighbours(
            tr.s, tr.d, tr.length, tr.width, w.s, w.ego_length, self.road.length, self.road.lane_width,
            self.road.lanes, 150.0, 1)
        lane = int(self.road.lane_of(w.d))
        pairs = []
        if ahead[lane, 0] >= 0:
            pairs.append((ahead_gap[lane, 0], w.speed, tr.v[ahead[lane, 0]]))
        if behind[lane] >= 0:
            pairs.append((behind_gap[lane], tr.v[behind[lane]], w.speed))
        for gap, v_rear, v_front in pairs:
            gap = max(float(gap), 0.0)
            if v_rear - v_front > 1e-6:
                ttc = gap / (v_rear - v_front)
                stats["min_ttc"] = ttc if stats["min_ttc"] is None else min(stats["min_ttc"], ttc)
            if v_rear > 1e-6:
                tiv = gap / v_rear
                stats["min_tiv"] = tiv if stats["min_tiv"] is None else min(stats["min_tiv"], tiv)

    def _info(self, requested: Behaviour, outcome, scene, stats: dict) -> dict[str, Any]:
        w = self.world
        info = {
            "behaviour_requested": Behaviour(requested),
            "behaviour_executed": outcome.executed,
            "overridden": bool(outcome.overridden),
            "override_reason": outcome.reason,
            "action_mask": self.action_masks(),
            "scene": scene.as_dict(),
            "speed": w.speed,
            "lane": int(self.road.lane_of(w.d)),
            "s": w.s,
            "d": w.d,
            "distance": w.distance,
            "progress": w.progress,
            "time": w.time,
            "lap_complete": bool(self._lap_done),
            "laps": int(w.progress // self.road.length),
            "collision": bool(stats["collision"]),
            "off_road": bool(stats["off_road"]),
            "max_accel": float(stats["max_accel"]),
            "max_jerk": float(stats["max_jerk"]),
            "min_ttc": stats["min_ttc"],
            "min_tiv": stats["min_tiv"],
            "follower_hard_brakes": int(stats["follower_hard_brakes"]),
            "in_manoeuvre": self.executor.in_manoeuvre,
            "latency_ticks": int(self.config["latency_ticks"]),
            "reuse_time": float(self.config["latency_ticks"] * self.dt),  # s until a new trajectory can start
            "vehicle_size": (w.ego_length, w.ego_width),
            "speed_limit": self.v_limit,
        }
        if self.config["record_trace"]:
            info["trace"] = w.take_trace()
            info["others_size"] = (w.traffic.length.copy(), w.traffic.width.copy())
        return info
