"""Laps of the env on a Udacity-format map, judged in the simulator's own lane frame.

What the Udacity simulator would flag "Outside of Lane!" (its d, from straight segments between
the waypoints, below 0.8 m or above 11.2 m, or over 3 s inside a lane line's band), for drivers
driving ``--laps`` laps on ``--map`` from seeds given on the command line, and where each lane's
centre of the road reads in that frame over the whole loop:

    python benchmarks/udacity_lanes.py --map highway_map.csv --laps 10 --seeds 101 \\
        --drivers fsm maskable_ppo=models/maskable_ppo_imitation_tasks_seed1.zip
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import envs  # noqa: E402,F401  (registers HighwayLoop-v0)
from envs.config import env_config  # noqa: E402
from envs.sim.road import load_road  # noqa: E402
from envs.units import MPH  # noqa: E402
from training.bridges.udacity_server import make_driver  # noqa: E402
from training.evaluation.judge import StreamJudge, limits_from_config  # noqa: E402


def lane_centres(map_file: str) -> list[tuple[float, float]]:
    """(least, largest) of the simulator's d along each lane centre of the map's road."""
    road = load_road(map_file)
    s = np.arange(0.0, road.length, 0.1)
    out = []
    for lane in range(road.lanes):
        x, y, heading, _ = road.frame(s, np.full(s.size, float(road.lane_center(lane))))
        d = road.sim_frame.frenet(x, y, heading)[1]
        out.append((float(d.min()), float(d.max())))
    return out


def drive(map_file: str, driver: str, seed: int, laps: int, traffic: str) -> dict:
    """One episode of ``laps`` laps, judged as the simulator would."""
    config = env_config({"map": map_file, "laps": laps, "time_limit": 700.0 * laps, "traffic": traffic,
                         "record_trace": True})
    env = gym.make("HighwayLoop-v0", config=config)
    agent = make_driver(driver)
    agent.reset(seed)
    judge = StreamJudge(env.unwrapped.road.length, **limits_from_config(config))
    obs, info = env.reset(seed=seed)
    done, started = False, time.perf_counter()
    while not done:
        obs, _, terminated, truncated, info = env.step(agent.act(obs, info))
        judge.feed(info)
        done = terminated or truncated
    v = judge.verdict()
    world = env.unwrapped.world
    env.close()
    return {"driver": driver, "seed": seed, "laps": world.distance / env.unwrapped.road.length,
            "mph": world.distance / world.time / MPH, "sim_outside": v.sim_outside, "sim_straddles": v.sim_straddles,
            "sim_longest_band_s": round(v.sim_longest_band, 2), "sim_d": tuple(round(x, 3) for x in v.sim_d_range),
            "incidents": v.incidents, "collisions": v.collisions, "seconds": round(time.perf_counter() - started, 1)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--map", required=True, help="a Udacity-format map file")
    parser.add_argument("--laps", type=int, default=10)
    parser.add_argument("--seeds", type=int, nargs="+", default=[101])
    parser.add_argument("--drivers", nargs="+", default=["fsm"])
    parser.add_argument("--traffic", default="medium")
    args = parser.parse_args(argv)
    for lane, (low, high) in enumerate(lane_centres(args.map)):
        print(f"lane {lane} centre {2 + 4 * lane}: simulator's d from {low:.3f} to {high:.3f} m", flush=True)
    for driver in args.drivers:
        for seed in args.seeds:
            print(drive(args.map, driver, seed, args.laps, args.traffic), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
