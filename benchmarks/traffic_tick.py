"""Benchmark: wall time of one 0.02 s traffic tick (envs.sim.traffic.Traffic.step) on one core.

Runs the density presets and fixed car counts on the default-size loop (the project's road if
``envs.sim.road`` is importable, else a circle of the same length) around an ego driven by the
traffic's own ego model (IDM) in lane 1. JIT compilation is excluded: each case warms up first,
and only the ``step`` calls are timed.

    python benchmarks/traffic_tick.py [--ticks 5000]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from envs.sim.traffic import MPH, Traffic, idm_accel, leaders_followers, resolve_traffic_config  # noqa: E402

DT = 0.02
EGO_LENGTH, EGO_WIDTH, EGO_LANE = 4.8, 1.9, 1


class CircleRoad:
    """Fallback road: a circle of the Udacity loop's length (duck-typed like envs.sim.road.Road)."""

    def __init__(self, length: float = 6946.0, step: float = 1.0):
        self.length, self.lanes, self.lane_width = length, 3, 4.0
        n = int(round(length / step))
        self.grid_step = length / n
        self.kappa_grid = np.full(n, 2.0 * math.pi / length)


def load_road():
    try:
        from envs.sim.road import Road
        return Road.default(), "envs.sim.road.Road.default()"
    except Exception as exc:  # the road module may not be there yet
        return CircleRoad(), f"circle of 6946 m (envs.sim.road unavailable: {exc.__class__.__name__})"


def run_case(road, traffic, count, ticks: int, warmup: int = 250) -> tuple[int, float, float, int]:
    """Mean and 99th-percentile µs per tick, car count and lane changes over the timed ticks."""
    cfg = resolve_traffic_config(traffic, count, road.length, road.lanes)
    tr = Traffic(road, cfg, np.random.default_rng(0), 124.8, EGO_LANE)
    em, idm = cfg["ego_model"], cfg["idm"]
    ego_s, ego_v, ego_d = 124.8, 15.0, (EGO_LANE + 0.5) * road.lane_width
    kappa = np.asarray(road.kappa_grid)
    times = np.empty(ticks)
    changes_before = 0
    for k in range(warmup + ticks):
        if k == warmup:
            changes_before = tr.lane_change_count
        lead, _ = leaders_followers(tr.s, tr.lane, tr.lane_from, ego_s, EGO_LANE, road.length)
        j = int(lead[0, 0])
        if j >= 0:
            gap = float(tr.lane_distance(EGO_LANE, ego_s, tr.s[j])) - 0.5 * (tr.length[j] + EGO_LENGTH)
            dv = ego_v - tr.v[j]
        else:
            gap, dv = math.inf, 0.0
        acc = idm_accel(ego_v, em["desired_speed_mph"] * MPH, em["time_headway"], em["min_gap"],
                        em["max_accel"], em["comfort_decel"], gap, dv, idm["delta"], idm["max_decel"])
        ego_v = max(0.0, ego_v + acc * DT)
        kap = kappa[int(ego_s / road.grid_step) % kappa.size]
        ego_s = (ego_s + ego_v * DT / (1.0 + kap * ego_d)) % road.length
        t0 = time.perf_counter_ns()
        tr.step(DT, ego_s, ego_d, ego_v, EGO_LENGTH, EGO_WIDTH)
        if k >= warmup:
            times[k - warmup] = (time.perf_counter_ns() - t0) * 1e-3
    return tr.count, float(times.mean()), float(np.percentile(times, 99)), tr.lane_change_count - changes_before


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=5000, help="timed ticks per case (default 5000)")
    args = parser.parse_args()
    road, name = load_road()
    print(f"road: {name}, {road.length:.0f} m, {road.lanes} lanes; {args.ticks} timed ticks per case")
    print(f"{'case':>10} {'cars':>6} {'µs/tick':>9} {'p99 µs':>8} {'ms/50 ticks':>12} {'changes':>8}")
    cases = [(p, None) for p in ("light", "medium", "heavy")] + [("medium", n) for n in (20, 100, 300, 1000)]
    for traffic, count in cases:
        cars, mean, p99, changes = run_case(road, traffic, count, args.ticks)
        label = traffic if count is None else f"{count} cars"
        print(f"{label:>10} {cars:>6} {mean:>9.1f} {p99:>8.1f} {mean * 50e-3:>12.2f} {changes:>8}")


if __name__ == "__main__":
    main()
