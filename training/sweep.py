"""Training sweeps on Ray Tune: a grid of ``highway-loop train`` runs, each evaluated, one summary.

``highway-loop sweep --config configs/sweep.yaml [--address ADDR] [--out DIR]`` reads the sweep
config (``configs/sweep.yaml``: the grid of algorithms × seeds × training scenarios × env and
hyper-parameter values, the training keys of every trial, the evaluation), checks it and every
trial's training config (:func:`plan_sweep`) before anything starts, then runs each trial as a
Ray Tune trial (:func:`run_trial`): an ordinary :func:`training.train.train` run into its run
folder, then :func:`training.evaluation.evaluate.evaluate_suite` of its model on the evaluation
scenarios. The folder ``--out`` (default ``runs/sweep-NAME``):

=========================  ======================================================================
``sweep.json``             the resolved sweep config and every trial (its training config, the
                           ``highway-loop train`` command that gives the same config; add ``--out``):
                           what a resume must match
``runs/TRIAL/``            each trial's run folder (``config.yaml``, ``model.zip``, ``best.zip``,
                           ``metrics.json``...), as ``highway-loop train --out`` writes it
``evals/TRIAL/``           its evaluation, as ``highway-loop evaluate --scenario ... --out`` writes it
``tune/NAME/``             Ray Tune's experiment state
``summary.md``             per configuration (everything but the seed): the IQM over seeds ×
                           evaluation scenarios of the model's mean speed, incidents and (when
                           ``lookahead`` is evaluated) normalised score, with stratified-bootstrap
                           intervals (``training.evaluation.stats``), and the per-trial table
``summary.csv``            one row per trial and evaluation scenario
``summary.json``           the same for machines
=========================  ======================================================================

Resuming: the same command again. A sweep folder whose ``sweep.json`` matches is resumed with
``Tuner.restore`` (the unfinished and the failed trials run again); a trial whose run folder holds
a finished run is not trained again, one whose evaluation finished is not evaluated again. A
folder of another sweep config is refused. Ctrl-C stops the trials (Tune keeps its state) and
writes the summary of what finished.

On a cluster (``--address``), every node needs the project installed, and ``--out`` must be a
folder every node mounts at the same path (as Ray Tune's storage needs on several nodes).
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import math
import shlex
import shutil
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

import agents
from envs.config import ConfigError, Spec, choice, free, integer, load_yaml, mapping, number, numbers, resolve, text
from envs.scenarios import get_scenario, load_suite, overlay
from training.evaluation.evaluate import (MODEL_KINDS, check_factories, clean_json, evaluate_suite, load_benchmark,
                                          parse_agents, suite_env_configs)
from training.evaluation.ray_backend import connect, import_ray
from training.evaluation.stats import stratified_bootstrap_ci
from training.outputs import check_folder
from training.overrides import read_yaml_file
from training.train import ALGOS, resolve_config, train

MODEL_FILES = {"best": "best.zip", "last": "model.zip"}
SUMMARY_METRICS: dict[str, tuple[str, str]] = {
    "mean_speed_mph": ("mean speed [mph]", ".2f"),
    "incidents": ("incidents / episode", ".2f"),
    "score": ("normalised score", ".2f"),
}
"""What the summary aggregates per trial and evaluation scenario (key -> label, format); ``score``
only when the evaluation ran ``lookahead`` (the reference of ``training.evaluation.scores``)."""
MODEL_LABEL = "model"
"""The trained model's row in each trial's evaluation."""


# --- the sweep config ---------------------------------------------------------------------------

def _list_of(what: str, options: Sequence[Any] | None = None, null: bool = False):
    """A check: a non-empty list of ``what`` (one of ``options`` when given; None allowed with ``null``)."""
    def check(value: Any, cfg: Mapping[str, Any]) -> str | None:
        if not isinstance(value, list) or not value:
            return f"must be a non-empty list of {what}, got {value!r}"
        for item in value:
            if item is None and null:
                continue
            if options is not None and item not in options:
                return f"{item!r} is not one of {', '.join(map(str, options))}"
            if options is None and not (isinstance(item, str) and item):
                return f"must be a non-empty list of {what}, got {value!r}"
        if len(set(map(json.dumps, value))) < len(value):
            return f"lists a value twice: {value!r}"
        return None
    return check


def _axes(value: Mapping[str, Any], cfg: Mapping[str, Any]) -> str | None:
    """A grid section: every key a non-empty list of values (the trials' values of that key)."""
    for key, values in value.items():
        if not isinstance(values, list) or not values:
            return f"{key}: must be a non-empty list of the values to try, got {values!r}"
    return None


def _folder_name(value: str, cfg: Mapping[str, Any]) -> str | None:
    ok = value and all(c.isalnum() or c in "-_." for c in value) and not value.startswith(".")
    return None if ok else f"must be a folder name (letters, digits, - _ .), got {value!r}"


def _algorithms() -> list[str]:
    return list(ALGOS)


def _scenario_names() -> list[str]:
    return list(load_suite().scenarios)


SWEEP_SCHEMA: dict[str, Spec] = {
    "name": text(check=_folder_name),
    "grid.algo": free(check=lambda v, c: _list_of("algorithms", _algorithms())(v, c)),
    "grid.seed": numbers(item="int", ge=0, check=lambda v, c: None if len(set(v)) == len(v) else f"lists a seed twice: {v!r}"),
    "grid.scenario": free(check=lambda v, c: _list_of("scenario names", _scenario_names(), null=True)(v, c)),
    "grid.hyperparameters": mapping(check=_axes),
    "grid.env": mapping(check=_axes),
    "training": mapping(),            # each trial's is checked by training.train.resolve_config
    "hyperparameters": mapping(),
    "env": mapping(),
    "evaluation.scenarios": free(check=lambda v, c: _list_of("scenario names", _scenario_names())(v, c)),
    "evaluation.agents": free(check=_list_of("--agents entries")),
    "evaluation.episodes": integer(ge=1),
    "evaluation.seed": integer(ge=0),
    "evaluation.model": choice(*MODEL_FILES),
    "evaluation.laps": integer(ge=1, null=True),
    "evaluation.env": mapping(),
    "evaluation.confidence": number(gt=0, lt=1),
    "evaluation.bootstrap_reps": integer(ge=1),
    "resources.cpus_per_trial": number(gt=0, null=True),
    "resources.max_concurrent_trials": integer(ge=1, null=True),
    "resources.max_failures": integer(ge=0),
}
"""Every key of a sweep config (``configs/sweep.yaml``, whose comments give the units)."""


def resolve_sweep(overrides: Mapping[str, Any] | None = None) -> dict:
    """``configs/sweep.yaml`` with ``overrides`` merged in, every value checked; ConfigError
    naming the dotted ``sweep.*`` key."""
    return resolve(load_yaml("sweep.yaml"), overrides, SWEEP_SCHEMA, where="sweep")


def load_sweep(path: str | None = None) -> dict:
    """The sweep config file ``path`` (merged over ``configs/sweep.yaml``), checked; the shipped one without."""
    return resolve_sweep(None if path is None else read_yaml_file(path, "--config"))


# --- the trials ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class Trial:
    """One run of the sweep: its name (the run folder's), the configuration it belongs to (every
    grid value but the seed), the grid values, its resolved training config and the command."""

    name: str
    config: str
    values: dict
    cfg: dict
    command: str
    cpus: float


def _flat(tree: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """A nested env mapping as (dotted key, value) pairs (the ``--env-config`` form)."""
    out: list[tuple[str, Any]] = []
    for key, value in tree.items():
        if isinstance(value, Mapping) and value:
            out.extend(_flat(value, f"{prefix}{key}."))
        else:
            out.append((f"{prefix}{key}", value))
    return out


def _assignment(key: str, value: Any) -> str:
    """``KEY=VALUE`` as ``--set`` / ``--env-config`` read it back (the value as JSON, a YAML subset)."""
    return f"{key}={json.dumps(value)}"


def _trial_inputs(sweep: Mapping[str, Any], values: Mapping[str, Any]) -> tuple[list[str], list[str]]:
    """The ``--set`` and ``--env-config`` items of one grid point: the sweep's training keys and
    hyper-parameters, then the grid's; the scenario's env config, the sweep's env, the grid's."""
    sets = [_assignment(f"training.{k}", v) for k, v in sweep["training"].items()]
    hyper = {**sweep["hyperparameters"], **values["hyperparameters"]}
    sets += [_assignment(f"hyperparameters.{k}", v) for k, v in hyper.items()]
    env_sets: list[str] = []
    if values["scenario"] is not None:
        env_sets += [_assignment(k, v) for k, v in _flat(get_scenario(values["scenario"]).config)]
    env_sets += [_assignment(k, v) for k, v in _flat(sweep["env"])]
    env_sets += [_assignment(k, v) for k, v in values["env"].items()]
    return sets, env_sets


def _label(values: Mapping[str, Any]) -> str:
    """A configuration's name in the tables: ``ppo``, ``ppo scenario=heavy learning_rate=0.0001``."""
    parts = [values["algo"]]
    if values["scenario"] is not None:
        parts.append(f"scenario={values['scenario']}")
    parts += [f"{k}={json.dumps(v)}" for k, v in {**values["hyperparameters"], **values["env"]}.items()]
    return " ".join(parts)


def grid_points(sweep: Mapping[str, Any]) -> list[dict]:
    """Every combination of the grid, the seed varying fastest: ``algo``, ``scenario``, ``seed``,
    ``hyperparameters`` and ``env`` (dotted key -> value) of each."""
    grid = sweep["grid"]
    hyper_keys, env_keys = list(grid["hyperparameters"]), list(grid["env"])
    points = []
    for algo, scenario, hyper, env, seed in itertools.product(
            grid["algo"], grid["scenario"], itertools.product(*grid["hyperparameters"].values()),
            itertools.product(*grid["env"].values()), grid["seed"]):
        points.append({"algo": algo, "scenario": scenario, "seed": seed,
                       "hyperparameters": dict(zip(hyper_keys, hyper, strict=True)), "env": dict(zip(env_keys, env, strict=True))})
    return points


def plan_trials(sweep: Mapping[str, Any]) -> list[Trial]:
    """Every trial of the grid with its training config resolved by
    :func:`training.train.resolve_config` (so checked: a bad hyper-parameter stops here, named
    with its trial); ConfigError naming the trial and the key."""
    trials, configs = [], {}
    for point in grid_points(sweep):
        label = _label(point)
        index = configs.setdefault(label, len(configs))
        name = f"{point['algo']}-c{index:02d}-s{point['seed']}"
        sets, env_sets = _trial_inputs(sweep, point)
        try:
            cfg = resolve_config(point["algo"], sets=sets, env_sets=env_sets, training={"seed": point["seed"]})
        except ConfigError as err:
            raise ConfigError(f"sweep trial {name} ({label}, seed {point['seed']}): {err}") from None
        command = " ".join(["highway-loop train", f"--algo {point['algo']}", f"--seed {point['seed']}",
                            *(f"--set {shlex.quote(s)}" for s in sets),
                            *(f"--env-config {shlex.quote(s)}" for s in env_sets)])   # --out: its run folder
        cpus = sweep["resources"]["cpus_per_trial"] or cfg["training"]["n_envs"]
        trials.append(Trial(name=name, config=label, values=point, cfg=cfg, command=command, cpus=float(cpus)))
    return trials


@dataclass(frozen=True)
class Plan:
    """A checked sweep: its config, its trials, the evaluation's agents and env configs, and where
    everything is written (absolute paths: Tune runs each trial in a folder of its own)."""

    sweep: dict
    trials: dict[str, Trial]
    eval_agents: list[str]
    eval_envs: dict[str, dict]
    out: str

    def run_dir(self, name: str) -> Path:
        return Path(self.out) / "runs" / name

    def eval_dir(self, name: str) -> Path:
        return Path(self.out) / "evals" / name

    def record(self) -> dict:
        """What ``sweep.json`` holds, and a resume must find unchanged."""
        return {"sweep": self.sweep, "trials": [asdict(t) for t in self.trials.values()],
                "evaluation_env": self.eval_envs}

    def fingerprint(self) -> str:
        return hashlib.sha256(json.dumps(self.record(), sort_keys=True).encode()).hexdigest()


def plan_sweep(sweep: Mapping[str, Any], out: str | Path) -> Plan:
    """The checked plan of ``sweep`` (from :func:`resolve_sweep`) into the folder ``out``: every
    trial's training config, the evaluation's drivers and each evaluation scenario's env config
    (one env built for each); ConfigError naming the key before anything runs."""
    out_path = check_folder(out, "--out").resolve()
    ev = sweep["evaluation"]
    try:   # a driver of the user's own (MODULE:FACTORY) is built once here
        check_factories(parse_agents([*ev["agents"], f"ppo:{MODEL_LABEL}=MODEL.zip"], agents.available()))
    except ConfigError as err:
        raise ConfigError(f"sweep.evaluation.agents: {err}") from None
    bench = load_benchmark()
    scenarios = load_suite().select(scenarios=ev["scenarios"])
    try:
        env_cfgs = suite_env_configs({"env": overlay(bench["env"], ev["env"])}, scenarios, laps=ev["laps"])
    except ConfigError as err:
        raise ConfigError(f"sweep.evaluation.env: {err}") from None
    trials = plan_trials(sweep)
    return Plan(sweep=dict(sweep), trials={t.name: t for t in trials}, eval_agents=list(ev["agents"]),
                eval_envs=env_cfgs, out=str(out_path))


# --- one trial (in a Tune worker) -----------------------------------------------------------------

def run_complete(run_dir: Path, cfg: Mapping[str, Any]) -> bool:
    """Whether ``run_dir`` holds a run that finished: its metrics not interrupted, every timestep."""
    try:
        metrics = json.loads((run_dir / "metrics.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return (not metrics.get("interrupted", True) and metrics.get("timesteps", 0) >= cfg["training"]["timesteps"]
            and (run_dir / "best.zip").is_file() and (run_dir / "model.zip").is_file())


def evaluation_complete(eval_dir: Path) -> bool:
    """Whether ``eval_dir`` holds an evaluation that finished (no interrupt, no failed episode)."""
    try:
        data = json.loads((eval_dir / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return data.get("interrupted") is False and not data.get("failed")


def evaluate_trial(plan: Plan, trial: Trial) -> dict:
    """Evaluate the trial's model (``evaluation.model``) beside the evaluation's drivers on the
    evaluation scenarios, into its evaluation folder; returns the evaluation's JSON summary."""
    ev = plan.sweep["evaluation"]
    model = plan.run_dir(trial.name) / MODEL_FILES[ev["model"]]
    kind = trial.cfg["algo"] if trial.cfg["algo"] in MODEL_KINDS else "ppo"   # ppo= finds out the algorithm
    specs = parse_agents([*plan.eval_agents, f"{kind}:{MODEL_LABEL}={model}"], agents.available())
    suite = load_suite()
    eval_dir = plan.eval_dir(trial.name)
    shutil.rmtree(eval_dir, ignore_errors=True)
    return evaluate_suite(specs, suite.select(scenarios=ev["scenarios"]), plan.eval_envs, episodes=ev["episodes"],
                          seed=ev["seed"], out=eval_dir, jobs=max(1, int(trial.cpus)),
                          confidence=ev["confidence"], reps=ev["bootstrap_reps"], progress=False, echo=False,
                          suite="sweep", protocol={"version": suite.version}, min_gap=suite.min_gap_mph)


def run_trial(params: Mapping[str, Any], plan: Plan) -> None:
    """One Tune trial (``params["trial"]``: its name): :func:`train_and_evaluate`, then the
    model's means over the evaluation reported to Tune."""
    from ray import tune

    tune.report(train_and_evaluate(plan, plan.trials[params["trial"]]))


def train_and_evaluate(plan: Plan, trial: Trial) -> dict:
    """Train the trial (unless its run folder holds a finished run), evaluate it (unless its
    evaluation finished); the model's means over the evaluation scenarios."""
    run_dir, eval_dir = plan.run_dir(trial.name), plan.eval_dir(trial.name)
    if not run_complete(run_dir, trial.cfg):
        shutil.rmtree(eval_dir, ignore_errors=True)   # an evaluation of an older model
        metrics = train(trial.cfg, run_dir, overwrite=True, progress=False)
        if metrics["interrupted"]:
            raise RuntimeError(f"trial {trial.name}: the training was interrupted at {metrics['timesteps']} timesteps")
    if not evaluation_complete(eval_dir):
        evaluate_trial(plan, trial)
    rows = trial_rows(plan, trial)
    return {key: float(np.nanmean([r[key] for r in rows])) for key in SUMMARY_METRICS if rows and key in rows[0]}


# --- the summary ----------------------------------------------------------------------------------

def trial_rows(plan: Plan, trial: Trial) -> list[dict]:
    """The trial's model per evaluation scenario: the means of its episodes (and its normalised
    score when the evaluation had a lookahead reference); [] when its evaluation is missing."""
    try:
        data = json.loads((plan.eval_dir(trial.name) / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    rows = []
    for scenario in plan.sweep["evaluation"]["scenarios"]:
        mine = [e for e in data["episodes"] if e.get("scenario") == scenario and e["agent"] == MODEL_LABEL]
        if not mine:
            continue
        row = {"trial": trial.name, "config": trial.config, "seed": trial.values["seed"], "scenario": scenario,
               "episodes": len(mine)}
        for key in ("mean_speed_mph", "incidents"):
            values = [float(e[key]) for e in mine if e.get(key) is not None]
            row[key] = float(np.mean(values)) if values else math.nan
        scores = data["scores"]["scenarios"].get(scenario, {})
        if scores.get("reference_kind") == "lookahead" and MODEL_LABEL in scores.get("scores", {}):
            row["score"] = scores["scores"][MODEL_LABEL]["score"]
        rows.append(row)
    return rows


def aggregate(rows: Sequence[dict], scenarios: Sequence[str], *, reps: int, confidence: float,
              seed: int = 0) -> dict[str, dict]:
    """Per configuration and metric: the IQM over its (seeds × scenarios) matrix with the
    stratified-bootstrap interval (seeds resampled within each scenario), over the seeds that have
    every scenario; the seeds counted."""
    out: dict[str, dict] = {}
    for config in dict.fromkeys(r["config"] for r in rows):
        mine = [r for r in rows if r["config"] == config]
        seeds = sorted({r["seed"] for r in mine})
        entry: dict[str, Any] = {"seeds": seeds, "metrics": {}}
        for key in SUMMARY_METRICS:
            cell = {(r["seed"], r["scenario"]): r.get(key, math.nan) for r in mine}
            matrix = np.array([[cell.get((s, sc), math.nan) for sc in scenarios] for s in seeds], dtype=float)
            matrix = matrix[np.isfinite(matrix).all(axis=1)] if matrix.size else matrix
            if not matrix.size:
                continue
            point, low, high = stratified_bootstrap_ci(matrix, reps=reps, confidence=confidence, seed=seed)
            entry["metrics"][key] = {"iqm": point, "ci_low": low, "ci_high": high, "runs": int(matrix.shape[0]),
                                     "tasks": int(matrix.shape[1])}
        out[config] = entry
    return out


def summary_markdown(groups: Mapping[str, dict], rows: Sequence[dict], plan: Plan, failed: Sequence[str]) -> str:
    """The sweep's tables: the IQM per configuration, then the mean per trial and scenario."""
    ev = plan.sweep["evaluation"]
    conf = round(100 * ev["confidence"])
    keys = [k for k in SUMMARY_METRICS if any(k in g["metrics"] for g in groups.values())]
    lines = [f"# highway-loop sweep `{plan.sweep['name']}`: {len(plan.trials)} trials", "",
             f"Each model ({ev['model']}) evaluated on {', '.join(ev['scenarios'])}, {ev['episodes']} episodes per "
             f"scenario from seed {ev['seed']}. IQM over seeds × scenarios (one value per seed and scenario: the "
             f"mean of its episodes) [{conf} % stratified-bootstrap percentile interval, {ev['bootstrap_reps']} "
             "replicates, seeds resampled within each scenario].", "",
             "| configuration | seeds | " + " | ".join(SUMMARY_METRICS[k][0] for k in keys) + " |",
             "|:--|--:|" + "--:|" * len(keys)]
    for config, g in groups.items():
        cells = []
        for key in keys:
            m, fmt = g["metrics"].get(key), SUMMARY_METRICS[key][1]
            cells.append("-" if m is None else f"{m['iqm']:{fmt}} [{m['ci_low']:{fmt}}, {m['ci_high']:{fmt}}]")
        lines.append(f"| {config} | {len(g['seeds'])} | " + " | ".join(cells) + " |")
    lines += ["", "| trial | configuration | seed | scenario | " + " | ".join(SUMMARY_METRICS[k][0] for k in keys) + " |",
              "|:--|:--|--:|:--|" + "--:|" * len(keys)]
    for r in rows:
        cells = [f"{r[k]:{SUMMARY_METRICS[k][1]}}" if k in r else "-" for k in keys]
        lines.append(f"| {r['trial']} | {r['config']} | {r['seed']} | {r['scenario']} | " + " | ".join(cells) + " |")
    if failed:
        lines += ["", f"Trials without a result (failed or not run): {', '.join(failed)}."]
    return "\n".join(lines) + "\n"


def write_summary(plan: Plan, interrupted: bool = False) -> dict:
    """``summary.md``, ``summary.csv`` and ``summary.json`` from the trials' evaluation folders."""
    ev = plan.sweep["evaluation"]
    rows = [r for t in plan.trials.values() for r in trial_rows(plan, t)]
    done = {r["trial"] for r in rows}
    missing = [name for name in plan.trials if name not in done]
    groups = aggregate(rows, ev["scenarios"], reps=ev["bootstrap_reps"], confidence=ev["confidence"])
    out = Path(plan.out)
    (out / "summary.md").write_text(summary_markdown(groups, rows, plan, missing), encoding="utf-8")
    columns = ["trial", "config", "seed", "scenario", "episodes", *SUMMARY_METRICS]
    with open(out / "summary.csv", "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=columns, restval="")
        writer.writeheader()
        writer.writerows(rows)
    data = {"sweep": plan.sweep, "interrupted": interrupted, "missing": missing, "configurations": groups,
            "trials": {t.name: {"config": t.config, "values": t.values, "command": t.command,
                                "run": str(plan.run_dir(t.name)), "evaluation": str(plan.eval_dir(t.name))}
                       for t in plan.trials.values()},
            "rows": rows}
    (out / "summary.json").write_text(json.dumps(clean_json(data), indent=2) + "\n", encoding="utf-8")
    return clean_json(data)


# --- the sweep ------------------------------------------------------------------------------------

def _claim_folder(plan: Plan) -> bool:
    """Write ``sweep.json`` into a new sweep folder; True when the folder already holds this same
    sweep (a resume); ConfigError when it holds another one, or other files."""
    out = Path(plan.out)
    record = out / "sweep.json"
    if record.is_file():
        try:
            old = json.loads(record.read_text(encoding="utf-8")).get("fingerprint")
        except ValueError:
            old = None
        if old != plan.fingerprint():
            raise ConfigError(f"--out: {plan.out!r} holds another sweep (its sweep.json differs from this config); "
                              "pick a new --out, or run the config that made it to resume")
        return True
    if out.is_dir() and any(out.iterdir()):
        raise ConfigError(f"--out: {plan.out!r} already holds files and no sweep.json; pick a new folder")
    out.mkdir(parents=True, exist_ok=True)
    record.write_text(json.dumps({"fingerprint": plan.fingerprint(), **plan.record()}, indent=2) + "\n",
                      encoding="utf-8")
    return False


def trial_name(trial) -> str:
    """A Tune trial's name and folder: the sweep's name of it (``ppo-c00-s0``)."""
    return str(trial.config["trial"])


def _tuner(plan: Plan, resume: bool):
    """Ray Tune's Tuner over the plan's trials: a fresh one, or the stored one restored."""
    from ray import tune

    res = plan.sweep["resources"]
    trainable = tune.with_resources(tune.with_parameters(run_trial, plan=plan),
                                    lambda params: tune.PlacementGroupFactory(
                                        [{"CPU": plan.trials[params["trial"]].cpus}]))
    storage = Path(plan.out) / "tune"
    experiment = storage / plan.sweep["name"]
    if resume and tune.Tuner.can_restore(str(experiment)):
        return tune.Tuner.restore(str(experiment), trainable=trainable, resume_unfinished=True,
                                  restart_errored=True)
    return tune.Tuner(trainable, param_space={"trial": tune.grid_search(list(plan.trials))},
                      tune_config=tune.TuneConfig(max_concurrent_trials=res["max_concurrent_trials"],
                                                  trial_name_creator=trial_name, trial_dirname_creator=trial_name),
                      run_config=tune.RunConfig(name=plan.sweep["name"], storage_path=str(storage),
                                                failure_config=tune.FailureConfig(max_failures=res["max_failures"]),
                                                verbose=1))


def run_sweep(sweep: Mapping[str, Any], out: str | Path, *, address: str | None = None) -> dict:
    """Check the sweep, run its trials on Ray Tune (joining ``address``, else a local Ray instance
    on every core), write the summary; returns the JSON summary (``missing``: the trials without
    a result). ConfigError before anything runs for a bad config, ``--out`` or a missing Ray."""
    import_ray("sweep")
    plan = plan_sweep(sweep, out)
    resume = _claim_folder(plan)
    if resume:
        print(f"highway-loop sweep: resuming the sweep in {plan.out}/", file=sys.stderr)
    started = connect(address, "sweep")
    interrupted = False
    try:
        results = _tuner(plan, resume).fit()
        # Tune takes Ctrl-C itself: it stops the trials, keeps its state, and fit returns
        interrupted = results.num_terminated + results.num_errors < len(results)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if started:
            import ray
            ray.shutdown()
    return write_summary(plan, interrupted=interrupted)
