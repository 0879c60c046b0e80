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
    import agents

    parser = argparse.ArgumentParser(prog="highway-loop", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    drive = sub.add_parser("drive", help="drive laps with one driver and print the measured statistics")
    drive.add_argument("--agent", default="idm", choices=agents.available(), help="the driver")
    drive.add_argument("--seed", type=_count, default=0, help="episode seed (traffic placement and drivers)")
    drive.add_argument("--traffic", default="medium", help="traffic preset: light, medium or heavy")
    drive.add_argument("--vehicles", type=_count, default=None, help="number of other cars (overrides the preset)")
    drive.add_argument("--laps", type=_positive_int, default=1, help="laps to drive")
    drive.add_argument("--map", default="default", help="'default' or a Udacity-format map file")
    drive.add_argument("--no-safety-filter", action="store_true", help="run the behaviours unvetted")
    drive.add_argument("--video", default=None, metavar="FILE.gif|FILE.mp4",
                       help="write a top-down video of the drive (5 frames per simulated second)")
    drive.set_defaults(func=_drive)
    return parser


def _drive(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    import agents
    from training.rollout import run_episode

    if args.video is not None and not args.video.lower().endswith((".gif", ".mp4")):
        raise ValueError(f"--video: the file must end in .gif or .mp4, got {args.video!r}")
    config = {"traffic": args.traffic, "vehicles_count": args.vehicles, "laps": args.laps,
              "map": args.map, "safety_filter": not args.no_safety_filter,
              "time_limit": 600.0 * args.laps}
    agent = agents.make(args.agent)
    frames: list[np.ndarray] = []
    renderer = None
    bar = tqdm(total=args.laps, unit="lap", desc=f"{args.agent} drive", disable=not sys.stderr.isatty(),
               bar_format="{l_bar}{bar}| {n:.2f}/{total} laps [{elapsed}<{remaining}]")

    def on_step(env, info):
        nonlocal renderer
        road = env.unwrapped.road
        bar.update(info["progress"] / road.length - bar.n)
        if args.video is not None:
            from envs.render import TopDownRenderer
            if renderer is None:
                renderer = TopDownRenderer(road, env.unwrapped.config)
            tr, w = info["trace"], env.unwrapped.world
            for k in range(0, len(tr["t"]), 10):
                ego = {key: tr[key][k] for key in ("x", "y", "yaw", "s")}
                ego.update(length=w.ego_length, width=w.ego_width)
                others = {key: tr["others"][key][k] for key in ("x", "y", "yaw")}
                others.update(length=w.traffic.length, width=w.traffic.width)
                text = f"t {tr['t'][k]:6.1f} s  {tr['speed'][k] / MPH:5.1f} mph  {info['behaviour_executed'].name}"
                frames.append(renderer.draw_snapshot(ego, others, None, text))

    wall = time.perf_counter()
    result = run_episode(agent, args.seed, config, on_step=on_step)
    wall = time.perf_counter() - wall
    bar.close()
    rows = [
        ("agent", f"{args.agent} (safety filter {'off' if args.no_safety_filter else 'on'})"),
        ("traffic", f"{args.traffic}, seed {args.seed}"),
        ("laps completed", f"{result.laps_completed} of {args.laps}"),
        ("distance", f"{result.distance:.1f} m"),
        ("time", f"{result.time:.2f} s"),
        ("lap time", "-" if result.lap_time is None else f"{result.lap_time:.2f} s"),
        ("mean speed", f"{result.mean_speed_mph:.2f} mph"),
        ("max speed", f"{result.max_speed_mph:.2f} mph"),
        ("lane changes", str(result.lane_changes)),
        ("overtakes (net)", str(result.overtakes)),
        ("follower braking > 4 m/s^2", f"{result.follower_hard_brakes} ticks"),
        ("safety-filter overrides", str(result.overrides)),
        ("collisions", str(result.collisions)),
        ("limit violations", str(result.limit_violations)),
        ("off road", str(result.off_road)),
        ("longest straddle", f"{result.longest_straddle:.2f} s"),
        ("incidents (all kinds)", str(result.incidents)),
        ("max accel / jerk (per tick)", f"{result.max_accel:.2f} m/s^2 / {result.max_jerk:.2f} m/s^3"),
        ("max smoothed accel / jerk", f"{result.max_smoothed_accel:.2f} m/s^2 / {result.max_smoothed_jerk:.2f} m/s^3"),
        ("min TTC / TIV", f"{_fmt(result.min_ttc)} s / {_fmt(result.min_tiv)} s"),
        ("wall time", f"{wall:.1f} s ({result.steps / wall:.0f} steps/s with the trace recorded)"),
    ]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    if args.video is not None and frames:
        import imageio.v2 as imageio
        try:
            imageio.mimsave(args.video, frames, fps=5) if args.video.endswith(".mp4") else \
                imageio.mimsave(args.video, frames, duration=200, loop=0)
        except (ValueError, RuntimeError, ImportError) as err:
            raise ValueError(f"--video: cannot write {args.video!r} ({err}); .gif always works") from None
        print(f"{'video':<{width}}  {args.video} ({len(frames)} frames)")
    return 0


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as err:  # bad config values, map files: a message, not a traceback
        parser.exit(2, f"highway-loop {args.command}: error: {err}\n")


if __name__ == "__main__":
    sys.exit(main())
