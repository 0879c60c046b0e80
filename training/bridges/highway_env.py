"""highway-env, seen the way this project's drivers see HighwayLoop-v0, and its adapter.

So that the FSM and the baselines can be compared with highway-env's published PPO/DQN scripts
on a simulator nobody here wrote, :class:`HighwayEnvBridge` wraps ``highway-v0`` /
``highway-fast-v0`` and leaves its observation alone: what ``reset`` and ``step`` return is
highway-env's own (by default its normalised Kinematics rows, what its example scripts train
on). Beside it the bridge keeps a second observer of its own, built with highway-env's
observation API (``observation_factory`` with an un-normalised Kinematics config: ego row
absolute, the other cars relative, cars behind included) and read with ``observe()`` after every
reset and step. From those rows it builds the same :class:`envs.sim.scene.Scene` (leaders,
followers, gaps, TTC, TIV per relative lane) into ``info["scene"]``, and it turns a
:class:`envs.Behaviour` into one of highway-env's meta-actions (LANE_LEFT, IDLE, LANE_RIGHT,
FASTER, SLOWER).

:func:`run_highway_env_episode` drives one seeded episode either through the bridge (a driver
that picks behaviours) or, with ``meta_actions=True``, on highway-env's env itself (a policy
trained there, whose actions already are meta-actions). Both measure the same things from the
simulator's ego vehicle: distance, mean and top speed, lane changes, the crash, highway-env's
return (:class:`HighwayEnvEpisode`). highway-env has no trace of Cartesian points, no jerk limits
and no lap, so nothing else is measured.

:class:`HighwayEnvAdapter` puts all of that behind :class:`training.bridges.base.EnvAdapter`
for the trainer, the evaluation harness and the CLI.
"""

from __future__ import annotations

import copy
import importlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import gymnasium as gym
import numpy as np

from envs.config import ConfigError, infer_schema, resolve
from envs.planning.behaviour import Behaviour, as_behaviour
from envs.sim.primitives import tiv, ttc
from envs.sim.scene import Neighbour, Scene
from envs.units import MPH
from training.bridges.base import EnvAdapter
from training.evaluation import report
from training.overrides import assign, parse_assignments

HIGHWAY_ENVS = ("highway-v0", "highway-fast-v0")
LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER = range(5)

# the bridge's own observer: metres and m/s, up to 14 other cars, behind the ego too
SENSOR = {"type": "Kinematics", "vehicles_count": 15, "features": ["presence", "x", "y", "vx", "vy"],
          "absolute": False, "normalize": False, "see_behind": True, "order": "sorted"}


def check_env_id(env_id: str) -> str:
    """``env_id`` when it is one of the highway-env ids the bridge wraps; ConfigError otherwise."""
    if env_id not in HIGHWAY_ENVS:
        raise ConfigError(f"highway-env bridge: the env id must be one of {', '.join(HIGHWAY_ENVS)}; got {env_id!r}")
    return env_id


def default_config(env_id: str) -> dict:
    """highway-env's default config of ``env_id`` (a fresh copy)."""
    check_env_id(env_id)
    import highway_env  # noqa: F401  (registers the envs)
    cls = gym.spec(env_id).entry_point
    if isinstance(cls, str):
        module, _, name = cls.partition(":")
        cls = getattr(importlib.import_module(module), name)
    return copy.deepcopy(cls.default_config())


def check_config(env_id: str, overrides: Mapping[str, Any] | None = None) -> dict:
    """highway-env's config of ``env_id`` with ``overrides``, in full; ConfigError naming a key
    highway-env does not have or a value not of its default's kind (a finite number where the
    default is a number, an int or a float either way; a list of numbers where it is one; a dict
    taken whole; any value where the default is null). Builds and resets one env, so
    highway-env itself vets the values too."""
    defaults = default_config(env_id)
    try:
        merged = resolve(defaults, overrides, infer_schema(defaults, sections=False, loose_numbers=True))
    except ConfigError as err:
        raise ConfigError(f"{env_id} config: {err}") from None
    given = {key: merged[key] for key in overrides or {}}  # parsed: numpy scalars as Python ones
    env = None
    try:
        env = make_highway_env(env_id, given)
        env.reset(seed=0)
        resolved = copy.deepcopy(env.unwrapped.config)
    except Exception as err:  # highway-env rejects bad values with assorted errors
        raise ConfigError(f"{env_id} config: highway-env rejected {given!r} ({type(err).__name__}: {err})") from None
    finally:
        if env is not None:
            env.close()
    return resolved


def make_highway_env(env_id: str, config: Mapping[str, Any] | None = None) -> gym.Env:
    """highway-env's env by id, its own observation and meta-actions; ConfigError for other ids."""
    check_env_id(env_id)
    import highway_env  # noqa: F401  (registers the envs)
    return gym.make(env_id, config=copy.deepcopy(dict(config or {})))


class HighwayEnvBridge(gym.Wrapper):
    """Behaviours in, highway-env meta-actions out; highway-env's observation returned as it is,
    and ``info["scene"]`` like HighwayLoop-v0's, read through the bridge's own observer."""

    def __init__(self, env_id: str, config: Mapping[str, Any] | None = None, *, headway: float = 1.2,
                 sensor_range: float = 150.0) -> None:
        super().__init__(make_highway_env(env_id, config))
        from highway_env.envs.common.observation import observation_factory

        self.env_id = env_id
        self.headway = headway
        self.sensor_range = sensor_range
        self.action_space = gym.spaces.Discrete(len(Behaviour))
        base = self.env.unwrapped
        # observes base.vehicle, whichever vehicle the last reset made
        self.sensor = observation_factory(base, dict(SENSOR))
        self.lanes = int(base.config["lanes_count"])
        self.lane_width = 4.0  # highway-env's StraightLane.DEFAULT_WIDTH
        self._scene: Scene | None = None

    # --- the scene from the bridge's own highway-env observer ---------------------------------

    def sensor_rows(self) -> np.ndarray:
        """The un-normalised Kinematics rows now: presence, x, y, vx, vy (ego absolute, others relative)."""
        return np.asarray(self.sensor.observe(), dtype=np.float64)

    def scene(self, rows: np.ndarray | None = None) -> Scene:
        rows = self.sensor_rows() if rows is None else np.asarray(rows, dtype=np.float64)
        base = self.env.unwrapped
        length = float(base.vehicle.LENGTH)
        ego_x, ego_y, ego_v = float(rows[0, 1]), float(rows[0, 2]), float(rows[0, 3])
        lane = int(np.clip(round(ego_y / self.lane_width), 0, self.lanes - 1))
        others = rows[1:][rows[1:, 0] > 0.5]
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
                flow[rel].append(Neighbour(gap, float(speed[k]), ttc(gap, ego_v, speed[k]), tiv(gap, ego_v),
                                           ego_x + float(dx[k]), ego_y + float(others[k, 2]), length))
            leader[rel] = flow[rel][0] if flow[rel] else None
            behind = np.flatnonzero(in_lane & (dx < 0))
            if behind.size:
                k = behind[np.argmax(dx[behind])]
                gap = -float(dx[k]) - length
                follower[rel] = Neighbour(gap, float(speed[k]), ttc(gap, speed[k], ego_v), tiv(gap, speed[k]),
                                          ego_x + float(dx[k]), ego_y + float(others[k, 2]), length)
        return Scene(ego_x, ego_y, ego_v, length, lane, self.lanes, leader, follower, flow, exists)

    def _augment(self, info: dict) -> dict:
        vehicle = self.env.unwrapped.vehicle
        rows = self.sensor_rows()
        scene = self.scene(rows)
        info = dict(info)
        info.update(scene=scene.as_dict(), kinematics=rows, speed=float(vehicle.speed), lane=scene.lane,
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
        return obs, self._augment(info)

    def step(self, action):
        behaviour = as_behaviour(action)
        meta = self.meta_action(behaviour)
        obs, reward, terminated, truncated, info = self.env.step(meta)
        info = self._augment(info)
        info["behaviour_requested"] = behaviour
        info["meta_action"] = meta
        return obs, reward, terminated, truncated, info


# --- episodes -------------------------------------------------------------------------------------

@dataclass
class HighwayEnvEpisode:
    """What one highway-env episode measures, from the simulator's ego vehicle (SI units, speeds
    also in mph). highway-env keeps no trace of points, so nothing else is measured."""

    agent: str
    seed: int
    env: str
    distance: float          # m of progress along highway-env's straight road
    time: float              # s driven (decisions × policy period)
    mean_speed_mph: float
    max_speed_mph: float
    lane_changes: int
    collisions: int          # 0 or 1: an episode ends at the first crash
    steps: int
    terminated: bool
    truncated: bool
    reward: float            # highway-env's return


def run_highway_env_episode(agent, seed: int, env_id: str, config: Mapping[str, Any] | None = None, *,
                            meta_actions: bool = False, env: gym.Env | None = None,
                            on_step: Callable[[gym.Env, dict], None] | None = None) -> HighwayEnvEpisode:
    """One seeded episode of a highway-env env.

    ``meta_actions=False``: one of this project's drivers (``act(obs, info) -> Behaviour``)
    through :class:`HighwayEnvBridge`. ``meta_actions=True``: a policy trained on highway-env
    (``action(obs, info) -> int``, a meta-action) on highway-env's env itself. The seed places the
    same traffic either way (the bridge's observer draws no random numbers).
    """
    own_env = env is None
    if own_env:
        env = make_highway_env(env_id, config) if meta_actions else HighwayEnvBridge(env_id, config)
    choose = agent.action if meta_actions else agent.act
    base = env.unwrapped
    period = 1.0 / float(base.config["policy_frequency"])
    obs, info = env.reset(seed=int(seed))
    agent.reset(seed)
    vehicle = base.vehicle
    x = float(vehicle.position[0])
    lane = vehicle.lane_index[2]
    distance = time = total_reward = 0.0
    top_speed = float(vehicle.speed)
    lane_changes = steps = 0
    crashed = terminated = truncated = False
    try:
        while not (terminated or truncated):
            obs, reward, terminated, truncated, info = env.step(choose(obs, info))
            vehicle = base.vehicle
            steps += 1
            distance += float(vehicle.position[0]) - x     # progress along highway-env's straight road
            x = float(vehicle.position[0])
            time += period
            total_reward += float(reward)
            top_speed = max(top_speed, float(vehicle.speed))
            lane_changes += vehicle.lane_index[2] != lane
            lane = vehicle.lane_index[2]
            crashed |= bool(vehicle.crashed)
            if on_step is not None:
                on_step(env, info)
    finally:
        if own_env:
            env.close()
    return HighwayEnvEpisode(
        agent=getattr(agent, "name", type(agent).__name__), seed=int(seed), env=env_id, distance=distance,
        time=time, mean_speed_mph=distance / max(time, 1e-9) / MPH, max_speed_mph=top_speed / MPH,
        lane_changes=int(lane_changes), collisions=int(crashed), steps=steps, terminated=bool(terminated),
        truncated=bool(truncated), reward=total_reward)


# the CSV columns of a highway-env episode, in order (lane changes per km is derived)
ROW = ("seed", "distance", "time", "mean_speed_mph", "max_speed_mph", "lane_changes", "collisions",
       "steps", "terminated", "truncated", "env", "reward")


def episode_row(result: HighwayEnvEpisode) -> dict:
    """The measured numbers of a highway-env episode, with highway-env's return as ``reward``
    and lane changes per km."""
    row = {key: getattr(result, key) for key in ROW}
    row["reward"] = float(row["reward"])
    km = result.distance / 1000.0
    row["lane_changes_per_km"] = result.lane_changes / km if km > 0 else None
    return row


# --- the adapter ----------------------------------------------------------------------------------

# on highway-env the report holds only what it measures
METRICS: dict[str, tuple[str, str]] = {
    "collisions": ("collisions / episode", ".2f"),
    "time": ("time driven [s]", ".1f"),
    "mean_speed_mph": ("mean speed [mph]", ".2f"),
    "max_speed_mph": ("top speed [mph]", ".1f"),
    "reward": ("highway-env return", ".2f"),
    "lane_changes": ("lane changes", ".2f"),
    "lane_changes_per_km": ("lane changes / km", ".2f"),
    "distance": ("distance [m]", ".0f"),
}
TABLES = (("Safety", ("collisions", "time")),
          ("Driving", ("mean_speed_mph", "max_speed_mph", "reward", "lane_changes", "lane_changes_per_km",
                       "distance")))
IQM_METRICS = ("mean_speed_mph", "collisions", "reward", "lane_changes")
# options of `highway-loop evaluate` that only HighwayLoop-v0 has
LOOP_ONLY_OPTIONS = ("--traffic", "--laps", "--no-safety-filter")


class HighwayEnvAdapter(EnvAdapter):
    """highway-v0 / highway-fast-v0: highway-env's config keys, its observation and meta-actions for
    a policy trained there, our drivers through :class:`HighwayEnvBridge`."""

    family = "highway-env"
    algorithms = ("ppo",)
    incidents_name = "collisions"
    reward_format = ".2f"
    metrics = METRICS
    tables = TABLES
    iqm_metrics = IQM_METRICS
    note = ("Our drivers act through the bridge (behaviours as meta-actions); a PPO model trained on highway-env "
            "acts on its env directly. An episode ends at the first collision. Speed is progress along the "
            "road over time driven; the return is highway-env's reward summed. highway-env measures no trace, "
            "jerk or lap: those metrics are not reported.")

    def __init__(self, env_id: str) -> None:
        self.env_id = check_env_id(env_id)

    def training_defaults(self, algo: str) -> str:
        return "ppo_highway_env.yaml"  # PPO's: the only algorithm here

    def check_algorithm(self, algo: str, where: str) -> None:
        if algo not in self.algorithms:
            raise ConfigError(f"{where}: {algo} needs action masks, which {self.env_id} (highway-env) does not "
                              f"give; use PPO there (highway-loop train --env {self.env_id} --algo ppo)")

    def check_config(self, overrides: Mapping[str, Any]) -> dict:
        return check_config(self.env_id, overrides)

    def benchmark_config(self, bench: Mapping[str, Any], *, traffic: str | None = None, laps: int | None = None,
                         safety_filter: bool = True, env_sets: Iterable[str] = ()) -> dict:
        """highway-env's config with the ``--env-config`` overrides; HighwayLoop-v0's options refused."""
        for option, given in zip(LOOP_ONLY_OPTIONS, (traffic is not None, laps is not None, not safety_filter), strict=True):
            if given:
                raise ConfigError(f"{option} is an option of HighwayLoop-v0, not of {self.env_id}; set "
                                  "highway-env's traffic with --env-config (e.g. vehicles_count=30, "
                                  "vehicles_density=1.5, duration=40)")
        env: dict = {}
        for path, value in parse_assignments(env_sets, "--env-config"):
            assign(env, path, value)
        return self.check_config(env)

    def make_env(self, config: Mapping[str, Any]) -> gym.Env:
        return make_highway_env(self.env_id, config)

    def run_episode(self, agent, seed: int, config: Mapping[str, Any], *, native_actions: bool,
                    want_trace: bool) -> tuple[dict, None]:
        """A driver through the bridge, a policy trained here on highway-env's env; no trace."""
        result = run_highway_env_episode(agent, seed, self.env_id, config, meta_actions=native_actions)
        return episode_row(result), None

    def evaluate_policy(self, agent, config: Mapping[str, Any], seeds: Sequence[int]) -> dict:
        """Mean speed, collisions (the ``incidents`` here), the return, lane changes and time driven."""
        env = make_highway_env(self.env_id, config)
        try:
            results = [run_highway_env_episode(agent, int(seed), self.env_id, meta_actions=True, env=env)
                       for seed in seeds]
        finally:
            env.close()
        collisions = float(np.mean([r.collisions for r in results]))
        return {
            "mean_speed_mph": float(np.mean([r.mean_speed_mph for r in results])),
            "incidents": collisions,
            "collisions": collisions,
            "reward": float(np.mean([r.reward for r in results])),
            "lane_changes": float(np.mean([r.lane_changes for r in results])),
            "time": float(np.mean([r.time for r in results])),
            "episodes": len(results),
        }

    def header(self, config: Mapping[str, Any]) -> dict:
        return {"duration": config["duration"], "lanes": config["lanes_count"], "vehicles": config["vehicles_count"]}

    def title(self, config: Mapping[str, Any]) -> str:
        return (f"# highway-loop benchmark on {self.env_id} (highway-env): {config['lanes_count']} lanes, "
                f"{config['vehicles_count']} vehicles, episodes of {config['duration']} s")

    def write_plots(self, summary: Mapping[str, Mapping], traces: Mapping[str, Mapping], config: Mapping[str, Any],
                    out: str | os.PathLike, confidence: float) -> None:
        """Mean speed and return with their intervals (there is no trace to plot)."""
        out = Path(out)
        report.plot_bars(summary, "mean_speed_mph", "mean speed [mph]", out / "speed.png", confidence=confidence)
        report.plot_bars(summary, "reward", "highway-env return", out / "reward.png", confidence=confidence)
