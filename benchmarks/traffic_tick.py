"""Benchmark: wall time of one 0.02 s traffic tick (envs.sim.traffic.Traffic.step) on one core.

Runs the density presets and fixed car counts on the default loop around an ego driven by the
traffic's own ego model (IDM) in lane 1. JIT compilation is excluded: each case warms up first,
and only the ``step`` calls are timed. ``µs/tick`` is the median over the calls (other jobs on
the machine move it little); the mean and the 99th percentile follow.

    python benchmarks/traffic_tick.py [--ticks 5000] [--warmup 250] [--presets light medium heavy]
                                      [--cars 20 100 300 1000]   (see tick_cases.py)

``--ticks 20 --warmup 5 --presets light --cars`` runs in seconds (a smoke test).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from envs.sim.primitives import idm_accel  # noqa: E402
from envs.sim.road import Road  # noqa: E402
from envs.sim.traffic import Traffic  # noqa: E402
from envs.sim.traffic_config import resolve_traffic_config  # noqa: E402
from envs.units import MPH  # noqa: E402
from tick_cases import parse_cases  # noqa: E402

DT = 0.02
EGO_LENGTH, EGO_WIDTH, EGO_LANE = 4.8, 1.9, 1


def ego_leader(tr: Traffic, ego_s: float, lane: int) -> int:
    """Index of the nearest car ahead of the ego that occupies its lane (-1 if none)."""
    in_lane = (tr.lane == lane) | (tr.lane_from == lane)
    if not in_lane.any():
        return -1
    ahead = np.where(in_lane, np.mod(tr.s - ego_s, tr.loop_length), np.inf)
    return int(np.argmin(ahead))


def run_case(road: Road, traffic: str, count: int | None, ticks: int,
             warmup: int = 250) -> tuple[int, float, float, float, int]:
    """Car count, median, mean and 99th-percentile µs per tick, and lane changes over the timed ticks."""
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
        j = ego_leader(tr, ego_s, EGO_LANE)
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
    return (tr.count, float(np.median(times)), float(times.mean()), float(np.percentile(times, 99)),
            tr.lane_change_count - changes_before)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args, cases = parse_cases(parser, ticks=5000, warmup=250)
    road = Road.default()
    print(f"road: the default loop, {road.length:.0f} m, {road.lanes} lanes; {args.ticks} timed ticks per case")
    print(f"{'case':>10} {'cars':>6} {'µs/tick':>9} {'mean µs':>8} {'p99 µs':>8} {'ms/50 ticks':>12} {'changes':>8}")
    for traffic, count in cases:
        cars, median, mean, p99, changes = run_case(road, traffic, count, args.ticks, args.warmup)
        label = traffic if count is None else f"{count} cars"
        print(f"{label:>10} {cars:>6} {median:>9.1f} {mean:>8.1f} {p99:>8.1f} {median * 50e-3:>12.2f} {changes:>8}")


if __name__ == "__main__":
    main()
