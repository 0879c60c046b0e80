"""``highway-loop drive``: laps with one driver, the measured statistics of the executed trace
printed as a table, and ``--video`` (a top-down ``.gif`` or ``.mp4`` of the drive)."""

from __future__ import annotations

import argparse
import sys
import time

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import agents
from envs.config import ConfigError
from envs.render import TopDownRenderer
from envs.units import MPH
from training.evaluation import rollout
from training.outputs import check_video


class Video:
    """The frames of a drive, streamed into a ``.gif`` or ``.mp4`` (opened at the first frame)."""

    def __init__(self, path: str) -> None:
        self.path, self.writer, self.frames = path, None, 0

    def add(self, frame: np.ndarray) -> None:
        try:
            if self.writer is None:
                import imageio.v2 as imageio
                mp4 = self.path.lower().endswith(".mp4")
                options = dict(fps=5, macro_block_size=8) if mp4 else dict(mode="I", duration=200, loop=0)
                self.writer = imageio.get_writer(self.path, **options)
            self.writer.append_data(frame)
        except (ValueError, RuntimeError, OSError) as err:
            raise ConfigError(f"--video: cannot write {self.path!r} ({err})") from None
        self.frames += 1

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def _drive_agent(args: argparse.Namespace):
    """The driver ``--agent`` names; ``ppo`` and ``maskable_ppo`` load ``--model``."""
    if args.agent in agents.MODEL_AGENTS:
        if args.model is None:
            raise ConfigError(f"--agent {args.agent} needs --model PATH.zip (a model saved by highway-loop train, "
                              "e.g. models/maskable_ppo_medium.zip)")
        return agents.make(args.agent, path=args.model)
    if args.model is not None:
        raise ConfigError(f"--model: only --agent {' or '.join(agents.MODEL_AGENTS)} takes a model, "
                          f"not --agent {args.agent}")
    return agents.make(args.agent)


def drive(args: argparse.Namespace) -> int:
    """``highway-loop drive``: one driver's laps, the judge's table, and ``--video``."""
    video = None if args.video is None else Video(str(check_video(args.video)))
    config = {"traffic": args.traffic, "vehicles_count": args.vehicles, "laps": args.laps,
              "map": args.map, "safety_filter": not args.no_safety_filter,
              "time_limit": 600.0 * args.laps, "record_trace": True}
    env = gym.make("HighwayLoop-v0", config=config)   # the config and the map are checked here
    renderer = None
    bar = None
    try:
        agent = _drive_agent(args)
        if hasattr(agent, "check_env"):   # a trained model: its spaces must be this env's
            agent.check_env(env.observation_space, env.action_space, "HighwayLoop-v0")
        bar = tqdm(total=args.laps, unit="lap", desc=f"{args.agent} drive", disable=not sys.stderr.isatty(),
                   bar_format="{l_bar}{bar}| {n:.2f}/{total} laps [{elapsed}<{remaining}]")

        def on_step(env, info):
            nonlocal renderer
            road = env.unwrapped.road
            bar.update(info["progress"] / road.length - bar.n)
            if video is not None:
                if renderer is None:
                    renderer = TopDownRenderer(road, env.unwrapped.config)
                for frame in _frames(renderer, info, env.unwrapped.world):
                    video.add(frame)

        wall = time.perf_counter()
        result = rollout.run_episode(agent, args.seed, config, on_step=on_step, env=env)  # looked up when run
        wall = time.perf_counter() - wall
    finally:
        if bar is not None:
            bar.close()
        if video is not None:
            video.close()
        env.close()
    _print_drive(args, result, wall, video)
    return 0


def _frames(renderer, info: dict, world):
    """Top-down frames of one step's trace, 5 per simulated second (every 10th tick)."""
    tr = info["trace"]
    for k in range(0, len(tr["t"]), 10):
        ego = {key: tr[key][k] for key in ("x", "y", "yaw", "s")}
        ego.update(length=world.ego_length, width=world.ego_width)
        others = {key: tr["others"][key][k] for key in ("x", "y", "yaw")}
        others.update(length=world.traffic.length, width=world.traffic.width)
        text = f"t {tr['t'][k]:6.1f} s  {tr['speed'][k] / MPH:5.1f} mph  {info['behaviour_executed'].name}"
        yield renderer.draw_snapshot(ego, others, None, text)


def _print_drive(args: argparse.Namespace, result, wall: float, video: Video | None) -> None:
    """The table ``drive`` prints: what the judge measured on the executed trace."""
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
    if video is not None:
        rows.append(("video", f"{args.video} ({video.frames} frames)"))
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"
