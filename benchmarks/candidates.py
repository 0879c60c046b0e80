"""Benchmark: candidate trajectories checked per second by ``envs.planning.jmt.check_candidates``.

    python benchmarks/candidates.py [--repeat 7] [--seconds 0.2] [--counts 60 600] [--ticks 50 100 150]

On the default loop, for K = 60 and 600 candidates and horizons of 50, 100 and 150 ticks:

* ``mixed``: candidates like the executor's (lane keeping and lane changes with perturbed
  goals, 0.6–5 s, some violent, some leaving the road) with a consistent history; a share of
  them fail, most of those in their first ticks (the early exit);
* ``aggressive``: goals perturbed hard, so that most candidates fail, nearly all at once;
* ``all feasible``: gentle lane keeping and 3–5 s lane changes that pass every tick, the worst
  case, where every tick of every candidate is mapped and measured.

Prints candidates/s, µs per candidate, ns per checked tick and the feasible share, on one core,
after the JIT has compiled (the first call is not timed). Numbers are the median of
``--repeat`` runs, each as many calls as fit in ``--seconds``. ``--counts`` and ``--ticks`` choose
K and the horizons (a quick check: ``--repeat 1 --seconds 0.01 --counts 60 --ticks 50``).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from envs.planning import jmt  # noqa: E402
from envs.sim.road import Road  # noqa: E402

DT = 0.02
LIMITS = jmt.Limits(v_max=50 * 0.44704, a_max=10.0, j_max=50.0, d_min=0.8, d_max=11.2)


def mixed(road: Road, k: int, rng: np.random.Generator):
    """One planning situation (a start state) and k perturbed goals around it."""
    s0, v0, a0 = rng.uniform(0, road.length), rng.uniform(12.0, 21.0), rng.uniform(-1.0, 1.0)
    lane = rng.integers(0, 3)
    d0 = float(road.lane_center(lane))
    T_s = rng.uniform(0.6, 5.0, k)
    T_d = rng.uniform(0.6, 5.0, k)
    v1 = np.clip(v0 + rng.normal(0.0, 4.0, k), 0.0, 25.0)
    start = np.tile([s0, v0, a0], (k, 1))
    half = k // 2
    cs = np.vstack([
        jmt.quartic(start[:half], v1[:half], np.zeros(half), T_s[:half]),
        jmt.quintic(start[half:], np.column_stack([s0 + 0.5 * (v0 + v1[half:]) * T_s[half:]
                                                   + rng.normal(0, 3.0, k - half),
                                                   v1[half:], np.zeros(k - half)]), T_s[half:]),
    ])
    target = road.lane_center(np.clip(lane + rng.integers(-1, 2, k), 0, 2)) + rng.normal(0, 0.3, k)
    cd = jmt.quintic(np.tile([d0, 0.0, 0.0], (k, 1)),
                     np.column_stack([target, np.zeros(k), np.zeros(k)]), T_d)
    return cs, cd, T_s, T_d, history(road, s0, v0, a0, d0)


def aggressive(road: Road, k: int, rng: np.random.Generator):
    """Goals perturbed hard (0.4–2.5 s, large speed and lane changes): most fail, early."""
    s0, v0, a0 = rng.uniform(0, road.length), rng.uniform(12.0, 21.0), rng.uniform(-1.0, 1.0)
    lane = rng.integers(0, 3)
    d0 = float(road.lane_center(lane))
    T_s = rng.uniform(0.4, 2.5, k)
    T_d = rng.uniform(0.4, 2.5, k)
    v1 = np.clip(v0 + rng.normal(0.0, 8.0, k), 0.0, 28.0)
    cs = jmt.quartic(np.tile([s0, v0, a0], (k, 1)), v1, np.zeros(k), T_s)
    target = road.lane_center(rng.integers(0, 3, k)) + rng.normal(0, 0.5, k)
    cd = jmt.quintic(np.tile([d0, 0.0, 0.0], (k, 1)),
                     np.column_stack([target, np.zeros(k), np.zeros(k)]), T_d)
    return cs, cd, T_s, T_d, history(road, s0, v0, a0, d0)


def all_feasible(road: Road, k: int, rng: np.random.Generator):
    """Gentle candidates from a straight, at moderate speed: every tick passes."""
    s0, v0, d0 = 30.0, 15.0, 6.0
    T_s = rng.uniform(3.0, 5.0, k)
    T_d = rng.uniform(3.0, 5.0, k)
    cs = jmt.quartic(np.tile([s0, v0, 0.0], (k, 1)), rng.uniform(13.0, 17.0, k), np.zeros(k), T_s)
    target = road.lane_center(rng.integers(0, 3, k))
    cd = jmt.quintic(np.tile([d0, 0.0, 0.0], (k, 1)),
                     np.column_stack([target, np.zeros(k), np.zeros(k)]), T_d)
    return cs, cd, T_s, T_d, history(road, s0, v0, 0.0, d0)


def history(road: Road, s0: float, v0: float, a0: float, d0: float) -> np.ndarray:
    t = np.array([-2 * DT, -DT, 0.0])
    x, y = road.to_xy(s0 + v0 * t + 0.5 * a0 * t * t, np.full(3, d0))
    return np.column_stack([x, y])


def time_batches(road: Road, batches, n_ticks: int, repeat: int, seconds: float):
    """Median seconds per candidate over the batches; the feasible share and ticks checked."""
    pieces = jmt.road_pieces(road)
    args = [(jmt.CandidateSet(cs, cd, T_s, T_d), n_ticks, DT, h, pieces, LIMITS)
            for cs, cd, T_s, T_d, h in batches]
    candidates = sum(a[0].cs.shape[0] for a in args)
    feasible, ticks = 0, 0
    for a in args:
        f, first, *_ = jmt.check_candidates(*a)
        feasible += int(f.sum())
        ticks += int(np.where(f, n_ticks, first).sum())
    runs = []
    for _ in range(repeat):
        calls = 0
        start = time.perf_counter()
        while True:
            for a in args:
                jmt.check_candidates(*a)
            calls += 1
            elapsed = time.perf_counter() - start
            if elapsed >= seconds:
                break
        runs.append(elapsed / (calls * candidates))
    return float(np.median(runs)), feasible / candidates, ticks / candidates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=7, help="timed runs per case; the median is printed")
    parser.add_argument("--seconds", type=float, default=0.2, help="wall time of one timed run")
    parser.add_argument("--counts", nargs="+", type=int, default=[60, 600], metavar="K",
                        help="candidates per call (default 60 600)")
    parser.add_argument("--ticks", nargs="+", type=int, default=[50, 100, 150], metavar="N",
                        help="horizons in ticks of 0.02 s (default 50 100 150)")
    args = parser.parse_args()

    t0 = time.perf_counter()
    road = Road.default()
    print(f"default road built in {time.perf_counter() - t0:.2f} s ({road.length:.0f} m)")
    rng = np.random.default_rng(0)
    warm = mixed(road, 8, rng)
    t0 = time.perf_counter()
    jmt.check_candidates(jmt.CandidateSet(*warm[:4]), 50, DT, warm[4], jmt.road_pieces(road), LIMITS)
    print(f"first call (JIT compile or cache load): {1e3 * (time.perf_counter() - t0):.0f} ms\n")

    print(f"{'mix':<13} {'K':>4} {'ticks':>5} {'feasible':>8} {'ticks/cand':>10} "
          f"{'cand/s':>11} {'µs/cand':>8} {'ns/tick':>8}")
    for name, make in (("mixed", mixed), ("aggressive", aggressive), ("all feasible", all_feasible)):
        for k in args.counts:
            batches = [make(road, k, rng) for _ in range(max(6000 // k, 10))]  # many situations
            for n_ticks in args.ticks:
                per_cand, share, ticks = time_batches(road, batches, n_ticks, args.repeat, args.seconds)
                print(f"{name:<13} {k:>4} {n_ticks:>5} {share:>8.0%} {ticks:>10.1f} "
                      f"{1.0 / per_cand:>11,.0f} {1e6 * per_cand:>8.3f} {1e9 * per_cand / ticks:>8.1f}")


if __name__ == "__main__":
    main()
