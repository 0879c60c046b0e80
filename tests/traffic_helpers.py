"""Shared pieces of the traffic tests (tests/test_traffic.py, tests/test_traffic_tick.py): a fake road
and the helpers that place cars on it and read what the traffic did."""

from __future__ import annotations

import math

import numpy as np

from envs.sim.scene import lane_neighbours
from envs.sim.primitives import idm_accel
from envs.sim.traffic import Traffic
from envs.sim.traffic_config import resolve_traffic_config
from envs.units import MPH

DT = 0.02
LOOP = 6946.0
EGO_LENGTH, EGO_WIDTH = 4.8, 1.9


class FakeRoad:
    """A loop of constant curvature: a circle (curved=True) or a straight loop (kappa = 0)."""

    def __init__(self, length: float = LOOP, curved: bool = True, lanes: int = 3, step: float = 1.0):
        self.length = float(length)
        self.lanes = lanes
        self.lane_width = 4.0
        n = int(round(length / step))
        self.grid_step = self.length / n
        self.kappa = 2.0 * math.pi / self.length if curved else 0.0
        self.kappa_grid = np.full(n, self.kappa)


def make(road: FakeRoad, traffic="medium", count=None, seed=0, ego_s=124.8, ego_lane=1, **kwargs) -> Traffic:
    cfg = resolve_traffic_config(traffic, count, road.length, road.lanes)
    return Traffic(road, cfg, np.random.default_rng(seed), ego_s, ego_lane, **kwargs)


def set_cars(tr: Traffic, s, lane, v, desired_speed=None) -> None:
    """Put the traffic into a hand-made state (cars in lane centres, no change in progress)."""
    tr.s[:] = s
    tr.lane[:] = lane
    tr.lane_from[:] = lane
    tr.d[:] = tr.lane_centres[tr.lane]
    tr.v[:] = v
    if desired_speed is not None:
        tr.desired_speed[:] = desired_speed
    tr.changing[:] = False
    tr.cooldown_left[:] = 0.0
    tr.next_decision[:] = 1e9  # nobody decides unless a test says so


def ego_model_accel(tr: Traffic, gap: float, ego_v: float, leader_v: float) -> float:
    """The IDM acceleration of the traffic's model of the ego (configs/traffic.yaml ego_model)."""
    em, idm = tr.config["ego_model"], tr.config["idm"]
    return idm_accel(ego_v, em["desired_speed_mph"] * MPH, em["time_headway"], em["min_gap"],
                     em["max_accel"], em["comfort_decel"], gap, ego_v - leader_v, idm["delta"],
                     idm["max_decel"])


def ego_leader_gap(tr: Traffic, ego_s: float, ego_lane: int) -> tuple[float, float]:
    """Gap [m] from the ego to its leader in its lane and the leader's speed (inf, 0 if none)."""
    ahead, _, _, _ = lane_neighbours(tr.s, tr.d, tr.length, tr.width, ego_s, EGO_LENGTH, tr.loop_length,
                                     tr.lane_width, tr.lanes, 0.5 * tr.loop_length, 1)
    j = int(ahead[ego_lane, 0])
    if j < 0:
        return math.inf, 0.0
    gap = float(tr.lane_distance(ego_lane, ego_s, tr.s[j])) - 0.5 * (tr.length[j] + EGO_LENGTH)
    return gap, float(tr.v[j])


def overlapping_pairs(tr: Traffic, road: FakeRoad, window: int = 8) -> np.ndarray:
    """Pairs of traffic cars whose Frenet boxes overlap (laterally and longitudinally).

    Cars are compared with their next ``window`` neighbours in s order (round the loop): any
    two overlapping cars lie within one car length in s, and at most a handful of cars fit there.
    """
    n = tr.count
    order = np.argsort(tr.s)
    found = []
    for k in range(1, min(window, n - 1) + 1):
        i, j = order, np.roll(order, -k)
        ds = np.mod(tr.s[j] - tr.s[i] + 0.5 * road.length, road.length) - 0.5 * road.length
        kappa = np.asarray(road.kappa_grid)[(tr.s[i] / road.grid_step).astype(np.int64) % len(road.kappa_grid)]
        ds_m = ds * (1.0 + kappa * 0.5 * (tr.d[i] + tr.d[j]))
        lateral = np.abs(tr.d[i] - tr.d[j]) < 0.5 * (tr.width[i] + tr.width[j])
        longitudinal = np.abs(ds_m) < 0.5 * (tr.length[i] + tr.length[j])
        hit = lateral & longitudinal
        if hit.any():
            found.append(np.column_stack([i[hit], j[hit]]))
    return np.concatenate(found) if found else np.empty((0, 2), dtype=np.int64)

def mobil_scene(extra_s=None, extra_v=25.0, **config):
    """Car 0 in lane 0 stuck behind a slow car 1; optional car 2 in lane 1 at ``extra_s``."""
    road = FakeRoad(length=20000.0, curved=False)
    n = 2 if extra_s is None else 3
    tr = make(road, dict(config), count=n, ego_s=10000.0, ego_lane=2)
    s = [1000.0, 1025.0] + ([] if extra_s is None else [extra_s])
    v = [20.0, 10.0] + ([] if extra_s is None else [extra_v])
    set_cars(tr, s=s, lane=[0, 0] + ([] if extra_s is None else [1]), v=v,
             desired_speed=[30.0, 10.0] + ([] if extra_s is None else [30.0]))
    tr.next_decision[0] = 0.0  # car 0 decides in the first tick
    return road, tr

