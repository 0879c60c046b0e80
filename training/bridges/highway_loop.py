"""HighwayLoop-v0, this project's own env, behind :class:`training.bridges.base.EnvAdapter`.

Its episodes are judged from the executed trace (``training.evaluation.rollout``), so its report
has every safety, driving and comfort metric, a lap time, and plots of one lap's speed,
acceleration and jerk against the limits.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import gymnasium as gym
import numpy as np

import envs  # noqa: F401 - registers HighwayLoop-v0
from envs.config import env_config
from envs.units import MPH
from training.bridges.base import EnvAdapter
from training.evaluation import report
from training.evaluation.benchmark_score import episode_score, score_spec
from training.evaluation.rollout import run_episode
from training.overrides import assign, parse_assignments

ENV_ID = "HighwayLoop-v0"

# metric key -> (table label, format); the order of the tables and the JSON
METRICS: dict[str, tuple[str, str]] = {
    "incidents": ("incidents", ".2f"),
    "collisions": ("collision ticks", ".2f"),
    "limit_violations": ("limit violations", ".2f"),
    "off_road": ("off-road ticks", ".2f"),
    "straddle_incidents": ("straddles > limit", ".2f"),
    "overrides": ("overrides", ".1f"),
    "min_ttc": ("min TTC [s]", ".2f"),
    "min_tiv": ("min TIV [s]", ".2f"),
    "follower_hard_brakes": ("follower hard brakes", ".1f"),
    "laps_completed": ("laps", ".2f"),
    "mean_speed_mph": ("mean speed [mph]", ".2f"),
    "lap_time": ("lap time [s]", ".1f"),
    "lane_changes_per_km": ("lane changes / km", ".2f"),
    "overtakes": ("overtakes", ".1f"),
    "rms_jerk": ("RMS jerk [m/s³]", ".2f"),
    "max_accel": ("max accel [m/s²]", ".2f"),
    "max_jerk": ("max jerk [m/s³]", ".1f"),
    "max_smoothed_accel": ("max smoothed accel", ".2f"),
    "max_smoothed_jerk": ("max smoothed jerk", ".2f"),
}
SAFETY_TABLE = ("incidents", "collisions", "limit_violations", "off_road", "straddle_incidents", "overrides",
                "min_ttc", "min_tiv", "follower_hard_brakes")
DRIVING_TABLE = ("laps_completed", "mean_speed_mph", "lap_time", "lane_changes_per_km", "overtakes", "rms_jerk",
                 "max_accel", "max_jerk")
IQM_METRICS = ("mean_speed_mph", "lap_time", "incidents")


def lap_trace(chunks: list[dict], dt: float, loop_length: float) -> dict[str, np.ndarray]:
    """Speed against distance, and per-tick acceleration and jerk against time, over one lap,
    all finite differences of the executed map points (as the judge measures them)."""
    x = np.concatenate([c["x"] for c in chunks]) if chunks else np.zeros(0)
    y = np.concatenate([c["y"] for c in chunks]) if chunks else np.zeros(0)
    t = np.concatenate([c["t"] for c in chunks]) if chunks else np.zeros(0)
    p = np.column_stack([x, y])
    step = np.hypot(*np.diff(p, axis=0).T) if len(p) > 1 else np.zeros(0)
    distance = np.concatenate([[0.0], np.cumsum(step)])
    lap = distance <= loop_length + 1e-9
    p, t, distance = p[lap], t[lap], distance[lap]
    speed = np.hypot(*(np.diff(p, axis=0) / dt).T) if len(p) > 1 else np.zeros(0)
    accel = np.hypot(*(np.diff(p, 2, axis=0) / dt**2).T) if len(p) > 2 else np.zeros(0)
    jerk = np.hypot(*(np.diff(p, 3, axis=0) / dt**3).T) if len(p) > 3 else np.zeros(0)
    return {"distance": distance[1:], "speed_mph": speed / MPH, "t_accel": t[1:-1], "accel": accel,
            "t_jerk": t[2:-1] if len(t) > 3 else np.zeros(0), "jerk": jerk}


def episode_row(result, straddle_limit: float) -> dict:
    """The measured numbers of one episode: every field of ``EpisodeResult`` but the agent's name,
    plus lane changes per km and whether a straddle went over ``straddle_limit`` seconds."""
    row = result.as_dict()
    row.pop("agent")
    km = result.distance / 1000.0
    row["lane_changes_per_km"] = result.lane_changes / km if km > 0 else None
    row["straddle_incidents"] = int(result.longest_straddle > straddle_limit + 1e-9)
    return row


class _ReturnTally(gym.Wrapper):
    """Sums the env's reward over an episode (the episode loop itself does not keep it)."""

    total = 0.0

    def reset(self, **kw):
        self.total = 0.0
        return self.env.reset(**kw)

    def step(self, action):
        out = self.env.step(action)
        self.total += float(out[1])
        return out


class HighwayLoopAdapter(EnvAdapter):
    """HighwayLoop-v0: the config of ``configs/env.yaml``, episodes judged from their trace."""

    env_id = ENV_ID
    family = ENV_ID
    algorithms = ("ppo", "maskable_ppo", "dqn", "a2c")
    incidents_name = "incidents"
    reward_format = ".1f"
    metrics = METRICS
    tables = (("Safety", SAFETY_TABLE), ("Driving and comfort", DRIVING_TABLE))
    iqm_metrics = IQM_METRICS
    note = "min TTC / TIV: the episode's least value, averaged."

    def training_defaults(self, algo: str) -> str:
        return f"{algo}.yaml"

    def run_name(self, algo: str) -> str:
        return algo

    def check_config(self, overrides: Mapping[str, Any]) -> dict:
        """The resolved env config for ``overrides``; builds and resets one env, so the traffic
        preset and the map file are checked as well."""
        resolved = env_config(dict(overrides))
        env = gym.make(ENV_ID, config=resolved)
        try:
            env.reset(seed=0)
        finally:
            env.close()
        resolved["record_trace"] = False
        return resolved

    def benchmark_config(self, bench: Mapping[str, Any], *, traffic: str | None = None, laps: int | None = None,
                         safety_filter: bool = True, env_sets: Iterable[str] = ()) -> dict:
        """The benchmark's env section, the options, then ``--env-config``; the time limit is
        ``time_limit_per_lap`` times the laps unless set explicitly."""
        env = dict(bench["env"] or {})
        if traffic is not None:
            env["traffic"] = traffic
        elif "traffic" not in env and bench["traffic"] is not None:
            env["traffic"] = bench["traffic"]
        if laps is not None:
            env["laps"] = laps
        env["safety_filter"] = bool(safety_filter)
        explicit = "time_limit" in env
        for path, value in parse_assignments(env_sets, "--env-config"):
            assign(env, path, value)
            explicit |= path == ["time_limit"]
        if not explicit:  # the laps checked (or their default) before they scale the limit
            env["time_limit"] = bench["time_limit_per_lap"] * env_config(env)["laps"]
        return self.check_config(env)

    def make_env(self, config: Mapping[str, Any]) -> gym.Env:
        return gym.make(ENV_ID, config=config)

    def run_episode(self, agent, seed: int, config: Mapping[str, Any], *, native_actions: bool,
                    want_trace: bool) -> tuple[dict, dict | None]:
        """One episode judged from its trace; the first lap's points as the trace when wanted.
        (A policy's actions here are behaviours, like a driver's: ``native_actions`` changes nothing.)"""
        chunks: list[dict] = []
        meta: dict = {}

        def keep_points(env, info):
            tr = info["trace"]
            chunks.append({k: np.asarray(tr[k], float) for k in ("t", "x", "y")})
            meta["dt"], meta["loop"] = env.unwrapped.dt, env.unwrapped.road.length

        result = run_episode(agent, seed, dict(config), on_step=keep_points if want_trace else None)
        row = episode_row(result, float(config["limits"]["straddle_time"]))
        trace = lap_trace(chunks, meta["dt"], meta["loop"]) if chunks else None
        return row, trace

    def evaluate_policy(self, agent, config: Mapping[str, Any], seeds: Sequence[int]) -> dict:
        env = _ReturnTally(gym.make(ENV_ID, config={**config, "record_trace": True}))
        results, rewards, scores = [], [], []
        spec = score_spec()
        try:
            for seed in seeds:
                results.append(run_episode(agent, int(seed), dict(config), env=env))
                rewards.append(env.total)
                resolved = env.unwrapped.config  # the benchmark's score of the episode, as the report has it
                row = episode_row(results[-1], float(resolved["limits"]["straddle_time"]))
                scores.append(episode_score(row, float(resolved["road"]["speed_limit_mph"]), spec))
        finally:
            env.close()
        laps = [r.lap_time for r in results if r.lap_time is not None]
        return {
            "score": float(np.mean(scores)),
            "mean_speed_mph": float(np.mean([r.mean_speed_mph for r in results])),
            "incidents": float(np.mean([r.incidents for r in results])),
            "collisions": float(np.mean([r.collisions for r in results])),
            "reward": float(np.mean(rewards)),
            "lap_time": float(np.mean(laps)) if laps else None,
            "laps_completed": float(np.mean([r.laps_completed for r in results])),
            "lane_changes": float(np.mean([r.lane_changes for r in results])),
            "overrides": float(np.mean([r.overrides for r in results])),
            "episodes": len(results),
        }

    def header(self, config: Mapping[str, Any]) -> dict:
        return {"traffic": config["traffic"], "laps": config["laps"], "safety_filter": config["safety_filter"]}

    def title(self, config: Mapping[str, Any]) -> str:
        return (f"# highway-loop benchmark: {config['traffic']} traffic, {config['laps']} lap(s), "
                f"safety filter {'on' if config['safety_filter'] else 'off'}")

    def write_plots(self, summary: Mapping[str, Mapping], traces: Mapping[str, Mapping], config: Mapping[str, Any],
                    out: str | os.PathLike, confidence: float) -> None:
        """Mean speed and lap time with intervals, one lap's speed, acceleration and jerk against
        the limits, and those arrays in ``traces.npz``."""
        out = Path(out)
        speed_limit = float(config["road"]["speed_limit_mph"])
        accel_limit, jerk_limit = float(config["limits"]["max_accel"]), float(config["limits"]["max_jerk"])
        report.plot_bars(summary, "mean_speed_mph", "mean speed [mph]", out / "speed.png",
                         limit=speed_limit, confidence=confidence)
        report.plot_bars(summary, "lap_time", "lap time [s]", out / "lap_time.png", confidence=confidence)
        report.plot_speed_over_distance(traces, out / "speed_over_distance.png", speed_limit)
        report.plot_accel_jerk(traces, out / "accel_jerk.png", accel_limit, jerk_limit)
        np.savez_compressed(out / "traces.npz", **{f"{g}/{k}": v for g, tr in traces.items() for k, v in tr.items()})
