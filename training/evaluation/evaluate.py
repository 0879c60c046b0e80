"""The evaluation harness: drivers compared on the same seeds, judged from the executed trace.

``highway-loop evaluate --agents fsm mobil idm random ppo=runs/a/best.zip --episodes 20``
drives episode ``i`` with seed ``seed + i`` for *every* agent (a paired comparison), in parallel
over the cores, and writes to ``--out``:

======================  =======================================================================
``episodes.csv``        one row per agent and episode: every metric of ``EpisodeResult``, plus
                        lane changes per km and straddles over the limit; the task's columns
                        ``task_success`` (1/0, empty without a task), ``missed_exits``,
                        ``time_to_goal`` (empty until the exit is taken), ``closure_incidents``
``summary.md``          the tables printed to the terminal: means with 95 % Student-t intervals,
                        the task's success rate with its Wilson interval (with a task), and the
                        interquartile mean with stratified-bootstrap intervals
``summary.json``        the same for machines, with the config and the rows
``speed.png``           mean speed per agent, with intervals; ``lap_time.png`` likewise
``speed_over_distance.png``  the speed along one lap per agent (the first episode)
``accel_jerk.png``      per-tick acceleration and jerk along that lap, against the limits
``traces.npz``          the arrays of those two plots
======================  =======================================================================

Agents: a name from ``agents.available()``; ``ppo=PATH.zip`` or ``maskable_ppo=PATH.zip`` for a
trained policy; ``MODULE:FACTORY[:LABEL]`` for a driver of the user's own (``training.evaluation.tasks``). Several models of one kind (``ppo=runs/a/best.zip ppo=runs/b/best.zip``) form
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

``--suite [NAME]`` / ``--scenario NAME`` (:func:`evaluate_suite`) runs the scenarios of
``configs/scenarios.yaml`` (``envs.scenarios``: each its own map, traffic and timing) instead of
one preset, every agent on the same seeds in every scenario, all in one pool with one progress
bar, and writes one summary: ``episodes.csv`` with a leading ``scenario`` column, ``summary.md``
and ``summary.json`` (per scenario the means and intervals, the spread of the best driver over
IDM, the normalised scores of ``training.evaluation.scores`` with their IQM over the suite, and
the raw safety, comfort and courtesy tables; the task's success rates for the scenarios with a
task), ``suite_speed.png`` (per-scenario bars with intervals) and ``normalised_scores.png`` (the
score profile). Runs without them are unchanged.

``--backend ray [--address ADDR]`` runs the same tasks as Ray tasks, on a local Ray instance or a
cluster (``training.evaluation.ray_backend``): the same rows for the same seeds, into the same files.
On either backend a failure is a result: an episode that raises is retried (``--retries``), one
past ``--episode-timeout`` is stopped, a killed worker costs only its own episode (retried), and
what still fails is listed in ``summary.json``'s ``failed``; Ctrl-C keeps what finished, and
``summary.md`` then names the missing episodes (``training.evaluation.local_backend``).

What differs between the simulators (the env config, one episode's row, the tables and plots)
is asked of the simulator's adapter, ``training.bridges.adapter_for(env_id)``; this module runs
the tasks, the statistics and the files the same way for both.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
from tqdm import tqdm

from envs.config import ConfigError, Spec, free, integer, load_yaml, mapping, number, resolve, text
from envs.scenarios import overlay
from training.bridges import ENV_IDS, adapter_for
from training.evaluation import report
from training.evaluation.benchmark_score import add_scores, score_markdown, score_summary
from training.evaluation.local_backend import LocalBackend
from training.evaluation.ray_backend import RayBackend
from training.evaluation.scores import HIGH, LOW, suite_scores
from training.evaluation.stats import finite, mean_ci, stratified_bootstrap_ci, wilson_ci
from training.evaluation.tasks import (EPISODE_TIMEOUT, FACTORY_KIND, MODEL_KINDS, TASK_RETRIES,  # noqa: F401
                                       AgentSpec, EpisodeTask, check_factories, describe_task, make_agent,
                                       parse_agents, run_task, use_model)
from training.outputs import check_folder
from training.overrides import read_yaml_file

BACKENDS = ("local", "ray")
"""Where the episodes run: ``local``, this process or a pool of ``--jobs`` spawned processes (the
default; ``training.evaluation.local_backend``), or ``ray``, one Ray task each
(``training.evaluation.ray_backend``)."""
RUN_FILES = ("episodes.csv", "summary.md", "summary.json", "traces.npz")
"""What an evaluation writes besides its plots (``*.png``): an old run's are removed first."""


# --- config -------------------------------------------------------------------------------------

def traffic_presets() -> list[str]:
    return list(load_yaml("traffic.yaml")["presets"])


def _known_preset(value: str, cfg: Mapping[str, Any]) -> str | None:
    presets = traffic_presets()
    return None if value in presets else f"must be one of {', '.join(presets)}, got {value!r}"


def _agent_names(value: Any, cfg: Mapping[str, Any]) -> str | None:
    if isinstance(value, list) and value and all(isinstance(v, str) and v for v in value):
        return None  # each entry is read by parse_agents, as --agents is
    return f"must be a non-empty list of --agents entries (fsm, ppo=PATH.zip, ...), got {value!r}"


BENCHMARK_SCHEMA: dict[str, Spec] = {
    "agents": free(check=_agent_names),
    "episodes": integer(ge=1),
    "seed": integer(ge=0),
    "traffic": text(null=True, check=_known_preset),
    "jobs": integer(ge=1, null=True),
    "confidence": number(gt=0, lt=1),
    "bootstrap_reps": integer(ge=1),
    "bootstrap_seed": integer(ge=0),
    "time_limit_per_lap": number(gt=0),
    "env": mapping(null=True),    # overrides of configs/env.yaml, checked by the simulator's adapter
}
"""Every key of ``configs/benchmark.yaml`` (units in its comments)."""


def resolve_benchmark(overrides: Mapping[str, Any] | None = None) -> dict:
    """``configs/benchmark.yaml`` with ``overrides`` merged in (an ``env`` given replaces the
    file's whole), every value checked; ConfigError naming a ``benchmark.*`` key."""
    return resolve(load_yaml("benchmark.yaml"), overrides, BENCHMARK_SCHEMA, where="benchmark")


def load_benchmark(path: str | None = None) -> dict:
    """``configs/benchmark.yaml``, or the file ``path`` merged over it, checked."""
    return resolve_benchmark(None if path is None else read_yaml_file(path, "benchmark config"))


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


clean_json = _clean
"""JSON-safe data (NaN and inf as null, numpy scalars as Python ones), for other modules' files."""


def _value(row: dict, key: str) -> float:
    v = row.get(key)
    return math.nan if v is None else float(v)


def summarise(rows: Sequence[dict], specs: Sequence[AgentSpec], episodes: Sequence[int], *,
              metrics_spec: Mapping[str, tuple[str, str]], iqm_keys: Sequence[str], confidence: float = 0.95,
              reps: int = 2000, seed: int = 0) -> dict[str, dict]:
    """Per group: the mean and t-interval of every metric in ``metrics_spec``, and for ``iqm_keys``
    the IQM with its bootstrap interval."""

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


TASK_METRICS = ("time_to_goal", "missed_exits", "closure_incidents")
"""The task's columns averaged per agent besides its success rate (``time_to_goal`` over the
episodes that reached the goal)."""


def task_summary(rows: Sequence[dict], confidence: float = 0.95) -> dict[str, dict]:
    """Per group, over its episodes with a task (``task_success`` 1 or 0; none without a task):
    the success rate with its Wilson score interval (every episode of the group's models pooled),
    and the mean and t-interval of each of ``TASK_METRICS``. Empty without a task."""

    out: dict[str, dict] = {}
    for group in dict.fromkeys(r["agent"] for r in rows):
        mine = [r for r in rows if r["agent"] == group and r.get("task_success") is not None]
        if not mine:
            continue
        successes = sum(int(r["task_success"]) for r in mine)
        rate, low, high = wilson_ci(successes, len(mine), confidence)
        out[group] = {"episodes": len(mine), "successes": successes,
                      "success_rate": {"rate": rate, "ci_low": low, "ci_high": high, "interval": "wilson"}}
        for key in TASK_METRICS:
            mean, lo, hi, n = mean_ci([_value(r, key) for r in mine], confidence)
            out[group][key] = {"mean": mean, "ci_low": lo, "ci_high": hi, "n": n}
    return out


# --- the harness ----------------------------------------------------------------------------------

def resolve_env(bench: Mapping[str, Any], *, traffic: str | None = None, laps: int | None = None,
                safety_filter: bool = True, env_sets: Iterable[str] = (), env_id: str | None = None) -> dict:
    """The checked env config of the benchmark on ``env_id`` (default HighwayLoop-v0): the
    benchmark file's (``bench``, over ``configs/benchmark.yaml``), the options', then
    ``--env-config``'s; one env is built and reset to check it."""

    return adapter_for(env_id or ENV_IDS[0]).benchmark_config(resolve_benchmark(bench), traffic=traffic, laps=laps,
                                                              safety_filter=safety_filter, env_sets=env_sets)


def _check_agents(specs: Sequence[AgentSpec], env_cfg: dict, adapter) -> None:
    """Load every model once and let it act on a first observation: a missing or corrupt file,
    a kind the simulator does not allow, or a model trained on another simulator or observation,
    fails before any episode runs; a driver of the user's own is built once (its module imports,
    its factory returns something with ``reset`` and ``act``)."""
    check_factories(specs)
    models = [s for s in specs if s.kind in MODEL_KINDS]
    if not models:
        return
    for spec in models:
        adapter.check_algorithm(spec.kind, f"--agents {spec.text}")
    env = adapter.make_env(env_cfg)
    try:
        obs, info = env.reset(seed=0)
        for spec in models:
            agent = make_agent(spec)
            adapter.check_algorithm(agent.algo, f"--agents {spec.text} ({agent.path!r} holds a {agent.algo} model)")
            agent.check_env(env.observation_space, env.action_space, adapter.env_id)
            agent.reset(0)
            agent.action(obs, info)
    finally:
        env.close()


def episode_backend(backend: Any = "local", address: str | None = None, retries: int = TASK_RETRIES,
                    timeout: float | None = EPISODE_TIMEOUT, jobs: int = 1):
    """The backend the episodes run on: ``"local"``, a ``training.evaluation.local_backend.LocalBackend``
    of ``jobs`` processes; ``"ray"``, a ``training.evaluation.ray_backend.RayBackend`` joining
    ``address``; a backend object as it is. ``retries`` and ``timeout`` [s] apply to every episode."""
    if not isinstance(backend, str):
        return backend
    if backend not in BACKENDS:
        raise ConfigError(f"--backend: must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "local":
        if address is not None:
            raise ConfigError("--address: the address of a Ray cluster, for --backend ray only")
        return LocalBackend(jobs, retries, timeout)
    return RayBackend(address, retries, timeout=timeout)


def clear_old_run(out: Path) -> None:
    """Remove what an earlier evaluation wrote into ``out`` (its tables, traces and plots), so the
    folder holds only the new run's; other files are left alone."""
    old = [out / name for name in RUN_FILES if (out / name).is_file()]
    if not old:
        return
    old += sorted(out.glob("*.png"))
    for path in old:
        path.unlink()
    print(f"highway-loop evaluate: {out}/ held an earlier evaluation; its files were removed", file=sys.stderr)


def _run_tasks(tasks: Sequence[EpisodeTask], progress: bool, backend: Any) -> tuple[list, bool]:
    """Every task on the ``backend`` (:func:`episode_backend`); Ctrl-C (or SIGTERM, which the CLI
    turns into it) stops early and keeps what finished. Returns the results (in finishing order)
    and whether it was interrupted."""

    results: list = []
    interrupted = False
    bar = tqdm(total=len(tasks), unit="episode", desc="evaluate", disable=not progress, dynamic_ncols=True)
    stream = backend.episodes(tasks)
    try:
        for res in stream:
            results.append(res)
            bar.update()
    except KeyboardInterrupt:
        interrupted = True
        print(f"\nhighway-loop evaluate: interrupted after {len(results)} of {len(tasks)} episodes; "
              "writing what was measured", file=sys.stderr)
    finally:
        stream.close()   # stops what still runs
        bar.close()
    return results, interrupted


def missing_episodes(tasks: Sequence[EpisodeTask], results: Sequence, failed: Sequence[dict]) -> list[dict]:
    """The tasks that neither finished nor failed (an interrupted run's), as ``describe_task`` says them."""
    done = {(r.index, r.episode, r.row.get("scenario")) for r in results}
    lost = {(f["agent"], f["member"], f["episode"], f["scenario"]) for f in failed}
    return [describe_task(t) for t in tasks if (t.index, t.episode, t.scenario) not in done
            and (t.spec.group, t.spec.member, t.episode, t.scenario) not in lost]


def _workers(header: Mapping[str, Any]) -> str:
    """Where a run's episodes ran, for its last line: ``2 processes``, ``4 Ray CPUs``."""
    if header.get("backend") == "ray":
        return f"{header['jobs']} Ray CPU{'s' if header['jobs'] > 1 else ''}"
    return f"{header['jobs']} process{'es' if header['jobs'] > 1 else ''}"


def evaluate(specs: Sequence[AgentSpec], env_cfg: dict, *, episodes: int, seed: int, out: str | os.PathLike,
             jobs: int | None = None, confidence: float = 0.95, reps: int = 2000, bootstrap_seed: int = 0,
             progress: bool | None = None, plots: bool = True, echo: bool = True, env_id: str | None = None,
             backend: Any = "local", address: str | None = None, retries: int = TASK_RETRIES,
             episode_timeout: float | None = EPISODE_TIMEOUT, split: str | None = None) -> dict:
    """Run the benchmark and write every artefact into ``out``; returns the JSON summary.

    ``env_id``: HighwayLoop-v0 (the default) or a highway-env id, ``env_cfg`` from
    :func:`resolve_env` with the same ``env_id``. ``backend``, ``address``, ``retries``,
    ``episode_timeout``: where the episodes run and how a failing one is handled
    (:func:`episode_backend`); the rows are the same on every backend."""

    episodes = BENCHMARK_SCHEMA["episodes"].parse(episodes, "--episodes")
    jobs = BENCHMARK_SCHEMA["jobs"].parse(jobs, "--jobs")
    out_path = check_folder(out, "--out")
    adapter = adapter_for(env_id or ENV_IDS[0])
    first_of_group = {}
    for i, s in enumerate(specs):
        first_of_group.setdefault(s.group, i)
    tasks = [EpisodeTask(i, s, e, seed + e, env_cfg, first_of_group[s.group] == i and e == 0, adapter.env_id)
             for e in range(episodes) for i, s in enumerate(specs)]
    runner = episode_backend(backend, address, retries, episode_timeout, min(jobs or os.cpu_count() or 1, len(tasks)))
    _check_agents(specs, env_cfg, adapter)
    results, state = _execute(tasks, runner, out_path, progress)
    results.sort(key=lambda r: (r.index, r.episode))
    header = {"env_id": adapter.env_id, "episodes": episodes, "seeds": [seed + e for e in range(episodes)],
              "split": split, **adapter.header(env_cfg), "confidence": confidence, "bootstrap_reps": reps,
              "agents": [s.text for s in specs], **_where(runner)}
    return _write_report(results, specs, env_cfg, header, adapter, out_path, state=state,
                         bootstrap_seed=bootstrap_seed, plots=plots, echo=echo)


def _execute(tasks: Sequence[EpisodeTask], runner: Any, out_path: Path, progress: bool | None) -> tuple[list, dict]:
    """Clear ``out_path`` of an old run and run the tasks; returns the results and the run's state:
    ``wall`` [s], ``interrupted``, the ``failed`` episodes and the ``missing`` (not run) ones."""
    out_path.mkdir(parents=True, exist_ok=True)
    clear_old_run(out_path)
    started = time.perf_counter()
    results, interrupted = _run_tasks(tasks, sys.stderr.isatty() if progress is None else progress, runner)
    failed = list(runner.failed)
    return results, {"wall": time.perf_counter() - started, "interrupted": interrupted, "failed": failed,
                     "missing": missing_episodes(tasks, results, failed), "planned": len(tasks),
                     "workers_lost": getattr(runner, "lost_workers", 0)}


def _where(runner: Any) -> dict:
    """The header's ``backend`` and ``jobs`` (processes, or the Ray cluster's CPUs)."""
    return {"backend": runner.name, "jobs": runner.cpus}


def _write_report(results: Sequence, specs: Sequence[AgentSpec], env_cfg: dict, header: dict, adapter,
                  out_path: Path, *, state: Mapping[str, Any], bootstrap_seed: int, plots: bool, echo: bool) -> dict:
    """The statistics of the finished episodes and every artefact: ``episodes.csv``, ``summary.md``,
    ``summary.json`` and the adapter's plots; returns the JSON summary."""

    rows = [r.row for r in results]
    traces = {specs[r.index].group: r.trace for r in results if r.trace is not None}
    done_episodes = sorted({r.episode for r in results})
    confidence = header["confidence"]
    summary = summarise(rows, specs, done_episodes, confidence=confidence, reps=header["bootstrap_reps"],
                        seed=bootstrap_seed, metrics_spec=adapter.metrics, iqm_keys=adapter.iqm_metrics)
    task_stats = task_summary(rows, confidence)
    benchmark = None
    if adapter.env_id == ENV_IDS[0]:  # the score is this simulator's (docs/benchmark.md)
        add_scores(rows, {None: float(env_cfg["road"]["speed_limit_mph"])})
        benchmark = score_summary(rows, list(dict.fromkeys(s.group for s in specs)), [None], confidence=confidence,
                                  reps=header["bootstrap_reps"], seed=bootstrap_seed)
    if rows:
        report.write_csv(rows, out_path / "episodes.csv")
    markdown = report.run_state_lines(state) + report.summary_markdown(
        summary, header, adapter.metrics, adapter.tables, adapter.iqm_metrics, title=adapter.title(env_cfg),
        note=adapter.note, task_stats=task_stats)
    if benchmark is not None:
        markdown += "\n" + score_markdown(benchmark, confidence)
    (out_path / "summary.md").write_text(markdown, encoding="utf-8")
    data = {"config": {**header, "score_version": None if benchmark is None else benchmark["version"]},
            "env": env_cfg, "wall_time": state["wall"], "interrupted": state["interrupted"],
            "failed": state["failed"], "missing": state["missing"], "workers_lost": state["workers_lost"],
            "benchmark_score": benchmark,
            "episode_wall_time": {s.text: float(np.mean([r.wall for r in results if r.index == i]))
                                  for i, s in enumerate(specs) if any(r.index == i for r in results)},
            "groups": summary, "task": task_stats, "episodes": rows}
    (out_path / "summary.json").write_text(json.dumps(_clean(data), indent=2) + "\n", encoding="utf-8")
    if plots and rows:
        adapter.write_plots(summary, traces, env_cfg, out_path, confidence)
    if echo:
        print(markdown)
        print(f"{len(rows)} episodes in {state['wall']:.1f} s over {_workers(header)}; written to {out_path}/")
    return _clean(data)


# --- the scenario suite ---------------------------------------------------------------------------

SUITE_METRICS: dict[str, tuple[str, str]] = {
    "max_follower_brake": ("max follower braking [m/s²]", ".2f"),
}
"""Metrics a suite run reports besides the adapter's (key -> table label, format)."""

SUITE_TABLES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("Safety", ("incidents", "collisions", "overrides", "min_ttc", "min_tiv")),
    ("Comfort", ("rms_jerk", "max_smoothed_accel", "max_smoothed_jerk", "max_accel", "max_jerk")),
    ("Courtesy", ("follower_hard_brakes", "max_follower_brake")),
)
"""The raw tables of a suite's summary, one row per scenario and agent: (heading, metric keys)."""


def suite_env_configs(bench: Mapping[str, Any], scenarios: Sequence, *, laps: int | None = None,
                      safety_filter: bool = True, env_sets: Iterable[str] = ()) -> dict[str, dict]:
    """The checked env config of every scenario (``envs.scenarios.Scenario``): the benchmark's env
    section, the scenario's config over it, then the options and ``--env-config`` (over every
    scenario alike); one env per scenario is built and reset to check it. A scenario without a
    traffic key gets ``configs/env.yaml``'s, not the benchmark's ``traffic``."""

    adapter = adapter_for(ENV_IDS[0])
    base = resolve_benchmark(bench)
    out = {}
    for scenario in scenarios:
        given = dict(base, env=overlay(base["env"], scenario.config), traffic=None)
        try:
            out[scenario.name] = adapter.benchmark_config(given, laps=laps, safety_filter=safety_filter,
                                                          env_sets=env_sets)
        except ConfigError as err:
            raise ConfigError(f"scenario {scenario.name!r}: {err}") from None
    return out


def _group_of_kind(specs: Sequence[AgentSpec], kind: str) -> str | None:
    """The group that stands for a driver kind: the one named so, else the first of that kind."""
    groups = [s.group for s in specs]
    if kind in groups:
        return kind
    return next((s.group for s in specs if s.kind == kind), None)


def evaluate_suite(specs: Sequence[AgentSpec], scenarios: Sequence, env_cfgs: Mapping[str, dict], *, episodes: int,
                   seed: int, out: str | os.PathLike, jobs: int | None = None, confidence: float = 0.95,
                   reps: int = 2000, bootstrap_seed: int = 0, progress: bool | None = None, plots: bool = True,
                   echo: bool = True, suite: str = "all", min_gap: float = 1.0, backend: Any = "local", address: str | None = None, retries: int = TASK_RETRIES,
                   episode_timeout: float | None = EPISODE_TIMEOUT, protocol: Mapping[str, Any] | None = None) -> dict:
    """Run every scenario (``envs.scenarios.Scenario``, configs from :func:`suite_env_configs`)
    for every agent on the same seeds (episode i: ``seed + i`` in every scenario), in one pool
    with one progress bar, and write one summary into ``out``; returns the JSON summary.

    ``episodes.csv`` holds every episode with its ``scenario`` first; ``summary.md`` / ``.json``
    the per-scenario means, the normalised scores (``training.evaluation.scores``) and the raw
    safety, comfort and courtesy tables; ``suite_speed.png`` and ``normalised_scores.png`` the plots.
    ``min_gap`` [mph]: the least reference gain over IDM for a scenario to enter the suite's IQM.
    ``backend``, ``address``, ``retries``, ``episode_timeout``: where the episodes run and how a
    failing one is handled (:func:`episode_backend`).
    ``protocol``: the suite's ``version``, the seed ``split`` and the drivers' ``population`` the
    run used, for the header.
    """

    episodes = BENCHMARK_SCHEMA["episodes"].parse(episodes, "--episodes")
    jobs = BENCHMARK_SCHEMA["jobs"].parse(jobs, "--jobs")
    out_path = check_folder(out, "--out")
    adapter = adapter_for(ENV_IDS[0])
    # episode-major order: an interrupted run keeps every scenario about equally far
    tasks = [EpisodeTask(i, s, e, seed + e, env_cfgs[sc.name], False, adapter.env_id, sc.name)
             for e in range(episodes) for sc in scenarios for i, s in enumerate(specs)]
    runner = episode_backend(backend, address, retries, episode_timeout, min(jobs or os.cpu_count() or 1, len(tasks)))
    for scenario in scenarios:
        _check_agents(specs, env_cfgs[scenario.name], adapter)
    results, state = _execute(tasks, runner, out_path, progress)
    order = {sc.name: k for k, sc in enumerate(scenarios)}
    results.sort(key=lambda r: (order[r.row["scenario"]], r.index, r.episode))
    header = {"env_id": adapter.env_id, "suite": suite, "suite_version": (protocol or {}).get("version", 0),
              "scenarios": {sc.name: {"version": sc.version, "env_id": sc.env_id, "description": sc.description}
                            for sc in scenarios},
              "episodes": episodes, "seeds": [seed + e for e in range(episodes)],
              "split": (protocol or {}).get("split"), "population": (protocol or {}).get("population", "train"),
              "confidence": confidence,
              "bootstrap_reps": reps, "min_gap_mph": min_gap, "agents": [s.text for s in specs],
              **_where(runner)}
    return _write_suite_report(results, specs, scenarios, env_cfgs, header, adapter, out_path, state=state,
                               bootstrap_seed=bootstrap_seed, plots=plots, echo=echo)


def _write_suite_report(results: Sequence, specs: Sequence[AgentSpec], scenarios: Sequence,
                        env_cfgs: Mapping[str, dict], header: dict, adapter, out_path: Path, *,
                        state: Mapping[str, Any], bootstrap_seed: int, plots: bool, echo: bool) -> dict:
    """Per-scenario statistics, the normalised scores and every file of a suite run."""

    rows = [r.row for r in results]
    metrics = {**adapter.metrics, **SUITE_METRICS}
    confidence, reps = header["confidence"], header["bootstrap_reps"]
    per_scenario, task_stats = {}, {}
    for sc in scenarios:
        mine = [r for r in results if r.row["scenario"] == sc.name]
        per_scenario[sc.name] = summarise([r.row for r in mine], specs, sorted({r.episode for r in mine}),
                                          metrics_spec=metrics, iqm_keys=("mean_speed_mph",), confidence=confidence,
                                          reps=reps, seed=bootstrap_seed)
        task_stats[sc.name] = task_summary([r.row for r in mine], confidence)
    task_stats = {name: stats for name, stats in task_stats.items() if stats}   # the scenarios with a task
    groups = list(dict.fromkeys(s.group for s in specs))
    add_scores(rows, {sc.name: float(env_cfgs[sc.name]["road"]["speed_limit_mph"]) for sc in scenarios})
    benchmark = score_summary(rows, groups, [sc.name for sc in scenarios], confidence=confidence, reps=reps,
                              seed=bootstrap_seed)
    scores = suite_scores(rows, [sc.name for sc in scenarios], groups, low=_group_of_kind(specs, LOW) or LOW,
                          high=_group_of_kind(specs, HIGH) or HIGH, min_gap=header["min_gap_mph"], reps=reps,
                          confidence=confidence,
                          seed=bootstrap_seed)
    if rows:
        report.write_csv(rows, out_path / "episodes.csv")
    markdown = report.run_state_lines(state) + report.suite_markdown(per_scenario, scores, header, metrics, SUITE_TABLES,
                                     safety_filter=all(c["safety_filter"] for c in env_cfgs.values()),
                                     laps=sorted({c["laps"] for c in env_cfgs.values()}), task_stats=task_stats)
    markdown += "\n" + score_markdown(benchmark, confidence)
    (out_path / "summary.md").write_text(markdown, encoding="utf-8")
    data = {"config": {**header, "score_version": benchmark["version"]},
            "env": {sc.name: env_cfgs[sc.name] for sc in scenarios}, "wall_time": state["wall"],
            "interrupted": state["interrupted"], "failed": state["failed"], "missing": state["missing"],
            "workers_lost": state["workers_lost"], "scenarios": per_scenario, "scores": scores,
            "benchmark_score": benchmark, "task": task_stats, "episodes": rows}
    (out_path / "summary.json").write_text(json.dumps(_clean(data), indent=2) + "\n", encoding="utf-8")
    if plots and rows:
        report.plot_suite_bars(per_scenario, "mean_speed_mph", "mean speed [mph]", out_path / "suite_speed.png",
                               confidence=confidence)
        report.plot_score_profile(scores, groups, out_path / "normalised_scores.png", confidence=confidence)
    if echo:
        print(markdown)
        print(f"{len(rows)} episodes over {len(scenarios)} scenarios in {state['wall']:.1f} s over {_workers(header)}; "
              f"written to {out_path}/")
    return _clean(data)
