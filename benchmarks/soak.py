"""Soak benchmark: many full laps per driver in heavy traffic, each judged from its executed trace,
every incident reported with its driver and seed.

    python benchmarks/soak.py --drivers fsm mobil idm random maskable_ppo=models/maskable_ppo_medium.zip \\
        --laps 400 --traffic heavy --seeds 20000 --jobs 2 --out soak-heavy

Every driver drives ``--laps`` laps, as episodes of ``--laps-per-episode`` laps (default 1), on
the same seeds: ``--seeds START`` gives START, START + 1, ... (default 20000, far from the seeds
training (0 and up), its evaluations (10000 and up) and ``highway-loop evaluate`` (0 and up)
use); several values are the explicit list (``--seeds 5205 75 47``). Each episode is driven by
``training.evaluation.rollout.run_episode``, the loop and judge of ``drive`` and ``evaluate``,
and its incidents are sorted by kind:

==================  ==========================================================================
collision           the ego's rectangle overlapped another car's on some tick
per-tick limit      speed, acceleration or jerk over its limit on some tick (finite differences
                    of the executed points)
smoothed limit      the simulator's smoothed acceleration or jerk at or over its limit
off-road            the ego's centre outside (limits.road_d_min, limits.road_d_max)
straddle            a lane line straddled for longer than limits.straddle_time
not completed       the episode ended before its laps: truncated at the time limit, or
                    terminated early (the reason is listed)
crash               an exception out of the env or the driver: caught, listed with its one-line
                    message and where it was raised; the soak goes on
==================  ==========================================================================

The table counts the laps (episodes) with each kind of incident; under it every incident is
listed with its seed, to be replayed with ``highway-loop drive --agent NAME --seed SEED``. The
per-tick / smoothed split is the judge's own (``judge.judge`` on the episode's ego points); the
other counts are those of ``run_episode``'s result. ``--out DIR`` (checked before the first lap)
also receives ``laps.csv``, one row per episode, and ``soak.md``, the printed report. Ctrl-C
stops early and reports the episodes that finished. Exit status: 0 whatever was found (the
benchmark reports incidents, it does not fail on them), 2 for a refused argument, 130 when
interrupted.
"""

from __future__ import annotations

import argparse
import functools
import multiprocessing as mp
import os
import signal
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import gymnasium as gym
import numpy as np

import agents
import envs  # noqa: F401  (registers HighwayLoop-v0)
from envs.config import ConfigError, integer
from training.bridges.highway_loop import episode_row
from training.evaluation.evaluate import MODEL_KINDS, load_benchmark, make_agent, parse_agents, resolve_env
from training.evaluation.judge import judge, limits_from_config
from training.evaluation.report import markdown_table, write_csv
from training.evaluation.rollout import run_episode
from training.outputs import check_folder
from training.train import limit_threads

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DRIVERS = ("fsm", "mobil", "idm", "random", f"maskable_ppo={ROOT / 'models' / 'maskable_ppo_medium.zip'}")
"""The five drivers of the issue, the shipped policy found from any working folder."""
DEFAULT_LAPS = 400
DEFAULT_SEED = 20000
KINDS = ("collision", "per-tick limit", "smoothed limit", "off-road", "straddle", "not completed", "crash")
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
    """One episode of the soak: which driver (its index in the table), which episode and seed."""

    index: int
    episode: int
    seed: int
    driver: Driver
    env_cfg: dict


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
    if result.truncated:
        return f"time limit at {result.time:.0f} s"
    causes = [name for key, name in (("collision", "collision"), ("off_road", "off road")) if info[key]]
    reason = info.get("termination_reason")   # set by the env when it ends an episode for another cause
    if reason:
        causes.append(str(reason))
    return f"terminated at {result.time:.1f} s" + (f": {', '.join(causes)}" if causes else "")


def drive_episode(task: Task) -> tuple[int, int, dict]:
    """Drive one episode and judge it; an exception is caught and becomes the row's ``crash``.
    Returns the driver's index, the episode and the CSV row."""
    started = time.perf_counter()
    laps = int(task.env_cfg["laps"])
    row: dict[str, Any] = {"driver": task.driver.label, "kind": task.driver.kind, "model": task.driver.model,
                           "episode": task.episode, "seed": task.seed, "laps_wanted": laps}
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
    if row["laps_completed"] < row["laps_wanted"]:
        found["not completed"] = f"{row['laps_completed']} of {row['laps_wanted']} laps, {row['end']}"
    return found


# --- the soak ---------------------------------------------------------------------------------------

def _init_worker() -> None:
    """Ctrl-C is the parent's to handle (it stops the pool); one thread for torch and numba."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    limit_threads()


def _results(tasks: Sequence[Task], jobs: int) -> Iterator[tuple[int, int, dict]]:
    """Each task's result as it finishes: in this process, or over ``jobs`` spawned workers."""
    if jobs == 1:
        limit_threads()
        yield from map(drive_episode, tasks)
        return
    with mp.get_context("spawn").Pool(jobs, initializer=_init_worker) as pool:  # leaving it terminates the workers
        yield from pool.imap_unordered(drive_episode, tasks, chunksize=1)


def soak(tasks: Sequence[Task], jobs: int = 1, progress: bool = False) -> tuple[list[dict], float, bool]:
    """Every task's row (sorted by driver and episode), the wall time, and whether Ctrl-C stopped it."""
    from tqdm import tqdm

    done: list[tuple[int, int, dict]] = []
    incidents = 0
    interrupted = False
    started = time.perf_counter()
    laps = int(tasks[0].env_cfg["laps"]) if tasks else 1
    bar = tqdm(total=len(tasks) * laps, unit="lap", desc="soak", disable=not progress, dynamic_ncols=True)
    try:
        for result in _results(tasks, min(jobs, max(len(tasks), 1))):
            done.append(result)
            incidents += bool(incidents_of(result[2]))
            bar.update(laps)
            bar.set_postfix(incidents=incidents)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    done.sort(key=lambda r: (r[0], r[1]))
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
    spent = sum(r["wall_time"] for r in rows)
    return [label, str(len(rows) * laps), str(driven), *[str(sum(k in f for f in found)) for k in KINDS],
            str(sum(bool(f) for f in found)), f"{spent:.1f}", f"{len(rows) * laps / spent:.3f}" if spent else "-"]


def incident_lines(rows: Sequence[dict]) -> list[str]:
    """One line per episode with incidents: driver, seed, and each kind with what was measured."""
    return [f"- {r['driver']}, seed {r['seed']}: " + "; ".join(f"{k}: {v}" for k, v in found.items())
            for r in rows if (found := incidents_of(r))]


def report(rows: Sequence[dict], drivers: Sequence[Driver], seeds: Sequence[int], env_cfg: dict, *, wall: float,
           jobs: int, interrupted: bool = False) -> str:
    """The Markdown report: the table of incidents by kind per driver (laps with each kind), every
    incident with its seed, the laps driven and the wall time."""
    laps = int(env_cfg["laps"])
    straddle = f"straddle > {float(env_cfg['limits']['straddle_time']):g} s"
    headers = ["driver", "laps", "laps driven", *[straddle if k == "straddle" else k for k in KINDS],
               "laps with incidents", "wall [s]", "laps/s"]
    table = [_table_row(d.label, [r for r in rows if r["driver"] == d.label], laps) for d in drivers]
    table.append(_table_row("all", rows, laps))
    listed = incident_lines(rows)
    traffic = env_cfg["traffic"] if isinstance(env_cfg["traffic"], str) else "custom"
    total = len(rows) * laps
    lines = [f"# Soak: {traffic} traffic, {len(drivers)} driver{'s' if len(drivers) > 1 else ''} × "
             f"{len(seeds) * laps} laps ({laps} per episode, time limit {float(env_cfg['time_limit']):g} s), "
             f"{_seeds_text(seeds)}", ""]
    if interrupted:
        lines += [f"**Interrupted**: {len(rows)} of {len(seeds) * len(drivers)} episodes finished.", ""]
    lines += [markdown_table(headers, table),
              "(laps with each kind of incident; wall: the driver's episodes summed over the processes, "
              "laps/s: per process)", ""]
    lines += [f"Incidents ({len(listed)} laps):", *listed] if listed else [f"No incident in {total} laps."]
    driven = sum(r.get("laps_completed") or 0 for r in rows)
    lines += ["", f"{total} laps ({driven} driven to the end) in {wall:.1f} s wall over {jobs} "
                  f"process{'es' if jobs > 1 else ''}: {total / wall if wall else 0:.3f} laps/s, "
                  f"{wall * jobs / total if total else float('nan'):.1f} s per lap per process.",
              f"Replay one: python -m training.cli drive --agent NAME --seed SEED --traffic {traffic} "
              f"--laps {laps} (and --model PATH for a policy)."]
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
    parser.add_argument("--traffic", default="heavy", help="traffic preset: light, medium or heavy (default heavy)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[DEFAULT_SEED], metavar="SEED",
                        help=f"one value: the first seed, the next ones following (default {DEFAULT_SEED}); "
                             "several: the seeds themselves")
    parser.add_argument("--env-config", action="append", default=[], metavar="KEY=VALUE",
                        help="override a key of configs/env.yaml (repeatable), e.g. time_limit=30 or map=FILE")
    parser.add_argument("--jobs", type=int, default=None, help="parallel processes (default: every core)")
    parser.add_argument("--out", default=None, metavar="DIR", help="write laps.csv and soak.md into this folder")
    return parser


@dataclass
class Plan:
    """A checked soak: its drivers, seeds, env config, tasks and processes."""

    drivers: list[Driver]
    seeds: list[int]
    env_cfg: dict
    tasks: list[Task]
    jobs: int
    out: Path | None


def plan(args: argparse.Namespace) -> Plan:
    """The soak the arguments ask for, every one checked before the first lap (ConfigError naming it)."""
    per_episode = integer(ge=1).parse(args.laps_per_episode, "--laps-per-episode")
    jobs = integer(ge=1, null=True).parse(args.jobs, "--jobs")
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
    out = None if args.out is None else check_folder(args.out, "--out")
    env_cfg = resolve_env(load_benchmark(), traffic=args.traffic, laps=per_episode, env_sets=args.env_config)
    env_cfg["record_trace"] = True
    drivers = drivers_from(args.drivers, env_cfg)
    tasks = [Task(i, e, seed, d, env_cfg) for e, seed in enumerate(seeds) for i, d in enumerate(drivers)]
    return Plan(drivers, seeds, env_cfg, tasks, min(jobs or os.cpu_count() or 1, len(tasks)), out)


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
    except ConfigError as err:
        parser.exit(2, f"soak.py: error: {err}\n")
    except KeyboardInterrupt:
        parser.exit(130, "soak.py: interrupted before the first lap\n")
    rows, wall, interrupted = soak(soaked.tasks, soaked.jobs, progress=sys.stderr.isatty())
    text = report(rows, soaked.drivers, soaked.seeds, soaked.env_cfg, wall=wall, jobs=soaked.jobs,
                  interrupted=interrupted)
    print(text, end="")
    if soaked.out is not None:
        write_outputs(soaked.out, rows, text)
        print(f"written to {soaked.out}/")
    return 130 if interrupted else 0


if __name__ == "__main__":
    sys.exit(main())
