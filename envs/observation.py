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

import math

import numpy as np
from gymnasium import spaces
from numba import njit

from envs.sim.lanes import lane_centre
from envs.sim.scene import RELATIVE_LANES, Scene, time_or_nan
from envs.task import TASK_FEATURES, task_features

KINEMATICS_FEATURES = ("presence", "ds", "dd", "dv", "d_dot")
NEIGHBOUR_OFFSETS = 6   # observation.neighbour_offsets: the leader's and follower's in the left, own and right lane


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
        self.size = 6 + 3 * per_lane  # the scene's entries; the task's follow them
        self.task_features = bool(obs["task_features"])
        self.neighbour_offsets = bool(obs["neighbour_offsets"])
        self.exit_range, self.closure_range = float(obs["exit_range"]), float(obs["closure_range"])
        width = self.size + TASK_FEATURES * self.task_features + NEIGHBOUR_OFFSETS * self.neighbour_offsets
        self.space = spaces.Box(-1.0, 1.0, (width,), np.float32)
        self._no_task = task_features(None, self.lanes, self.exit_range, self.closure_range).astype(np.float32)

    def __call__(self, scene: Scene, accel: float, manoeuvre_shift: int, task: dict | None = None) -> np.ndarray:
        exists = np.array([scene.lane_exists[rel] for rel in RELATIVE_LANES])
        vector = scene_vector(scene.table, exists, scene.ego_speed, scene.ego_d, accel, scene.lane, self.lanes,
                              int(manoeuvre_shift), self.lane_width, self.range, self.v_limit, self.max_ttc,
                              self.max_tiv, self.max_accel, self.flow_cars, self.size)
        parts = [vector]
        if self.task_features:
            parts.append(self._no_task if task is None else
                         task_features(task, self.lanes, self.exit_range, self.closure_range).astype(np.float32))
        if self.neighbour_offsets:
            parts.append(neighbour_offsets(scene.table, scene.lane, self.lane_width))
        return parts[0] if len(parts) == 1 else np.concatenate(parts)


@njit(cache=True)
def _capped_ratio(gap: float, rate: float, cap: float) -> float:
    """``finite(gap / rate, cap)`` of a TTC or TIV (``envs.sim.primitives.ttc`` / ``tiv``): the
    cap where the rate is not above their epsilon (None there), else max(gap, 0) / rate."""
    t = time_or_nan(gap, rate)
    if not math.isfinite(t):
        return cap
    return cap if cap < t else t


@njit(cache=True)
def _car_entries(out, i, row, v_ego, ahead, r_range, v_limit, max_ttc, max_tiv) -> int:
    """A leader's (``ahead``) or follower's four entries from its table row, at ``out[i:]``."""
    if row[0] == 0.0:
        out[i], out[i + 1], out[i + 2], out[i + 3] = (1.0 if ahead else -1.0), 0.0, 1.0, 1.0
        return i + 4
    gap, speed = row[1], row[2]
    rear, front = (v_ego, speed) if ahead else (speed, v_ego)
    out[i], out[i + 1] = gap / r_range, (speed - v_ego) / v_limit
    out[i + 2] = 2.0 * _capped_ratio(gap, rear - front, max_ttc) / max_ttc - 1.0
    out[i + 3] = 2.0 * _capped_ratio(gap, rear, max_tiv) / max_tiv - 1.0
    return i + 4


@njit(cache=True, nogil=True)
def scene_vector(table, exists, v_ego, ego_d, accel, lane, lanes, shift, lane_width, r_range, v_limit, max_ttc,
                 max_tiv, max_accel, flow_cars, size):
    """The observation vector of a scene's table (``Scene.table``), every entry clipped to [−1, 1]."""
    out = np.empty(size)
    out[0] = 2.0 * v_ego / v_limit - 1.0
    out[1] = accel / max_accel
    out[2] = 2.0 * lane / max(lanes - 1, 1) - 1.0
    out[3] = (ego_d - lane_centre(lane, lane_width)) / (0.5 * lane_width)
    out[4] = 1.0 if shift else -1.0
    out[5] = float(shift)
    ahead = table.shape[1] - 1
    i = 6
    for r in range(3):
        out[i] = 1.0 if exists[r] else -1.0
        i = _car_entries(out, i + 1, table[r, 0], v_ego, True, r_range, v_limit, max_ttc, max_tiv)
        i = _car_entries(out, i, table[r, ahead], v_ego, False, r_range, v_limit, max_ttc, max_tiv)
        for j in range(1, flow_cars):
            if j < ahead and table[r, j, 0] != 0.0:
                out[i], out[i + 1] = table[r, j, 1] / r_range, (table[r, j, 2] - v_ego) / v_limit
            else:
                out[i], out[i + 1] = 1.0, 0.0
            i += 2
    return np.minimum(np.maximum(out, -1.0), 1.0).astype(np.float32)


@njit(cache=True, nogil=True)
def neighbour_offsets(table, lane, lane_width):
    """Each lane's (left, own, right) leader and follower: how far off its lane's centre it
    drives, in half lane widths (+ to the right, 0 where nobody is). Traffic keeps to the centres
    between lane changes, so an offset is a change under way: a cut-in seen before it lands."""
    out = np.zeros(NEIGHBOUR_OFFSETS, np.float32)
    follower = table.shape[1] - 1
    for r in range(3):
        centre = lane_centre(lane + r - 1, lane_width)
        for k, j in enumerate((0, follower)):
            if table[r, j, 0] != 0.0:
                out[2 * r + k] = min(max((table[r, j, 4] - centre) / (0.5 * lane_width), -1.0), 1.0)
    return out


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
