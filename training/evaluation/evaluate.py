"""The evaluation harness: drivers compared on the same seeds, judged from the executed trace.

``highway-loop evaluate --agents fsm mobil idm random ppo=runs/a/best.zip --episodes 20``
drives episode ``i`` with seed ``seed + i`` for *every* agent (a paired comparison), in parallel
over the cores, and writes to ``--out``:

======================  =======================================================================
``episodes.csv``        one row per agent and episode: every metric of ``EpisodeResult``, plus
                        lane changes per km and straddles over the limit
``summary.md``          the tables printed to the terminal: means with 95 % Student-t intervals,
                        and the interquartile mean with stratified-bootstrap intervals
``summary.json``        the same for machines, with the config and the rows
``speed.png``           mean speed per agent, with intervals; ``lap_time.png`` likewise
``speed_over_distance.png``  the speed along one lap per agent (the first episode)
``accel_jerk.png``      per-tick acceleration and jerk along that lap, against the limits
``traces.npz``          the arrays of those two plots
======================  =======================================================================

Agents: a name from ``agents.available()``; ``ppo=PATH.zip`` or ``maskable_ppo=PATH.zip`` for a
trained policy. Several models of one kind (``ppo=runs/a/best.zip ppo=runs/b/best.zip``) form
one group: its row is over the *runs* (the mean of each run's episodes, a t-interval over runs)
and its IQM is over the ``(runs, episodes)`` matrix with runs resampled within each episode
seed. ``KIND:LABEL`` (``idm:twin``, ``ppo:big=runs/c/best.zip``) names the group explicitly. For
a group of one, the IQM is over its episodes.

``--env highway-fast-v0`` (or ``highway-v0``) runs the same comparison on highway-env: the drivers
through :class:`training.bridges.highway_env.HighwayEnvBridge` (behaviours as meta-actions, the
scene from highway-env's kinematics), a ``ppo=`` model trained there on highway-env's own env
(its observation, its meta-actions). highway-env measures no executed trace, no jerk and no lap,
so its tables hold what it does measure: collisions, time driven, mean and top speed,
highway-env's return, lane changes; the files are ``episodes.csv``, ``summary.md``,
``summary.json``, ``speed.png`` and ``reward.png``. A model trained on the other simulator is
refused (its observation and action spaces are checked before any episode).
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
from envs.units import MPH

MODEL_KINDS = ("ppo", "maskable_ppo")
BENCHMARK_KEYS = ("agents", "episodes", "seed", "traffic", "jobs", "confidence", "bootstrap_reps",
                  "bootstrap_seed", "time_limit_per_lap", "env")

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

# on highway-env: only what it measures
HIGHWAY_ENV_METRICS: dict[str, tuple[str, str]] = {
    "collisions": ("collisions / episode", ".2f"),
    "time": ("time driven [s]", ".1f"),
    "mean_speed_mph": ("mean speed [mph]", ".2f"),
    "max_speed_mph": ("top speed [mph]", ".1f"),
    "reward": ("highway-env return", ".2f"),
    "lane_changes": ("lane changes", ".2f"),
    "lane_changes_per_km": ("lane changes / km", ".2f"),
    "distance": ("distance [m]", ".0f"),
}
HIGHWAY_ENV_TABLES = (("Safety", ("collisions", "time")),
                      ("Driving", ("mean_speed_mph", "max_speed_mph", "reward", "lane_changes", "lane_changes_per_km",
                                   "distance")))
HIGHWAY_ENV_IQM = ("mean_speed_mph", "collisions", "reward", "lane_changes")
LOOP_ENV = "HighwayLoop-v0"


# --- the agents ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class AgentSpec:
    """One ``--agents`` entry: the driver kind, the group (row) it belongs to, its model file."""

    text: str
    kind: str
    group: str
    path: str | None = None

    @property
    def member(self) -> str:
        return self.path if self.path is not None else self.group


def parse_agents(texts: Sequence[str], available: Sequence[str]) -> list[AgentSpec]:
    """``--agents`` entries as specs; ValueError naming a bad one."""
    if not texts:
        raise ValueError("--agents: name at least one agent")
    kinds = [k for k in available if k != "ppo"] + list(MODEL_KINDS)
    specs: list[AgentSpec] = []
    seen: set[tuple[str, str]] = set()
    for text in texts:
        head, sep, path = text.partition("=")
        kind, colon, label = head.partition(":")
        if not kind or (colon and not label):
            raise ValueError(f"--agents {text!r}: expected NAME, NAME:LABEL, ppo=PATH.zip or ppo:LABEL=PATH.zip")
        if kind not in kinds:
            raise ValueError(f"--agents: unknown agent {kind!r}; choose one of {', '.join(sorted(kinds))} "
                             "(ppo and maskable_ppo take a model: ppo=PATH.zip)")
        if kind in MODEL_KINDS and not (sep and path):
            raise ValueError(f"--agents {text!r}: {kind} needs a model file: {kind}=PATH.zip")
        if kind not in MODEL_KINDS and sep:
            raise ValueError(f"--agents {text!r}: {kind} takes no model file")
        spec = AgentSpec(text=text, kind=kind, group=label or kind, path=path or None)
        if (spec.group, spec.member) in seen:
            raise ValueError(f"--agents: {text!r} is given twice (label a second copy: {kind}:LABEL)")
        seen.add((spec.group, spec.member))
        specs.append(spec)
    for group in {s.group for s in specs}:
        members = [s for s in specs if s.group == group]
        if len(members) > 1 and any(s.path is None for s in members):
            raise ValueError(f"--agents: group {group!r} mixes drivers without a model; give them different labels")
    return specs


def make_agent(spec: AgentSpec):
    import agents

    if spec.kind in MODEL_KINDS:
        return agents.make("ppo", path=spec.path, algo=None if spec.kind == "ppo" else spec.kind)
    return agents.make(spec.kind)


_MODEL_CACHE: dict[tuple[str, str], Any] = {}


def _agent_for(spec: AgentSpec):
    """A fresh rule-based agent per episode; a loaded policy is reused (it keeps no state)."""
    if spec.kind not in MODEL_KINDS:
        return make_agent(spec)
    key = (spec.kind, spec.path)
    if key not in _MODEL_CACHE:
        _MODEL_CACHE[key] = make_agent(spec)
    return _MODEL_CACHE[key]


# --- config -------------------------------------------------------------------------------------

def load_benchmark(path: str | None = None) -> dict:
    """``configs/benchmark.yaml`` (or ``path``), checked for unknown keys."""
    import yaml
    from importlib import resources

    if path is None:
        text = resources.files("configs").joinpath("benchmark.yaml").read_text(encoding="utf-8")
    else:
        text = Path(path).read_text(encoding="utf-8")
    data = yaml.safe_load(text) or {}
    unknown = sorted(set(data) - set(BENCHMARK_KEYS))
    if unknown:
        raise ValueError(f"benchmark config: unknown key {unknown[0]!r}; known keys: {', '.join(BENCHMARK_KEYS)}")
    return data


def traffic_presets() -> list[str]:
    from envs.config import load_yaml
    return list(load_yaml("traffic.yaml")["presets"])


# --- one episode (in a worker) --------------------------------------------------------------------

def _init_worker() -> None:
    from training.train import limit_threads
    limit_threads()


def _lap_trace(chunks: list[dict], dt: float, loop_length: float) -> dict[str, np.ndarray]:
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


def episode_row(spec: AgentSpec, episode: int, result, straddle_limit: float) -> dict:
    """One CSV row: who, which seed, and every measured number."""
    data = result.as_dict()
    data.pop("extra", None)
    data.pop("agent", None)
    row: dict[str, Any] = {"agent": spec.group, "member": spec.member, "kind": spec.kind, "episode": episode}
    row.update(data)
    km = result.distance / 1000.0
    row["lane_changes_per_km"] = result.lane_changes / km if km > 0 else None
    row["straddle_incidents"] = int(result.longest_straddle > straddle_limit + 1e-9)
    return row


def run_highway_env_task(index: int, spec: AgentSpec, episode: int, seed: int, env_cfg: dict,
                         env_id: str) -> tuple[int, int, dict, None, float]:
    """One (agent, episode) on highway-env: a driver through the bridge, a model on the env itself."""
    from training.bridges import highway_env as bridge

    started = time.perf_counter()
    agent = _agent_for(spec)
    result = bridge.run_highway_env_episode(agent, seed, env_id, env_cfg, meta_actions=spec.kind in MODEL_KINDS)
    wall = time.perf_counter() - started
    row: dict[str, Any] = {"agent": spec.group, "member": spec.member, "kind": spec.kind, "episode": episode}
    row.update(bridge.episode_row(result))
    return index, episode, row, None, wall


def run_task(task: tuple) -> tuple[int, int, dict, dict | None, float]:
    """Drive one (agent, episode) task; returns its row and, when asked, its lap trace."""
    from training.evaluation.rollout import run_episode

    index, spec, episode, seed, env_cfg, want_trace, env_id = task
    if env_id != LOOP_ENV:
        return run_highway_env_task(index, spec, episode, seed, env_cfg, env_id)
    chunks: list[dict] = []
    meta: dict = {}

    def on_step(env, info):
        if want_trace:
            tr = info["trace"]
            chunks.append({k: np.asarray(tr[k], float) for k in ("t", "x", "y")})
            meta["dt"], meta["loop"] = env.unwrapped.dt, env.unwrapped.road.length

    started = time.perf_counter()
    agent = _agent_for(spec)
    result = run_episode(agent, seed, env_cfg, on_step=on_step)
    wall = time.perf_counter() - started
    row = episode_row(spec, episode, result, float(env_cfg["limits"]["straddle_time"]))
    trace = _lap_trace(chunks, meta["dt"], meta["loop"]) if want_trace and chunks else None
    return index, episode, row, trace, wall


# --- the statistics -------------------------------------------------------------------------------

def _clean(x: Any) -> Any:
    """JSON-safe: NaN and inf as null, numpy scalars as Python ones."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x


def _value(row: dict, key: str) -> float:
    v = row.get(key)
    return math.nan if v is None else float(v)


def summarise(rows: Sequence[dict], specs: Sequence[AgentSpec], episodes: Sequence[int], *, confidence: float = 0.95,
              reps: int = 2000, seed: int = 0, metrics_spec: Mapping[str, tuple[str, str]] = METRICS,
              iqm_keys: Sequence[str] = IQM_METRICS) -> dict[str, dict]:
    """Per group: the mean and t-interval of every metric, and the IQM with its bootstrap interval."""
    from training.evaluation.stats import finite, mean_ci, stratified_bootstrap_ci

    groups: dict[str, list[AgentSpec]] = {}
    for s in specs:
        groups.setdefault(s.group, []).append(s)
    out: dict[str, dict] = {}
    for group, members in groups.items():
        mine = [r for r in rows if r["agent"] == group]
        # (members, episodes) matrix of each metric; NaN where missing
        order = {e: j for j, e in enumerate(episodes)}
        member_index = {m.member: i for i, m in enumerate(members)}
        metrics, iqms = {}, {}
        for key in metrics_spec:
            mat = np.full((len(members), len(episodes)), np.nan)
            for r in mine:
                if r["episode"] in order:
                    mat[member_index[r["member"]], order[r["episode"]]] = _value(r, key)
            if len(members) == 1:
                values = mat[0]
                over = "episodes"
            else:
                with np.errstate(all="ignore"):
                    values = np.array([np.nanmean(row) if np.isfinite(row).any() else np.nan for row in mat])
                over = "runs"
            mean, low, high, n = mean_ci(values, confidence)
            fin = finite(mat)
            metrics[key] = {"mean": mean, "ci_low": low, "ci_high": high, "n": n, "over": over,
                            "min": float(fin.min()) if fin.size else math.nan,
                            "max": float(fin.max()) if fin.size else math.nan}
            if key in iqm_keys:
                if len(members) == 1:
                    scores = finite(mat[0])[:, None]          # runs = episodes, one task
                else:
                    scores = mat[:, np.isfinite(mat).all(axis=0)]  # runs x episode seeds
                if scores.size:
                    point, lo, hi = stratified_bootstrap_ci(scores, reps=reps, confidence=confidence, seed=seed)
                    iqms[key] = {"iqm": point, "ci_low": lo, "ci_high": hi, "runs": int(scores.shape[0]),
                                 "tasks": int(scores.shape[1])}
                else:
                    iqms[key] = {"iqm": math.nan, "ci_low": math.nan, "ci_high": math.nan, "runs": 0, "tasks": 0}
        out[group] = {"members": [m.member for m in members], "kinds": sorted({m.kind for m in members}),
                      "episodes": len(mine), "metrics": metrics, "iqm": iqms}
    return out


# --- the harness ----------------------------------------------------------------------------------

def resolve_env(bench: Mapping[str, Any], *, traffic: str | None = None, laps: int | None = None,
                safety_filter: bool = True, env_sets: Iterable[str] = ()) -> dict:
    """The checked env config of the benchmark (one env is built and reset to check it)."""
    from training.train import _assign, check_env_config, parse_assignments

    env = dict(bench.get("env") or {})
    if traffic is not None:
        env["traffic"] = traffic
    elif "traffic" not in env and bench.get("traffic") is not None:
        env["traffic"] = bench["traffic"]
    if laps is not None:
        env["laps"] = laps
    env["safety_filter"] = bool(safety_filter)
    explicit = "time_limit" in env
    for path, value in parse_assignments(env_sets, "--env-config"):
        _assign(env, path, value)
        explicit |= path == ["time_limit"]
    if not explicit:
        env["time_limit"] = float(bench.get("time_limit_per_lap", 600.0)) * int(env.get("laps", 1))
    return check_env_config(env)


def resolve_highway_env(env_id: str, env_sets: Iterable[str] = ()) -> dict:
    """highway-env's config of ``env_id`` with the ``--env-config`` overrides, checked, in full."""
    from training.bridges.highway_env import check_config
    from training.train import _assign, parse_assignments

    env: dict = {}
    for path, value in parse_assignments(env_sets, "--env-config"):
        _assign(env, path, value)
    return check_config(env_id, env)


def _check_agents(specs: Sequence[AgentSpec], env_cfg: dict, env_id: str = LOOP_ENV) -> None:
    """Load every model once and let it act on a first observation: a missing or corrupt file,
    or a model trained on another simulator or observation, fails before any episode runs."""
    import gymnasium as gym

    models = [s for s in specs if s.kind in MODEL_KINDS]
    if not models:
        return
    if env_id == LOOP_ENV:
        env = gym.make(LOOP_ENV, config=env_cfg)
    else:
        from training.bridges.highway_env import make_highway_env
        masked = [s.text for s in models if s.kind == "maskable_ppo"]
        if masked:
            raise ValueError(f"--agents {masked[0]}: MaskablePPO needs action masks, which {env_id} (highway-env) "
                             "does not give; give a PPO model trained with highway-loop train --env " + env_id)
        env = make_highway_env(env_id, env_cfg)
    try:
        obs, info = env.reset(seed=0)
        for spec in models:
            agent = make_agent(spec)
            if env_id != LOOP_ENV and agent.algo == "maskable_ppo":
                raise ValueError(f"--agents {spec.text}: {agent.path!r} holds a MaskablePPO model; highway-env "
                                 "gives no action masks")
            agent.check_env(env.observation_space, env.action_space, env_id)
            agent.reset(0)
            agent.action(obs, info)
    finally:
        env.close()


def evaluate(specs: Sequence[AgentSpec], env_cfg: dict, *, episodes: int, seed: int, out: str | os.PathLike,
             jobs: int | None = None, confidence: float = 0.95, reps: int = 2000, bootstrap_seed: int = 0,
             progress: bool | None = None, plots: bool = True, echo: bool = True, env_id: str = LOOP_ENV) -> dict:
    """Run the benchmark and write every artefact into ``out``; returns the JSON summary.

    ``env_id``: HighwayLoop-v0 (``env_cfg`` from :func:`resolve_env`) or a highway-env id
    (``env_cfg`` from :func:`resolve_highway_env`)."""
    from tqdm import tqdm

    from training.evaluation import report

    if episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {episodes}")
    if jobs is not None and jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {jobs}")
    on_loop = env_id == LOOP_ENV
    if not on_loop:
        from training.bridges.highway_env import check_env_id
        check_env_id(env_id)
    _check_agents(specs, env_cfg, env_id)
    out_path = Path(out)
    out_path.mkdir(parents=True, exist_ok=True)
    first_of_group = {}
    for i, s in enumerate(specs):
        first_of_group.setdefault(s.group, i)
    tasks = [(i, s, e, seed + e, env_cfg, on_loop and first_of_group[s.group] == i and e == 0, env_id)
             for e in range(episodes) for i, s in enumerate(specs)]
    jobs = min(jobs or os.cpu_count() or 1, len(tasks))
    if progress is None:
        progress = sys.stderr.isatty()
    results: list[tuple] = []
    interrupted = False
    started = time.perf_counter()
    bar = tqdm(total=len(tasks), unit="episode", desc="evaluate", disable=not progress, dynamic_ncols=True)
    pool = None
    try:
        if jobs == 1:
            _init_worker()
            for task in tasks:
                results.append(run_task(task))
                bar.update()
        else:
            pool = mp.get_context("spawn").Pool(jobs, initializer=_init_worker)
            for res in pool.imap_unordered(run_task, tasks, chunksize=1):
                results.append(res)
                bar.update()
            pool.close()
            pool.join()
    except KeyboardInterrupt:
        interrupted = True
        if pool is not None:
            pool.terminate()
            pool.join()
        print(f"\nhighway-loop evaluate: interrupted after {len(results)} of {len(tasks)} episodes; "
              "writing what was measured", file=sys.stderr)
    finally:
        bar.close()
    wall = time.perf_counter() - started
    if not results:
        raise ValueError("no episode finished; nothing to write")
    results.sort(key=lambda r: (r[0], r[1]))
    rows = [r[2] for r in results]
    traces = {specs[r[0]].group: r[3] for r in results if r[3] is not None}
    done_episodes = sorted({r[1] for r in results})
    metrics_spec, iqm_keys = (METRICS, IQM_METRICS) if on_loop else (HIGHWAY_ENV_METRICS, HIGHWAY_ENV_IQM)
    summary = summarise(rows, specs, done_episodes, confidence=confidence, reps=reps, seed=bootstrap_seed,
                        metrics_spec=metrics_spec, iqm_keys=iqm_keys)

    report.write_csv(rows, out_path / "episodes.csv")
    if on_loop:
        header = {"env_id": env_id, "episodes": episodes, "seeds": [seed + e for e in range(episodes)],
                  "traffic": env_cfg["traffic"], "laps": env_cfg["laps"], "safety_filter": env_cfg["safety_filter"],
                  "confidence": confidence, "bootstrap_reps": reps, "agents": [s.text for s in specs], "jobs": jobs}
        markdown = report.summary_markdown(summary, header, METRICS, SAFETY_TABLE, DRIVING_TABLE, IQM_METRICS)
    else:
        header = {"env_id": env_id, "episodes": episodes, "seeds": [seed + e for e in range(episodes)],
                  "duration": env_cfg["duration"], "lanes": env_cfg["lanes_count"],
                  "vehicles": env_cfg["vehicles_count"], "confidence": confidence, "bootstrap_reps": reps,
                  "agents": [s.text for s in specs], "jobs": jobs}
        title = (f"# highway-loop benchmark on {env_id} (highway-env): {env_cfg['lanes_count']} lanes, "
                 f"{env_cfg['vehicles_count']} vehicles, episodes of {env_cfg['duration']} s")
        note = ("Our drivers act through the bridge (behaviours as meta-actions); a PPO model trained on highway-env "
                "acts on its env directly. An episode ends at the first collision. Speed is progress along the "
                "road over time driven; the return is highway-env's reward summed. highway-env measures no trace, "
                "jerk or lap: those metrics are not reported.")
        markdown = report.summary_markdown(summary, header, HIGHWAY_ENV_METRICS, (), (), HIGHWAY_ENV_IQM,
                                           title=title, note=note, tables=HIGHWAY_ENV_TABLES)
    (out_path / "summary.md").write_text(markdown, encoding="utf-8")
    data = {"config": header, "env": env_cfg, "wall_time": wall, "interrupted": interrupted,
            "episode_wall_time": {s.text: float(np.mean([r[4] for r in results if r[0] == i]))
                                  for i, s in enumerate(specs) if any(r[0] == i for r in results)},
            "groups": summary, "episodes": rows}
    (out_path / "summary.json").write_text(json.dumps(_clean(data), indent=2) + "\n", encoding="utf-8")
    if plots and not on_loop:
        report.plot_bars(summary, "mean_speed_mph", "mean speed [mph]", out_path / "speed.png", confidence=confidence)
        report.plot_bars(summary, "reward", "highway-env return", out_path / "reward.png", confidence=confidence)
    elif plots:
        limits = {"speed_mph": float(env_cfg["road"]["speed_limit_mph"]),
                  "accel": float(env_cfg["limits"]["max_accel"]), "jerk": float(env_cfg["limits"]["max_jerk"])}
        report.plot_bars(summary, "mean_speed_mph", "mean speed [mph]", out_path / "speed.png",
                         limit=limits["speed_mph"], confidence=confidence)
        report.plot_bars(summary, "lap_time", "lap time [s]", out_path / "lap_time.png", confidence=confidence)
        report.plot_speed_over_distance(traces, out_path / "speed_over_distance.png", limits["speed_mph"])
        report.plot_accel_jerk(traces, out_path / "accel_jerk.png", limits["accel"], limits["jerk"])
        np.savez_compressed(out_path / "traces.npz",
                            **{f"{g}/{k}": v for g, tr in traces.items() for k, v in tr.items()})
    if echo:
        print(markdown)
        print(f"{len(rows)} episodes in {wall:.1f} s over {jobs} process{'es' if jobs > 1 else ''}; "
              f"written to {out_path}/")
    return _clean(data)
