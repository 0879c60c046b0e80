"""highway-env, seen the way this project's drivers see HighwayLoop-v0.

So that the FSM and the baselines can be compared with highway-env's published PPO/DQN scripts
on a simulator nobody here wrote, :class:`HighwayEnvBridge` wraps ``highway-v0`` /
``highway-fast-v0``: it asks highway-env for an un-normalised kinematics observation (ego row
absolute, the others relative), builds the same :class:`envs.scene.Scene` (leaders, followers,
gaps, TTC, TIV per relative lane) into ``info["scene"]``, and turns a :class:`envs.Behaviour`
into one of highway-env's meta-actions (LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER).

highway-env has no trace of Cartesian points and no jerk limits, so an episode there measures
speed, collisions, lane changes and highway-env's own reward; the rest is left at zero.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from envs.behaviour import Behaviour, as_behaviour
from envs.scene import Neighbour, Scene, _tiv, _ttc

HIGHWAY_ENVS = ("highway-v0", "highway-fast-v0")
LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER = range(5)
MPH = 0.44704

_OBSERVATION = {"type": "Kinematics", "vehicles_count": 15, "features": ["presence", "x", "y", "vx", "vy"],
                "absolute": False, "normalize": False, "see_behind": True, "order": "sorted"}


def make_highway_env(env_id: str, config: dict | None = None) -> gym.Env:
    """highway-env's env by id, with the observation the bridge reads; ValueError for other ids."""
    if env_id not in HIGHWAY_ENVS:
        raise ValueError(f"--env must be one of HighwayLoop-v0, {', '.join(HIGHWAY_ENVS)}; got {env_id!r}")
    import highway_env  # noqa: F401  (registers the envs)
    return gym.make(env_id, config={"observation": _OBSERVATION, **(config or {})})


class HighwayEnvBridge(gym.Wrapper):
    """Behaviours in, highway-env meta-actions out; ``info["scene"]`` like HighwayLoop-v0's."""

    def __init__(self, env_id: str, config: dict | None = None, *, headway: float = 1.2,
                 sensor_range: float = 150.0) -> None:
        super().__init__(make_highway_env(env_id, config))
        self.env_id = env_id
        self.headway = headway
        self.sensor_range = sensor_range
        self.action_space = gym.spaces.Discrete(len(Behaviour))
        base = self.env.unwrapped
        self.lanes = int(base.config["lanes_count"])
        self.lane_width = 4.0  # highway-env's StraightLane.DEFAULT_WIDTH
        self.period = 1.0 / float(base.config["policy_frequency"])

    # --- the scene from highway-env's observation --------------------------------------------

    def scene(self, obs: np.ndarray) -> Scene:
        base = self.env.unwrapped
        length = float(base.vehicle.LENGTH)
        ego_x, ego_y, ego_v = float(obs[0, 1]), float(obs[0, 2]), float(obs[0, 3])
        lane = int(np.clip(round(ego_y / self.lane_width), 0, self.lanes - 1))
        others = obs[1:][obs[1:, 0] > 0.5]
        dx, car_lane = others[:, 1], np.rint((ego_y + others[:, 2]) / self.lane_width).astype(int)
        speed = ego_v + others[:, 3]
        leader, follower, flow, exists = {}, {}, {}, {}
        for rel in (-1, 0, 1):
            target = lane + rel
            exists[rel] = 0 <= target < self.lanes
            leader[rel], follower[rel], flow[rel] = None, None, []
            if not exists[rel]:
                continue
            in_lane = (car_lane == target) & (np.abs(dx) < self.sensor_range)
            for k in np.flatnonzero(in_lane & (dx >= 0))[np.argsort(dx[in_lane & (dx >= 0)])][:3]:
                gap = float(dx[k]) - length
                flow[rel].append(Neighbour(gap, float(speed[k]), _ttc(gap, ego_v, speed[k]), _tiv(gap, ego_v),
                                           ego_x + float(dx[k]), ego_y + float(others[k, 2]), length))
            leader[rel] = flow[rel][0] if flow[rel] else None
            behind = np.flatnonzero(in_lane & (dx < 0))
            if behind.size:
                k = behind[np.argmax(dx[behind])]
                gap = -float(dx[k]) - length
                follower[rel] = Neighbour(gap, float(speed[k]), _ttc(gap, speed[k], ego_v), _tiv(gap, speed[k]),
                                          ego_x + float(dx[k]), ego_y + float(others[k, 2]), length)
        return Scene(ego_x, ego_y, ego_v, length, lane, self.lanes, leader, follower, flow, exists)

    def _augment(self, obs: np.ndarray, info: dict) -> dict:
        base = self.env.unwrapped
        vehicle = base.vehicle
        scene = self.scene(obs)
        info = dict(info)
        info.update(scene=scene.as_dict(), speed=float(vehicle.speed), lane=scene.lane,
                    in_manoeuvre=vehicle.lane_index != vehicle.target_lane_index,
                    vehicle_size=(float(vehicle.LENGTH), float(vehicle.WIDTH)), reuse_time=0.0,
                    speed_limit=float(np.max(vehicle.target_speeds)), collision=bool(vehicle.crashed))
        self._scene = scene
        return info

    # --- behaviours as meta-actions ----------------------------------------------------------

    def meta_action(self, behaviour: Behaviour) -> int:
        """The highway-env meta-action that carries out a behaviour."""
        if behaviour.is_lane_change:
            return LANE_LEFT if behaviour.lane_shift < 0 else LANE_RIGHT
        scene, vehicle = self._scene, self.env.unwrapped.vehicle
        lead = scene.leader[0]
        top = float(np.max(vehicle.target_speeds))
        if lead is not None and (lead.gap < self.headway * scene.ego_speed or
                                 (lead.ttc is not None and lead.ttc < 4.0)):
            return SLOWER
        if vehicle.speed < top - 0.5 and (lead is None or lead.gap > 2.0 * self.headway * scene.ego_speed):
            return FASTER
        return IDLE

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return obs, self._augment(obs, info)

    def step(self, action):
        behaviour = as_behaviour(action)
        obs, reward, terminated, truncated, info = self.env.step(self.meta_action(behaviour))
        info = self._augment(obs, info)
        info["behaviour_requested"] = behaviour
        return obs, reward, terminated, truncated, info


def run_highway_env_episode(agent, seed: int, env_id: str, config: dict | None = None):
    """One episode of a highway-env env driven by one of this project's agents."""
    from training.rollout import EpisodeResult

    env = HighwayEnvBridge(env_id, config)
    obs, info = env.reset(seed=seed)
    agent.reset(seed)
    distance = time = total_reward = 0.0
    lane_changes = steps = 0
    crashed = False
    terminated = truncated = False
    lane = info["lane"]
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(agent.act(obs, info))
        steps += 1
        distance += info["speed"] * env.period
        time += env.period
        total_reward += float(reward)
        lane_changes += info["lane"] != lane
        lane = info["lane"]
        crashed |= info["collision"]
    env.close()
    return EpisodeResult(
        agent=getattr(agent, "name", type(agent).__name__), seed=int(seed), traffic=env_id,
        laps_completed=0, lap_complete=False, distance=distance, time=time,
        mean_speed_mph=distance / max(time, 1e-9) / MPH, lap_time=None, lane_changes=lane_changes,
        overtakes=0, follower_hard_brakes=0, overrides=0, collisions=int(crashed), limit_violations=0,
        off_road=0, longest_straddle=0.0, incidents=int(crashed), max_speed_mph=0.0, max_accel=0.0,
        max_jerk=0.0, max_smoothed_accel=0.0, max_smoothed_jerk=0.0, rms_jerk=0.0, min_ttc=None,
        min_tiv=None, steps=steps, terminated=bool(terminated), truncated=bool(truncated),
        extra={"reward": total_reward})
