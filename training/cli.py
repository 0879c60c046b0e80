"""The ``highway-loop`` command line: drive a lap (and, as they land, train and evaluate).

``highway-loop drive --agent idm --seed 0 --traffic medium`` drives laps of the loop and prints
what was measured on the executed trace: distance, time, mean speed, incidents, worst
acceleration and jerk.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Sequence

import numpy as np

MPH = 0.44704


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="highway-loop", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    drive = sub.add_parser("drive", help="drive laps with one driver and print the measured statistics")
    drive.add_argument("--agent", default="idm", choices=["idm"],
                       help="the driver (idm: the built-in cruise-control lane keeper)")
    drive.add_argument("--seed", type=_count, default=0, help="episode seed (traffic placement and drivers)")
    drive.add_argument("--traffic", default="medium", help="traffic preset: light, medium or heavy")
    drive.add_argument("--vehicles", type=_count, default=None, help="number of other cars (overrides the preset)")
    drive.add_argument("--laps", type=_positive_int, default=1, help="laps to drive")
    drive.add_argument("--map", default="default", help="'default' or a Udacity-format map file")
    drive.set_defaults(func=_drive)
    return parser


def _drive(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from envs.config import env_config
    from envs.cruise import CruiseDriver, road_speed_limit
    from envs.road import Road
    from envs.world import World
    from training.judge import judge

    cfg = env_config({"traffic": args.traffic, "vehicles_count": args.vehicles, "laps": args.laps,
                      "map": args.map})
    road = Road.from_config(cfg)
    world = World(road, cfg, np.random.default_rng(args.seed))
    driver = CruiseDriver(world)
    goal = args.laps * road.length
    xs, ys, ds_ = [world.x], [world.y], [world.d]
    incidents = {"collision": 0, "off_road": 0, "straddle": 0}
    max_ticks = int(cfg["time_limit"] / cfg["dt"]) * args.laps
    wall = time.perf_counter()
    with tqdm(total=round(goal), unit="m", desc=f"{args.agent} lap", leave=False,
              disable=not sys.stderr.isatty()) as bar:
        while world.progress < goal and world.ticks < max_ticks:
            driver.plan_tick()
            events = world.tick()
            incidents["collision"] += events.collision
            incidents["off_road"] += events.off_road
            incidents["straddle"] += events.straddle_exceeded
            xs.append(world.x)
            ys.append(world.y)
            ds_.append(world.d)
            if world.ticks % 50 == 0:
                bar.update(round(world.progress) - bar.n)
    wall = time.perf_counter() - wall
    verdict = judge({"x": np.array(xs), "y": np.array(ys), "d": np.array(ds_), "yaw": None},
                    (world.ego_length, world.ego_width), dt=world.dt, speed_limit=road_speed_limit(cfg),
                    d_min=world.d_min, d_max=world.d_max, lane_width=road.lane_width, lanes=road.lanes)
    laps_done = int(world.progress // road.length)
    rows = [
        ("map", f"{road.name} ({road.length:.1f} m, {road.lanes} lanes)"),
        ("traffic", f"{args.traffic}: {world.traffic.count} cars, seed {args.seed}"),
        ("laps completed", f"{laps_done} of {args.laps}"),
        ("distance", f"{world.distance:.1f} m"),
        ("time", f"{world.time:.2f} s"),
        ("mean speed", f"{world.distance / max(world.time, 1e-9) / MPH:.2f} mph"),
        ("max speed", f"{verdict.max_speed / MPH:.2f} mph"),
        ("lane changes (ego)", "0"),
        ("lane changes (traffic)", str(world.traffic.lane_change_count)),
        ("collisions", str(incidents["collision"])),
        ("off road", str(incidents["off_road"])),
        ("straddle > 3 s", str(incidents["straddle"])),
        ("max accel (per tick)", f"{verdict.max_accel:.2f} m/s^2 ({verdict.accel_violations} ticks over 10)"),
        ("max jerk (per tick)", f"{verdict.max_jerk:.2f} m/s^3 ({verdict.jerk_violations} ticks over 50)"),
        ("max smoothed accel / jerk", f"{verdict.max_smoothed_accel:.2f} m/s^2 / {verdict.max_smoothed_jerk:.2f} m/s^3"),
        ("incidents (all kinds)", str(verdict.incidents - verdict.collisions + incidents["collision"])),
        ("wall time", f"{wall:.2f} s ({world.ticks / wall:,.0f} ticks/s)"),
    ]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as err:  # bad config values, map files: a message, not a traceback
        parser.exit(2, f"highway-loop {args.command}: error: {err}\n")


if __name__ == "__main__":
    sys.exit(main())
