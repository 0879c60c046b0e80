"""Soak benchmark: many laps per driver, in heavy traffic or over the scenario suite with its
tasks, each judged from its executed trace, every incident reported with its driver, scenario and seed.

    python benchmarks/soak.py --drivers fsm mobil idm random maskable_ppo=models/maskable_ppo_medium.zip \\
        --laps 400 --traffic heavy --seeds 20000 --jobs 2 --out soak-heavy
    python benchmarks/soak.py --suite --laps 30 --jobs 2 --out soak-suite       # every scenario, tasks too

With ``--suite [NAME]`` (or ``--scenario NAME``, repeatable) every driver drives ``--laps`` laps
in *each* scenario of ``configs/scenarios.yaml`` (its map, traffic, timing and task), on the
same seeds; without, one ``--traffic`` preset. The safety filter is on (``--no-safety-filter``
runs unvetted).

Every driver drives ``--laps`` laps, as episodes of ``--laps-per-episode`` laps (default 1), on
the same seeds: ``--seeds START`` gives START, START + 1, ... (default 20000, far from the seeds
training (0 and up), its evaluations (10000 and up) and ``highway-loop evaluate`` (0 and up)
use); several values are the explicit list (``--seeds 5205 75 47``). Each episode is driven by
``training.evaluation.rollout.run_episode``, the loop and judge of ``drive`` and ``evaluate``,
and its incidents are sorted by kind:

==================  ==========================================================================
collision           the ego's rectangle overlapped another car's on some tick
at-fault collision  of those, an entry into a car that was the ego's fault (the judge's
                    attribution, ``judge.classify_collision``)
per-tick limit      speed, acceleration or jerk over its limit on some tick (finite differences
                    of the executed points)
smoothed limit      the simulator's smoothed acceleration or jerk at or over its limit
off-road            the ego's centre outside (limits.road_d_min, limits.road_d_max)
straddle            a lane line straddled for longer than limits.straddle_time
closure             a closure incursion: the ego overlapped a closed lane's block
not completed       the episode ended before its laps (and, with a route, before its exit):
                    truncated at the time limit, or terminated early (the reason is listed)
crash               an exception out of the env or the driver: caught, listed with its one-line
                    message and where it was raised; an episode past ``--episode-timeout`` or
                    whose worker process died, likewise; the soak goes on
==================  ==========================================================================

A task not done (an exit missed: ``task_success`` 0) is counted in its own column, ``tasks
failed``, not as an incident: it is the driver's score, not its safety.

The table counts the laps (episodes) with each kind of incident; under it every incident is
listed with its seed, to be replayed with ``highway-loop drive --agent NAME --seed SEED``. The
per-tick / smoothed split is the judge's own (``judge.judge`` on the episode's ego points); the
other counts are those of ``run_episode``'s result. ``--out DIR`` (checked before the first lap)
also receives ``laps.csv``, one row per episode, and ``soak.md``, the printed report; each
episode's row is appended to ``laps.jsonl`` as it finishes, so a killed soak loses none. The
same command with the same ``--out`` again *resumes*: the episodes already there are not driven
again, and a larger ``--laps`` appends seeds (the drivers, scenarios, laps per episode and
``--env-config`` must be the folder's, kept in its ``soak.json``). The episodes run over
``--jobs`` worker processes (``training.evaluation.local_backend``: one killed costs only its
episode, which runs again). Ctrl-C stops early and reports the episodes that finished. Exit
status: 0 whatever was found (the benchmark reports incidents, it does not fail on them), 2 for
a refused argument, 130 when interrupted.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np

import agents
import envs  # noqa: F401  (registers HighwayLoop-v0)
from envs.config import ConfigError, integer
from training.bridges.highway_loop import episode_row
from training.evaluation.evaluate import (MODEL_KINDS, check_factories, load_benchmark, make_agent, parse_agents,
                                          resolve_env, suite_env_configs)
from training.evaluation.judge import judge, limits_from_config
from training.evaluation.local_backend import LocalBackend
from training.evaluation.tasks import EPISODE_TIMEOUT, check_timeout
from training.evaluation.report import markdown_table, write_csv
from training.evaluation.rollout import run_episode
from training.outputs import check_folder

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_POLICY = ROOT / "models" / "maskable_ppo_imitation_tasks_seed1.zip"
"""The policy the README's Quickstart drives (the recipe's median training seed)."""
DEFAULT_DRIVERS = ("fsm", "mobil", "idm", "random", f"maskable_ppo={SHIPPED_POLICY}")
"""The five drivers of the issue, the shipped policy found from any working folder."""
RESUME_KEYS = ("drivers", "scenarios", "traffic", "laps_per_episode", "env_config", "safety_filter")
"""What a soak folder's ``soak.json`` must share with a run that resumes it."""
DEFAULT_LAPS = 400
DEFAULT_SEED = 20000
KINDS = ("collision", "at-fault collision", "per-tick limit", "smoothed limit", "off-road", "straddle", "closure",
         "not completed", "crash")
"""The kinds of incident, in the order of the table's columns."""
EGO_KEYS = ("t", "x", "y", "yaw", "s", "d", "speed")
MESSAGE_CHARS = 240
"""A crash's message is cut to this many characters (it must stay one readable line)."""


# --- the drivers ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Driver:
    """One row of the soak: its label, and how a worker builds it (a picklable callable)."""

    label: str
    build: Callable[[], Any]
    kind: str = ""
    model: str | None = None
    reusable: bool = False   # a loaded policy keeps no state between episodes: built once per process


def drivers_from(texts: Sequence[str], env_cfg: dict) -> list[Driver]:
    """``--drivers`` entries (those of ``evaluate --agents``) as drivers; each model is loaded once
    here and checked against the env's spaces, so a bad file fails before the first lap."""
    specs = parse_agents(texts, agents.available())
    for spec in specs:
        if sum(s.group == spec.group for s in specs) > 1:
            raise ConfigError(f"--drivers: {spec.group!r} names several drivers; label each one: "
                              f"{spec.kind}:NAME=PATH.zip")
    check_factories(specs)
    models = [s for s in specs if s.kind in MODEL_KINDS]
    if models:
        env = gym.make("HighwayLoop-v0", config=env_cfg)
        try:
            for spec in models:
                make_agent(spec).check_env(env.observation_space, env.action_space)
        finally:
            env.close()
    return [Driver(spec.group, functools.partial(make_agent, spec), spec.kind, spec.path, spec.kind in MODEL_KINDS)
            for spec in specs]


_BUILT: dict[str, Any] = {}


def _driver_for(driver: Driver) -> Any:
    """A fresh rule-based driver per episode; a loaded policy once per process."""
    if not driver.reusable:
        return driver.build()
    if driver.label not in _BUILT:
        _BUILT[driver.label] = driver.build()
    return _BUILT[driver.label]


# --- one episode (in a worker) ----------------------------------------------------------------------

@dataclass(frozen=True)
class Task:
    """One episode of the soak: which driver (its index in the table), which episode and seed,
    and in a suite which scenario."""

    index: int
    episode: int
    seed: int
    driver: Driver
    env_cfg: dict
    scenario: str | None = None

    @property
    def key(self) -> tuple:
        """What names the episode in a soak folder: driver, scenario, seed."""
        return (self.driver.label, self.scenario, self.seed)


class _EgoRecorder:
    """``run_episode``'s step hook: keeps the ego's executed points (for the judge's split of the
    limit violations) and the last step's info, which outlives an exception."""

    def __init__(self) -> None:
        self.chunks: list[dict[str, np.ndarray]] = []
        self.last: dict | None = None
        self.config: dict | None = None

    def __call__(self, env: gym.Env, info: dict) -> None:
        self.chunks.append({k: np.asarray(info["trace"][k], float) for k in EGO_KEYS})
        self.last, self.config = info, env.unwrapped.config

    def limit_violations(self) -> dict[str, int]:
        """The judge's verdict on the ego's points, by limit, with the per-tick and smoothed sums."""
        ego = {k: np.concatenate([c[k] for c in self.chunks]) for k in EGO_KEYS}
        verdict = judge(ego, self.last["vehicle_size"], **limits_from_config(self.config))
        counts = {f"{k}_violations": int(getattr(verdict, f"{k}_violations"))
                  for k in ("speed", "accel", "jerk", "smoothed_accel", "smoothed_jerk")}
        counts["per_tick_violations"] = sum(counts[f"{k}_violations"] for k in ("speed", "accel", "jerk"))
        counts["smoothed_violations"] = sum(counts[f"{k}_violations"] for k in ("smoothed_accel", "smoothed_jerk"))
        return counts


def crash_message(err: BaseException) -> str:
    """``Type: first line of the message (file:line where it was raised)``, one line."""
    lines = str(err).strip().splitlines()
    text = f"{type(err).__name__}: {lines[0]}" if lines else type(err).__name__
    if len(text) > MESSAGE_CHARS:
        text = text[:MESSAGE_CHARS - 1] + "…"
    frames = traceback.extract_tb(err.__traceback__)
    ours = [f for f in frames if Path(f.filename).resolve().is_relative_to(ROOT)]
    if ours:   # the innermost line of the project: where to look, even when numpy or gymnasium raised
        text += f" ({Path(ours[-1].filename).resolve().relative_to(ROOT)}:{ours[-1].lineno})"
    elif frames:
        text += f" ({Path(frames[-1].filename).name}:{frames[-1].lineno})"
    return text


def _end(result, info: dict, laps: int) -> str:
    """How the episode ended, in words."""
    if result.laps_completed >= laps:
        return "laps done"
    if result.task_success == 1 and result.time_to_goal is not None:
        return f"exit taken at {result.time_to_goal:.0f} s"
    if result.truncated:
        return f"time limit at {result.time:.0f} s"
    causes = [name for key, name in (("collision", "collision"), ("off_road", "off road")) if info[key]]
    reason = info.get("termination_reason")   # set by the env when it ends an episode for another cause
    if reason:
        causes.append(str(reason))
    return f"terminated at {result.time:.1f} s" + (f": {', '.join(causes)}" if causes else "")


def _describe(task: Task) -> dict:
    """Who and what the episode is: the row's first columns."""
    return {"driver": task.driver.label, "kind": task.driver.kind, "model": task.driver.model,
            "scenario": task.scenario, "episode": task.episode, "seed": task.seed,
            "laps_wanted": int(task.env_cfg["laps"])}


def drive_episode(task: Task) -> tuple[int, int, dict]:
    """Drive one episode and judge it; an exception is caught and becomes the row's ``crash``.
    Returns the driver's index, the episode and the CSV row."""
    started = time.perf_counter()
    laps = int(task.env_cfg["laps"])
    row: dict[str, Any] = _describe(task)
    recorder = _EgoRecorder()
    try:
        result = run_episode(_driver_for(task.driver), task.seed, task.env_cfg, on_step=recorder)
        row.update(episode_row(result, float(task.env_cfg["limits"]["straddle_time"])))
        row.update(recorder.limit_violations())
        row.update(end=_end(result, recorder.last, laps), crash=None)
    except Exception as err:  # the soak reports what broke and drives on
        at = None if recorder.last is None else float(recorder.last["time"])
        row.update(end="crash", crash=crash_message(err), crash_time=at)
    row["wall_time"] = time.perf_counter() - started
    return task.index, task.episode, row


def _ticks(n: int) -> str:
    return f"{n} tick{'s' if n != 1 else ''}"


def incidents_of(row: dict) -> dict[str, str]:
    """The incidents of one episode's row: kind -> what was measured."""
    if row["crash"] is not None:
        at = "" if row.get("crash_time") is None else f" after t = {row['crash_time']:.2f} s"
        return {"crash": row["crash"] + at}
    found: dict[str, str] = {}
    if row["collisions"]:
        found["collision"] = _ticks(row["collisions"])
    if row.get("at_fault_collisions"):
        found["at-fault collision"] = f"{row['at_fault_collisions']} entr{'ies' if row['at_fault_collisions'] > 1 else 'y'}"
    for kind, parts, worst in (
            ("per-tick limit", ("speed", "accel", "jerk"),
             f"max {row['max_speed_mph']:.2f} mph, {row['max_accel']:.2f} m/s², {row['max_jerk']:.1f} m/s³"),
            ("smoothed limit", ("smoothed_accel", "smoothed_jerk"),
             f"max {row['max_smoothed_accel']:.2f} m/s², {row['max_smoothed_jerk']:.2f} m/s³")):
        counts = [f"{p.replace('_', ' ')} {row[p + '_violations']}" for p in parts if row[p + "_violations"]]
        if counts:
            found[kind] = f"{', '.join(counts)} (ticks; {worst})"
    if row["off_road"]:
        found["off-road"] = _ticks(row["off_road"])
    if row["straddle_incidents"]:
        found["straddle"] = f"{row['longest_straddle']:.2f} s"
    if row.get("closure_incidents"):
        found["closure"] = _ticks(row["closure_incidents"])
    if row["laps_completed"] < row["laps_wanted"] and not _task_ended(row):
        found["not completed"] = f"{row['laps_completed']} of {row['laps_wanted']} laps, {row['end']}"
    return found


def _task_ended(row: dict) -> bool:
    """Whether a task episode ended as its task does: the exit taken, or the task failed (an exit
    missed, the time up: counted as ``tasks failed``, not as an incident) without a collision or
    leaving the road (which are incidents of their own)."""
    task = row.get("task_success")
    return task == 1 or (task == 0 and not row["collisions"] and not row["off_road"])


# --- the soak ---------------------------------------------------------------------------------------

def lost_row(failure: dict) -> dict:
    """The row of an episode the backend gave up on (past its time limit, or its worker lost twice)."""
    who = {k: failure[k] for k in ("driver", "kind", "model", "scenario", "episode", "seed", "laps_wanted")}
    return {**who, "end": "crash", "crash": failure["error"], "crash_time": None, "wall_time": math.nan}


def soak(tasks: Sequence[Task], jobs: int = 1, progress: bool = False, *, timeout: float | None = EPISODE_TIMEOUT,
         on_row: Callable[[dict], None] | None = None) -> tuple[list[dict], float, bool]:
    """Every task's row (sorted by driver, scenario and episode), the wall time, and whether
    Ctrl-C stopped it. ``on_row`` sees each row as it finishes (the folder's ``laps.jsonl``)."""
    from tqdm import tqdm

    done: list[tuple[int, int, dict]] = []
    incidents = 0
    interrupted = False
    started = time.perf_counter()
    laps = int(tasks[0].env_cfg["laps"]) if tasks else 1
    bar = tqdm(total=len(tasks) * laps, unit="lap", desc="soak", disable=not progress, dynamic_ncols=True)
    backend = LocalBackend(min(jobs, max(len(tasks), 1)), retries=1, timeout=timeout, run=drive_episode,
                           describe=_describe, quiet=True)
    stream = backend.episodes(tasks)
    try:
        for result in stream:
            done.append(result)
            incidents += bool(incidents_of(result[2]))
            if on_row is not None:
                on_row(result[2])
            bar.update(laps)
            bar.set_postfix(incidents=incidents)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        stream.close()
        bar.close()
    index = {t.key: t for t in tasks}
    for failure in backend.failed:
        row = lost_row(failure)
        task = index[(row["driver"], row["scenario"], row["seed"])]
        done.append((task.index, task.episode, row))
        if on_row is not None:
            on_row(row)
    place = {name: k for k, name in enumerate(dict.fromkeys(t.scenario for t in tasks))}
    done.sort(key=lambda r: (r[0], place.get(r[2].get("scenario"), 0), r[1]))
    return [r[2] for r in done], time.perf_counter() - started, interrupted


# --- the report -------------------------------------------------------------------------------------

def _seeds_text(seeds: Sequence[int]) -> str:
    if len(seeds) > 2 and list(seeds) == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"seeds {seeds[0]}–{seeds[-1]}"
    return f"seed{'s' if len(seeds) > 1 else ''} {', '.join(map(str, seeds))}"


def _table_row(label: str, rows: Sequence[dict], laps: int) -> list[str]:
    """One driver's line of the table: laps, laps driven, laps with each kind of incident, wall time."""
    found = [incidents_of(r) for r in rows]
    driven = sum(r.get("laps_completed") or 0 for r in rows)   # a crashed episode drove none to the end
    spent = sum(r["wall_time"] for r in rows if math.isfinite(r.get("wall_time", math.nan)))
    failed_tasks = sum(r.get("task_success") == 0 for r in rows)
    return [label, str(len(rows) * laps), str(driven), *[str(sum(k in f for f in found)) for k in KINDS],
            str(sum(bool(f) for f in found)), str(failed_tasks), f"{spent:.1f}",
            f"{len(rows) * laps / spent:.3f}" if spent else "-"]


def incident_lines(rows: Sequence[dict]) -> list[str]:
    """One line per episode with incidents: driver, seed, and each kind with what was measured."""
    return [f"- {r['driver']}{', ' + r['scenario'] if r.get('scenario') else ''}, seed {r['seed']}: "
            + "; ".join(f"{k}: {v}" for k, v in found.items()) for r in rows if (found := incidents_of(r))]


def report(rows: Sequence[dict], drivers: Sequence[Driver], seeds: Sequence[int], env_cfg: dict, *, wall: float,
           jobs: int, interrupted: bool = False, scenarios: Sequence[str] = (), resumed: int = 0) -> str:
    """The Markdown report: the table of incidents by kind per driver (laps with each kind; in a
    suite also per scenario), every incident with its seed, the laps driven and the wall time
    (of this run's episodes: ``resumed`` of the rows were in the folder already)."""
    laps = int(env_cfg["laps"])
    straddle = f"straddle > {float(env_cfg['limits']['straddle_time']):g} s"
    headers = ["driver", "laps", "laps driven", *[straddle if k == "straddle" else k for k in KINDS],
               "laps with incidents", "tasks failed", "wall [s]", "laps/s"]
    table = [_table_row(d.label, [r for r in rows if r["driver"] == d.label], laps) for d in drivers]
    table.append(_table_row("all", rows, laps))
    listed = incident_lines(rows)
    traffic = env_cfg["traffic"] if isinstance(env_cfg["traffic"], str) else "custom"
    total = len(rows) * laps
    where = (f"{len(scenarios)} scenarios ({', '.join(scenarios)})" if scenarios else f"{traffic} traffic")
    planned = len(seeds) * len(drivers) * max(len(scenarios), 1)
    lines = [f"# Soak: {where}, {len(drivers)} driver{'s' if len(drivers) > 1 else ''} × "
             f"{planned * laps // len(drivers)} laps ({laps} per episode, safety filter "
             f"{'on' if env_cfg['safety_filter'] else 'off'}), {_seeds_text(seeds)}", ""]
    if interrupted or len(rows) < planned:
        lines += [f"**Interrupted**: {len(rows)} of {planned} episodes finished.", ""]
    lines += [markdown_table(headers, table),
              "(laps with each kind of incident; tasks failed: episodes whose task was not done; wall: the "
              "driver's episodes summed over the processes, laps/s: per process)", ""]
    if scenarios:
        per = [_table_row(f"{d.label} in {sc}", [r for r in rows if r["driver"] == d.label and r["scenario"] == sc],
                          laps) for sc in scenarios for d in drivers]
        lines += ["Per scenario:", "", markdown_table(headers, per), ""]
    lines += [f"Incidents ({len(listed)} laps):", *listed] if listed else [f"No incident in {total} laps."]
    driven = sum(r.get("laps_completed") or 0 for r in rows)
    replay = (f"python -m training.cli evaluate --scenario SCENARIO --agents DRIVER --episodes 1 --seed SEED "
              f"--laps {laps} --jobs 1 --out runs/replay" if scenarios else
              f"python -m training.cli drive --agent NAME --seed SEED --traffic {traffic} --laps {laps} "
              "(and --model PATH for a policy)")
    now = (len(rows) - resumed) * laps
    before = f", {resumed * laps} of them from an earlier run; this run drove {now}" if resumed else ""
    lines += ["", f"{total} laps ({driven} driven to the end){before} in {wall:.1f} s wall over {jobs} "
                  f"process{'es' if jobs > 1 else ''}: {now / wall if wall else 0:.3f} laps/s, "
                  f"{wall * jobs / now if now else float('nan'):.1f} s per lap per process.",
              f"Replay one: {replay}."]
    return "\n".join(lines) + "\n"


# --- the command line -------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="soak.py", description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--drivers", nargs="+", default=list(DEFAULT_DRIVERS), metavar="DRIVER",
                        help="drivers as evaluate --agents takes them: fsm, mobil, idm, random, "
                             "ppo=PATH.zip, maskable_ppo=PATH.zip, KIND:LABEL[=PATH.zip] (default: all five, "
                             "with the shipped policy)")
    parser.add_argument("--laps", type=int, default=None,
                        help=f"laps per driver (default {DEFAULT_LAPS}; with a list of seeds, its length × "
                             "--laps-per-episode)")
    parser.add_argument("--laps-per-episode", type=int, default=1, help="laps of one episode (default 1)")
    parser.add_argument("--traffic", default=None,
                        help="traffic preset: light, medium or heavy (default heavy; not with --suite)")
    parser.add_argument("--suite", nargs="?", const="all", default=None, metavar="NAME",
                        help="drive every scenario of configs/scenarios.yaml (--suite alone, tasks included) or a "
                             "named suite (presets, decisions, tasks) instead of one traffic preset")
    parser.add_argument("--scenario", dest="scenarios", action="append", default=[], metavar="NAME",
                        help="drive this scenario of the suite (repeatable)")
    parser.add_argument("--no-safety-filter", action="store_true", help="run the behaviours unvetted")
    parser.add_argument("--episode-timeout", type=float, default=None, metavar="SECONDS",
                        help=f"wall time an episode may take (default {EPISODE_TIMEOUT:g} per lap); one past it "
                             "is a crash")
    parser.add_argument("--seeds", type=int, nargs="+", default=[DEFAULT_SEED], metavar="SEED",
                        help=f"one value: the first seed, the next ones following (default {DEFAULT_SEED}); "
                             "several: the seeds themselves")
    parser.add_argument("--env-config", action="append", default=[], metavar="KEY=VALUE",
                        help="override a key of configs/env.yaml (repeatable), e.g. time_limit=30 or map=FILE")
    parser.add_argument("--jobs", type=int, default=None, help="parallel processes (default: every core)")
    parser.add_argument("--out", default=None, metavar="DIR",
                        help="write laps.csv, laps.jsonl and soak.md into this folder; the same folder again resumes")
    return parser


@dataclass
class Plan:
    """A checked soak: drivers, seeds, env config, tasks, processes, folder, identity, time limit."""

    drivers: list[Driver]
    seeds: list[int]
    env_cfg: dict
    tasks: list[Task]
    jobs: int
    out: Path | None
    scenarios: list[str] = field(default_factory=list)
    identity: dict = field(default_factory=dict)
    timeout: float = EPISODE_TIMEOUT


def _seeds_of(args: argparse.Namespace, per_episode: int) -> list[int]:
    seeds = [integer(ge=0).parse(s, "--seeds") for s in args.seeds]
    if len(seeds) == 1:
        laps = integer(ge=1).parse(DEFAULT_LAPS if args.laps is None else args.laps, "--laps")
        if laps % per_episode:
            raise ConfigError(f"--laps: {laps} laps are not whole episodes of --laps-per-episode {per_episode}")
        seeds = list(range(seeds[0], seeds[0] + laps // per_episode))
    elif args.laps is not None and args.laps != len(seeds) * per_episode:
        raise ConfigError(f"--laps {args.laps}: {len(seeds)} seeds of {per_episode} lap(s) each are "
                          f"{len(seeds) * per_episode} laps (leave --laps out, or give one start seed)")
    if len(set(seeds)) < len(seeds):
        raise ConfigError("--seeds: a seed is given twice")
    return seeds


def _env_configs(args: argparse.Namespace, per_episode: int) -> dict[str | None, dict]:
    """The env config of each scenario (``--suite`` / ``--scenario``), or of the one preset (key None)."""
    filtered = not args.no_safety_filter
    if args.suite is None and not args.scenarios:
        cfgs = {None: resolve_env(load_benchmark(), traffic=args.traffic or "heavy", laps=per_episode,
                                  safety_filter=filtered, env_sets=args.env_config)}
    else:
        from envs.scenarios import load_suite
        if args.suite is not None and args.scenarios:
            raise ConfigError("--suite and --scenario: give one (a suite, or the scenarios to drive)")
        if args.traffic is not None:
            raise ConfigError("--traffic: every scenario sets its own traffic; drop --traffic or --suite")
        scenarios = load_suite().select(args.suite, args.scenarios)
        cfgs = dict(suite_env_configs(load_benchmark(), scenarios, laps=per_episode, safety_filter=filtered,
                                      env_sets=args.env_config))
    for cfg in cfgs.values():
        cfg["record_trace"] = True
    return cfgs


def plan(args: argparse.Namespace) -> Plan:
    """The soak the arguments ask for, every one checked before the first lap (ConfigError naming it)."""
    per_episode = integer(ge=1).parse(args.laps_per_episode, "--laps-per-episode")
    jobs = integer(ge=1, null=True).parse(args.jobs, "--jobs")
    seeds = _seeds_of(args, per_episode)
    timeout = (EPISODE_TIMEOUT * per_episode if args.episode_timeout is None
               else check_timeout(args.episode_timeout))
    out = None if args.out is None else check_folder(args.out, "--out")
    cfgs = _env_configs(args, per_episode)
    first = next(iter(cfgs.values()))
    drivers = drivers_from(args.drivers, first)
    tasks = [Task(i, e, seed, d, cfg, name) for e, seed in enumerate(seeds) for name, cfg in cfgs.items()
             for i, d in enumerate(drivers)]
    scenarios = [name for name in cfgs if name is not None]
    identity = {"drivers": list(args.drivers), "scenarios": scenarios, "traffic": None if scenarios else first["traffic"],
                "laps_per_episode": per_episode, "env_config": list(args.env_config),
                "safety_filter": not args.no_safety_filter}
    return Plan(drivers, seeds, first, tasks, min(jobs or os.cpu_count() or 1, len(tasks)), out, scenarios,
                identity, timeout)


def resume(soaked: Plan) -> list[dict]:
    """The rows already in the soak folder (``laps.jsonl``) of this plan's episodes, after checking
    that the folder holds the same soak (``soak.json``); records the plan there for a new folder."""
    if soaked.out is None:
        return []
    record = soaked.out / "soak.json"
    if record.is_file():
        old = json.loads(record.read_text(encoding="utf-8"))
        differ = [k for k in RESUME_KEYS if old.get(k) != soaked.identity.get(k)]
        if differ:
            raise ConfigError(f"--out {soaked.out}: the folder holds a soak with other {', '.join(differ)} "
                              f"({', '.join(f'{k}={old.get(k)!r}' for k in differ)}); name another folder")
    elif (soaked.out / "laps.csv").exists():
        raise ConfigError(f"--out {soaked.out}: the folder holds laps.csv but no soak.json (a soak this one "
                          "cannot resume); name another folder")
    soaked.out.mkdir(parents=True, exist_ok=True)
    record.write_text(json.dumps(soaked.identity, indent=2) + "\n", encoding="utf-8")
    wanted = {t.key for t in soaked.tasks}
    rows = []
    log = soaked.out / "laps.jsonl"
    if log.is_file():
        for line in log.read_text(encoding="utf-8").splitlines():
            try:
                row = json.loads(line)
            except ValueError:
                continue   # a line cut short by a kill
            if (row["driver"], row.get("scenario"), row["seed"]) in wanted:
                rows.append(row)
    return list({(r["driver"], r.get("scenario"), r["seed"]): r for r in rows}.values())


class _Log:
    """Appends each finished row to ``laps.jsonl`` at once (a killed soak loses none)."""

    def __init__(self, out: Path | None) -> None:
        self.file = None if out is None else open(out / "laps.jsonl", "a", encoding="utf-8")

    def __call__(self, row: dict) -> None:
        if self.file is not None:
            self.file.write(json.dumps(row, default=float) + "\n")
            self.file.flush()

    def close(self) -> None:
        if self.file is not None:
            self.file.close()


def write_outputs(out: Path, rows: Sequence[dict], text: str) -> None:
    out.mkdir(parents=True, exist_ok=True)
    if rows:
        write_csv(rows, out / "laps.csv")
    (out / "soak.md").write_text(text, encoding="utf-8")


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        soaked = plan(args)
        before = resume(soaked)
    except ConfigError as err:
        parser.exit(2, f"soak.py: error: {err}\n")
    except KeyboardInterrupt:
        parser.exit(130, "soak.py: interrupted before the first lap\n")
    done = {(r["driver"], r.get("scenario"), r["seed"]) for r in before}
    todo = [t for t in soaked.tasks if t.key not in done]
    if before:
        print(f"soak.py: {len(before)} episodes already in {soaked.out}/; driving the other {len(todo)}",
              file=sys.stderr)
    log = _Log(soaked.out)
    try:
        rows, wall, interrupted = soak(todo, soaked.jobs, progress=sys.stderr.isatty(), timeout=soaked.timeout,
                                       on_row=log)
    finally:
        log.close()
    place = {name: k for k, name in enumerate(soaked.scenarios)}
    order = {t.key: (t.index, place.get(t.scenario, 0), t.episode) for t in soaked.tasks}
    rows = sorted([*before, *rows], key=lambda r: order[(r["driver"], r.get("scenario"), r["seed"])])
    text = report(rows, soaked.drivers, soaked.seeds, soaked.env_cfg, wall=wall, jobs=soaked.jobs,
                  interrupted=interrupted, scenarios=soaked.scenarios, resumed=len(before))
    print(text, end="")
    if soaked.out is not None:
        write_outputs(soaked.out, rows, text)
        print(f"written to {soaked.out}/")
    return 130 if interrupted else 0


if __name__ == "__main__":
    sys.exit(main())
