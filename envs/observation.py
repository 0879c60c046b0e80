"""Observations: the scene as a normalised float32 vector, or highway-env-style kinematics.

``scene`` (default) is built from the very scene the FSM decides on: the ego's speed, lane,
lateral offset and manoeuvre, and for each relative lane (left, own, right) whether it exists,
its leader and follower (gap, relative speed, TTC, TIV) and the lane's flow further ahead (gap
and speed of the next cars). Every entry lies in [−1, 1]; "nobody there" reads as the far end
of the range, never NaN or inf.

``kinematics`` lists the ego and its nearest cars, one row each: presence, Δs, Δd, Δv, lateral
speed, normalised as highway-env does (rows of absent cars are zero).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from envs.sim.scene import Scene, finite

KINEMATICS_FEATURES = ("presence", "ds", "dd", "dv", "d_dot")


class SceneObservation:
    """The compact vector of the scene."""

    def __init__(self, config: dict, v_limit: float) -> None:
        obs = config["observation"]
        self.range = float(obs["sensor_range"])
        self.flow_cars = int(obs["flow_cars"])
        self.max_ttc, self.max_tiv = float(obs["max_ttc"]), float(obs["max_tiv"])
        self.max_accel = float(config["limits"]["max_accel"])
        self.v_limit = v_limit
        self.lane_width = float(config["road"]["lane_width"])
        self.lanes = int(config["road"]["lanes"])
        per_lane = 1 + 4 + 4 + 2 * (self.flow_cars - 1)
        self.size = 6 + 3 * per_lane
        self.space = spaces.Box(-1.0, 1.0, (self.size,), np.float32)

    def _car(self, n, v_ego: float, ahead: bool) -> tuple[float, float, float, float]:
        if n is None:
            return (1.0 if ahead else -1.0), 0.0, 1.0, 1.0
        return (n.gap / self.range, (n.speed - v_ego) / self.v_limit,
                2.0 * finite(n.ttc, self.max_ttc) / self.max_ttc - 1.0,
                2.0 * finite(n.tiv, self.max_tiv) / self.max_tiv - 1.0)

    def __call__(self, scene: Scene, accel: float, manoeuvre_shift: int) -> np.ndarray:
        lane_centre = (scene.lane + 0.5) * self.lane_width
        v_ego = scene.ego_speed
        out = [2.0 * v_ego / self.v_limit - 1.0,
               accel / self.max_accel,
               2.0 * scene.lane / max(self.lanes - 1, 1) - 1.0,
               (scene.ego_d - lane_centre) / (0.5 * self.lane_width),
               1.0 if manoeuvre_shift else -1.0,
               float(manoeuvre_shift)]
        for rel in (-1, 0, 1):
            out.append(1.0 if scene.lane_exists[rel] else -1.0)
            out += self._car(scene.leader[rel], v_ego, True)
            out += self._car(scene.follower[rel], v_ego, False)
            flow = scene.flow[rel]
            for j in range(1, self.flow_cars):
                if j < len(flow):
                    out += (flow[j].gap / self.range, (flow[j].speed - v_ego) / self.v_limit)
                else:
                    out += (1.0, 0.0)
        # every entry clipped to [-1, 1] once, here (np.clip's bits, without its wrapper's cost)
        vec = np.array(out, dtype=np.float64)
        return np.minimum(np.maximum(vec, -1.0, out=vec), 1.0, out=vec).astype(np.float32)


class KinematicsObservation:
    """The ego and its nearest cars as rows of (presence, Δs, Δd, Δv, ḋ), highway-env style."""

    def __init__(self, config: dict, v_limit: float) -> None:
        obs = config["observation"]
        self.rows = int(obs["kinematics_vehicles"])
        self.range = float(obs["sensor_range"])
        self.width = float(config["road"]["lane_width"]) * int(config["road"]["lanes"])
        self.max_lateral_speed = float(obs["max_lateral_speed"])
        self.v_limit = v_limit
        self.space = spaces.Box(-1.0, 1.0, (self.rows, len(KINEMATICS_FEATURES)), np.float32)

    def __call__(self, world) -> np.ndarray:
        tr, road = world.traffic, world.road
        out = np.zeros((self.rows, len(KINEMATICS_FEATURES)), dtype=np.float64)
        out[0] = [1.0, 0.0, 2.0 * world.d / self.width - 1.0, 2.0 * world.speed / self.v_limit - 1.0, 0.0]
        ds = road.ds(tr.s, world.s)
        visible = np.flatnonzero(np.abs(ds) < self.range)
        nearest = visible[np.argsort(np.abs(ds[visible]), kind="stable")[: self.rows - 1]]
        if nearest.size:
            rows = slice(1, 1 + nearest.size)
            out[rows, 0] = 1.0
            out[rows, 1] = ds[nearest] / self.range
            out[rows, 2] = (tr.d[nearest] - world.d) / self.width
            out[rows, 3] = (tr.v[nearest] - world.speed) / self.v_limit
            out[rows, 4] = tr.d_dot()[nearest] / self.max_lateral_speed
        return np.clip(out, -1.0, 1.0).astype(np.float32)
