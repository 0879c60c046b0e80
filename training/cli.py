"""The ``highway-loop`` command line: drive a lap, train a policy, evaluate drivers.

``highway-loop drive --agent idm --seed 0 --traffic medium`` drives laps of the loop and prints
what was measured on the executed trace (training/evaluation/rollout.py and judge.py): distance,
time, mean speed, incidents, worst acceleration and jerk (``--agent ppo --model runs/a/best.zip``
drives a trained policy; ``--video lap.gif`` or ``lap.mp4`` films it). ``highway-loop train --algo
ppo|maskable_ppo`` trains into a run folder (training/train.py); ``highway-loop evaluate --agents
fsm idm ppo=runs/a/best.zip`` benchmarks drivers on paired seeds (training/evaluation/evaluate.py,
with stats.py and report.py; ``--backend ray`` runs its episodes on Ray); ``highway-loop sweep --config
configs/sweep.yaml`` runs a grid of training runs as Ray Tune trials and summarises them (training/sweep.py).
Both train and evaluate take ``--env highway-v0|highway-fast-v0`` to train and compare
on highway-env instead: each simulator is one adapter in training/bridges/ (highway_loop.py,
highway_env.py), chosen by ``adapter_for(env_id)``.

A refused argument, config value, map, model file or output path (``envs.config.ConfigError``) is
printed as one line and exits with status 2; any other exception keeps its traceback. Output
paths (``--out``, ``--video``) are checked before any work starts (training/outputs.py).

torch, ray and websockets load when a subcommand needs them (training, ``--backend ray``,
``serve``), so ``--help`` and the rule-based drivers never wait for them.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Sequence

import agents
from envs.config import ConfigError
from envs.scenarios import SPLITS, TRAINING_POPULATION, WHOLE_SUITE, load_suite, split_seeds
from training.bridges import ENV_IDS, adapter_for
from training.bridges.udacity_record import replay
from training.bridges.udacity_server import run_server
from training.checkpoints import latest_checkpoint
from training.drive import drive
from training.evaluation.evaluate import (BACKENDS, evaluate, evaluate_suite, load_benchmark, parse_agents,
                                          resolve_env, suite_env_configs, traffic_presets)
from training.evaluation.results_page import add_report_command
from training.evaluation.tasks import EPISODE_TIMEOUT, TASK_RETRIES
from training.outputs import check_folder
from training.sweep import load_sweep, run_sweep
from training.train import ALGOS, TrainingStopped, check_checkpoints_kept, resolve_config, resume, train


def _whole_number(minimum: int):
    """An argparse type: a whole number >= ``minimum``, with a message naming the problem."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value
    return parse


_positive_int = _whole_number(1)
_count = _whole_number(0)


def _seconds(text: str) -> float:
    """An argparse type: a time in seconds, > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {text}")
    return value


class Terminated(KeyboardInterrupt):
    """SIGTERM (what ``timeout``, CI and schedulers send), handled as Ctrl-C is: what finished is kept."""


_TERMINATED = False


def _on_sigterm(signum: int, frame) -> None:
    global _TERMINATED
    _TERMINATED = True
    raise Terminated()


def _add_progress_flags(parser: argparse.ArgumentParser) -> None:
    bar = parser.add_mutually_exclusive_group()
    bar.add_argument("--progress", dest="progress", action="store_true", default=None, help="show a progress bar")
    bar.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:

    parser = argparse.ArgumentParser(prog="highway-loop", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    drive = sub.add_parser("drive", help="drive laps with one driver and print the measured statistics")
    drive.add_argument("--agent", default="idm", choices=agents.available(),
                       help=f"the driver ({' and '.join(agents.MODEL_AGENTS)} take --model)")
    drive.add_argument("--model", default=None, metavar="PATH.zip",
                       help="the model file of --agent ppo or maskable_ppo (saved by highway-loop train)")
    drive.add_argument("--seed", type=_count, default=0, help="episode seed (traffic placement and drivers)")
    drive.add_argument("--traffic", default="medium", help="traffic preset: light, medium or heavy")
    drive.add_argument("--vehicles", type=_count, default=None, help="number of other cars (overrides the preset)")
    drive.add_argument("--laps", type=_positive_int, default=1, help="laps to drive")
    drive.add_argument("--map", default="default", help="'default' or a Udacity-format map file")
    drive.add_argument("--no-safety-filter", action="store_true", help="run the behaviours unvetted")
    drive.add_argument("--video", default=None, metavar="FILE.gif|FILE.mp4",
                       help="write a top-down video of the drive (5 frames per simulated second); "
                            "the path is checked before driving")
    drive.set_defaults(func=_drive)
    _add_train(sub)
    _add_evaluate(sub)
    _add_sweep(sub)
    _add_serve(sub)
    add_report_command(sub)
    return parser


def _add_train(sub) -> None:

    train = sub.add_parser(
        "train", help="train PPO or MaskablePPO into a run folder",
        description="Train SB3 PPO (or sb3-contrib MaskablePPO with the env's action masks) on "
                    "HighwayLoop-v0. Defaults come from configs/ppo.yaml or configs/maskable_ppo.yaml; "
                    "every key and value is checked before training starts. Ctrl-C saves what it has. "
                    "With --env highway-v0 or highway-fast-v0: PPO on highway-env, with its own observation "
                    "and meta-actions, defaults from configs/ppo_highway_env.yaml, --env-config taking "
                    "highway-env config keys.")
    train.add_argument("--env", dest="env_id", choices=list(ENV_IDS), default=None,
                       help="the simulator (default: the --config file's, else HighwayLoop-v0)")
    train.add_argument("--algo", choices=list(ALGOS), default=None,
                       help="the algorithm (default: the --config file's, else ppo; only ppo on highway-env)")
    train.add_argument("--config", default=None, metavar="FILE",
                       help="a training config in place of configs/<algo>.yaml (e.g. a run's config.yaml)")
    train.add_argument("--timesteps", type=_positive_int, default=None, help="environment steps to train for")
    train.add_argument("--n-envs", type=_positive_int, default=None,
                       help="parallel envs (run as the config's training.vec_env when > 1: dummy, split, subproc "
                            "or thread)")
    train.add_argument("--seed", type=_count, default=None, help="seed of the policy and the training envs")
    train.add_argument("--eval-freq", type=_count, default=None, help="timesteps between evaluations (0: none)")
    train.add_argument("--eval-episodes", type=_positive_int, default=None, help="episodes per evaluation")
    train.add_argument("--checkpoint-freq", type=_count, default=None, help="timesteps between checkpoints (0: none)")
    train.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                       help="override a hyper-parameter or training key, e.g. --set learning_rate=1e-4 "
                            "--set policy_kwargs.net_arch=[64,64] (repeatable)")
    train.add_argument("--env-config", dest="env_sets", action="append", default=[], metavar="KEY=VALUE",
                       help="override an env config key, e.g. --env-config traffic=heavy, dotted for nested "
                            "keys: observation.type=kinematics (repeatable)")
    train.add_argument("--out", default=None, metavar="DIR", help="the run folder (default runs/ALGO-sSEED-TIME)")
    train.add_argument("--overwrite", action="store_true",
                       help="reuse a run folder that already holds files (never one with checkpoints: --resume it)")
    train.add_argument("--resume", default=None, metavar="RUN_DIR",
                       help="go on with the run in RUN_DIR from its last checkpoint (model, optimizer, replay buffer, "
                            "step count, learning curve, the envs' generators) to its training.timesteps, or "
                            "--timesteps; its config.yaml unless --config; says what it could not restore")
    _add_progress_flags(train)
    train.set_defaults(func=_train)


def _train(args: argparse.Namespace) -> int:

    config_file = args.config
    if args.resume is not None:
        for flag, given in (("--out", args.out is not None), ("--overwrite", args.overwrite)):
            if given:
                raise ConfigError(f"{flag}: --resume goes on in the run's own folder ({args.resume}); drop {flag}")
        latest_checkpoint(args.resume)  # a run folder with a checkpoint, before the config builds an env
        config_file = config_file or str(Path(args.resume) / "config.yaml")
    elif args.out is not None:
        check_folder(args.out, "--out")  # before the config is checked by building an env
        if args.overwrite:
            check_checkpoints_kept(args.out)
    cfg = resolve_config(args.algo, config_file, sets=args.sets, env_sets=args.env_sets,
                         training={"timesteps": args.timesteps, "n_envs": args.n_envs, "seed": args.seed,
                                   "eval_freq": args.eval_freq, "eval_episodes": args.eval_episodes,
                                   "checkpoint_freq": args.checkpoint_freq}, env_id=args.env_id)
    t = cfg["training"]
    adapter = adapter_for(cfg["env_id"])
    out = (args.resume or args.out
           or f"runs/{adapter.run_name(cfg['algo'])}-s{t['seed']}-{time.strftime('%Y%m%d-%H%M%S')}")
    try:
        if args.resume is not None:
            metrics = resume(args.resume, cfg, progress=args.progress)
        else:
            metrics = train(cfg, out, overwrite=args.overwrite, keep_checkpoints=True, progress=args.progress)
    except TrainingStopped as err:  # a lost env worker: the model is saved, the message says how to go on
        print(f"highway-loop train: error: {err}", file=sys.stderr)
        return 1
    best = metrics["best"]
    print(f"{'interrupted; ' if metrics['interrupted'] else ''}{metrics['timesteps']} timesteps in "
          f"{metrics['wall_time']:.1f} s ({metrics['steps_per_second']:.0f} steps/s without evaluation, "
          f"{t['n_envs']} env{'s' if t['n_envs'] > 1 else ''})")
    if best is not None:
        score = f"score {best['score']:.3f}, " if "score" in best else ""
        print(f"best evaluation at {best['timesteps']} timesteps: {score}{best['mean_speed_mph']:.2f} mph, "
              f"{best['incidents']:.2f} {adapter.incidents_name}/episode, "
              f"reward {best['reward']:{adapter.reward_format}} "
              f"({best['episodes']} episodes, seeds {t['eval_seed']}+)")
    im = metrics.get("imitation")
    if im is not None:
        fit = im["fits"][-1]
        print(f"warm start: {im['decisions']} decisions of {im['teacher']} ({im['episodes']} episodes) in "
              f"{im['seconds']:.0f} s; the cloned policy agreed on {fit['held_out_agreement']:.1%} of held-out "
              f"decisions with a choice, {fit['held_out_change_recall']:.1%} of the teacher's lane changes")
    extra = ", warm_start.zip, demonstrations.npz" if im is not None else ""
    print(f"run folder: {out}/ (config.yaml, model.zip, best.zip, metrics.json, learning_curve.png{extra})")
    return 130 if metrics["interrupted"] else 0


def _add_evaluate(sub) -> None:

    bench = load_benchmark()
    suite = load_suite()
    ev = sub.add_parser(
        "evaluate", help="benchmark drivers on the same seeds and write tables and plots",
        description="Drive every agent on episodes seeded seed+0, seed+1, ... (the same seeds for every agent), "
                    "judge each from its executed trace, and write episodes.csv, summary.md, summary.json and "
                    "plots to --out. Defaults from configs/benchmark.yaml. With --env highway-v0 or "
                    "highway-fast-v0 the drivers act on highway-env through the bridge (behaviours as "
                    "meta-actions) and ppo=PATH.zip models trained there act on it directly; --env-config "
                    "then takes highway-env config keys. With --suite [NAME] or --scenario NAME every scenario "
                    "of configs/scenarios.yaml is run on the same seeds and one summary is written, with a "
                    "scenario column in episodes.csv and normalised scores against idm and lookahead.")
    ev.add_argument("--env", dest="env_id", choices=list(ENV_IDS), default=ENV_IDS[0],
                    help=f"the simulator (default {ENV_IDS[0]})")
    ev.add_argument("--agents", nargs="+", default=list(bench.get("agents", ["idm"])), metavar="AGENT",
                    help="names from agents.available(), ppo=PATH.zip, maskable_ppo=PATH.zip, or your own driver "
                         "as MODULE:FACTORY[:LABEL] (FACTORY() imported from MODULE on PYTHONPATH, see "
                         "docs/drivers.md); KIND:LABEL names "
                         "the row; several models of one kind (or label) form one group with an IQM over runs "
                         f"(default: {' '.join(bench.get('agents', ['idm']))})")
    ev.add_argument("--episodes", type=_positive_int, default=int(bench.get("episodes", 10)),
                    help="episodes per agent (per model)")
    ev.add_argument("--traffic", choices=traffic_presets(), default=None,
                    help=f"traffic preset (default {bench.get('traffic', 'medium')}; HighwayLoop-v0 only)")
    ev.add_argument("--seed", type=_count, default=None,
                    help="base seed: episode i uses seed + i for every agent (default: the --split's first seed, "
                         f"else {int(bench.get('seed', 0))})")
    ev.add_argument("--population", default=None, metavar="NAME",
                    help="with --suite / --scenario: the drivers around the ego, 'train' (the scenarios' own, the "
                         f"default) or a population of configs/scenarios.yaml ({', '.join(suite.populations)})")
    ev.add_argument("--split", choices=list(SPLITS), default=None,
                    help="the scenarios' seed split to run (configs/scenarios.yaml splits; the reports use test): "
                         "the seeds start at its first unless --seed says where, and must all lie in it"),
    ev.add_argument("--laps", type=_positive_int, default=None, help="laps per episode (HighwayLoop-v0 only)")
    ev.add_argument("--out", default=None, metavar="DIR", help="output folder (default runs/eval-TIME)")
    ev.add_argument("--jobs", type=_positive_int, default=bench.get("jobs"),
                    help="episodes run in parallel (spawned processes; default: every core; --backend local)")
    ev.add_argument("--backend", choices=list(BACKENDS), default="local",
                    help="where the episodes run: local (a pool of --jobs processes, the default) or ray (one Ray "
                         "task each, on a local Ray instance or the cluster at --address; needs the ray extra)")
    ev.add_argument("--address", default=None, metavar="ADDR",
                    help="--backend ray: the Ray cluster to join (auto, or the HOST:PORT of `ray start --head`); "
                         "default: a local Ray instance on every core")
    ev.add_argument("--retries", type=_count, default=TASK_RETRIES,
                    help=f"tries after the first for an episode that raises or whose worker dies (default "
                         f"{TASK_RETRIES}); one that still fails is listed in summary.json's failed by its seed, the "
                         "rest run on, and the exit status is 1")
    ev.add_argument("--episode-timeout", type=_seconds, default=EPISODE_TIMEOUT, metavar="SECONDS",
                    help=f"wall time an episode may take (default {EPISODE_TIMEOUT:g}); one past it is stopped and "
                         "reported as failed (not retried)")
    ev.add_argument("--no-safety-filter", action="store_true",
                    help="run the behaviours unvetted (HighwayLoop-v0 only)")
    ev.add_argument("--env-config", dest="env_sets", action="append", default=[], metavar="KEY=VALUE",
                    help="override an env config key, e.g. --env-config time_limit=60, or on highway-env "
                         "--env-config vehicles_density=1.5 (repeatable)")
    ev.add_argument("--suite", nargs="?", const=WHOLE_SUITE, default=None, metavar="NAME",
                    help="run the scenarios of configs/scenarios.yaml instead of one traffic preset: every one "
                         f"(--suite alone), or a named suite ({', '.join(suite.suites)}); each scenario sets its "
                         "own map, traffic and timing, --laps and --env-config apply to all (HighwayLoop-v0 only)")
    ev.add_argument("--scenario", dest="scenarios", action="append", default=[], metavar="NAME",
                    help=f"run one scenario of the suite (repeatable): {', '.join(suite.scenarios)}")
    ev.add_argument("--bootstrap-reps", type=_positive_int, default=int(bench.get("bootstrap_reps", 2000)),
                    help="stratified-bootstrap replicates for the IQM intervals")
    ev.add_argument("--no-plots", action="store_true", help="tables only")
    _add_progress_flags(ev)
    ev.set_defaults(func=_evaluate)


def _evaluate(args: argparse.Namespace) -> int:

    bench = load_benchmark()
    specs = parse_agents(args.agents, agents.available())
    out = check_folder(args.out or f"runs/eval-{time.strftime('%Y%m%d-%H%M%S')}", "--out")
    if args.backend == "ray" and args.jobs is not None:
        raise ConfigError("--jobs: the local backend's pool; --backend ray runs on every CPU of the Ray cluster")
    where = dict(backend=args.backend, address=args.address, retries=args.retries,
                 episode_timeout=args.episode_timeout)
    if threading.current_thread() is not threading.main_thread():
        return _evaluate_run(args, bench, specs, out, where)
    previous = signal.signal(signal.SIGTERM, _on_sigterm)   # from here on, SIGTERM keeps what finished
    try:
        return _evaluate_run(args, bench, specs, out, where)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _evaluate_run(args: argparse.Namespace, bench: dict, specs, out, where: dict) -> int:
    """``evaluate`` once its arguments are checked: one preset, or the suite."""
    if args.suite is not None or args.scenarios:
        return _evaluate_suite(args, bench, specs, out, where)
    if args.population is not None:
        raise ConfigError("--population: the populations are the scenarios'; give --suite or --scenario too")
    env_cfg = resolve_env(bench, traffic=args.traffic, laps=args.laps, safety_filter=not args.no_safety_filter,
                          env_sets=args.env_sets, env_id=args.env_id)
    seed = _split_seed(args, bench, [(None, suite_splits())])
    data = evaluate(specs, env_cfg, episodes=args.episodes, seed=seed, out=out, jobs=args.jobs, split=args.split,
                    confidence=float(bench.get("confidence", 0.95)), reps=args.bootstrap_reps,
                    bootstrap_seed=int(bench.get("bootstrap_seed", 0)), progress=args.progress,
                    plots=not args.no_plots, env_id=args.env_id, **where)
    return _evaluate_status(data)


def suite_splits() -> dict:
    """The splits of HighwayLoop-v0 outside the scenarios: the suite file's own."""
    return load_suite().splits


def _split_seed(args: argparse.Namespace, bench: dict, splits: list) -> int:
    """The base seed of an evaluation: --seed, or the --split's first seed; with --split every
    episode's seed must lie in the split of every scenario run (ConfigError naming it)."""

    if args.split is None:
        return int(bench.get("seed", 0)) if args.seed is None else args.seed
    seeds = []
    for scenario, scenario_splits in splits:
        where = f"--split {args.split}" + (f" on {scenario.name}" if scenario is not None else "")
        seeds.append(split_seeds(scenario_splits, args.split, args.episodes, args.seed, where=where)[0])
    if len(set(seeds)) > 1:
        raise ConfigError(f"--split {args.split}: the scenarios' {args.split} splits begin at different seeds "
                          f"({', '.join(map(str, sorted(set(seeds))))}); give --seed to pair their episodes")
    return seeds[0]


def _evaluate_status(data: dict) -> int:
    """The exit status of an evaluation: 130 when Ctrl-C stopped it (143 for SIGTERM), 1 when an
    episode failed."""
    if data["interrupted"]:
        return 143 if _TERMINATED else 130
    return 1 if data["failed"] else 0


def _evaluate_suite(args: argparse.Namespace, bench: dict, specs, out, where: dict) -> int:
    """``evaluate --suite [NAME]`` / ``--scenario NAME``: the scenarios instead of one preset."""
    if args.suite is not None and args.scenarios:
        raise ConfigError("--suite and --scenario: give one (a suite, or the scenarios to run)")
    option = "--suite" if args.suite is not None else "--scenario"
    if args.env_id != ENV_IDS[0]:
        raise ConfigError(f"{option}: the scenarios are {ENV_IDS[0]}'s; drop --env {args.env_id}")
    if args.traffic is not None:
        raise ConfigError(f"--traffic: every scenario sets its own traffic with {option}; to change it in all of "
                          "them use --env-config traffic.KEY=VALUE")
    suite = load_suite()
    scenarios = [suite.population(sc, args.population) for sc in suite.select(args.suite, args.scenarios)]
    env_cfgs = suite_env_configs(bench, scenarios, laps=args.laps, safety_filter=not args.no_safety_filter,
                                 env_sets=args.env_sets)
    seed = _split_seed(args, bench, [(sc, sc.splits) for sc in scenarios])
    data = evaluate_suite(specs, scenarios, env_cfgs, episodes=args.episodes, seed=seed, out=out, jobs=args.jobs,
                          protocol={"split": args.split, "population": args.population or TRAINING_POPULATION,
                                    "version": suite.version},
                          confidence=float(bench.get("confidence", 0.95)), reps=args.bootstrap_reps,
                          bootstrap_seed=int(bench.get("bootstrap_seed", 0)), progress=args.progress,
                          plots=not args.no_plots, suite=args.suite or "+".join(args.scenarios),
                          min_gap=suite.min_gap_mph, **where)
    return _evaluate_status(data)


def _add_sweep(sub) -> None:
    sweep = sub.add_parser(
        "sweep", help="training runs over a grid as Ray Tune trials, each evaluated; one summary",
        description="Run every combination of the sweep config's grid (algorithm x seed x training scenario x env "
                    "and hyper-parameter values) as a Ray Tune trial: a highway-loop train run into --out/runs/TRIAL, "
                    "then an evaluation of its model on the evaluation scenarios into --out/evals/TRIAL; then "
                    "summary.md/.csv/.json with the IQM over seeds and stratified-bootstrap intervals. The config "
                    "and every trial's training config are checked first. Running the same command again resumes. "
                    "Needs the ray extra (pip install -e \".[ray]\"). See training/sweep.py.")
    sweep.add_argument("--config", default=None, metavar="FILE",
                       help="the sweep config, merged over configs/sweep.yaml (default: configs/sweep.yaml itself)")
    sweep.add_argument("--address", default=None, metavar="ADDR",
                       help="the Ray cluster to join (auto, or the HOST:PORT of `ray start --head`); "
                            "default: a local Ray instance on every core")
    sweep.add_argument("--out", default=None, metavar="DIR",
                       help="the sweep folder (default runs/sweep-NAME); the same folder again resumes")
    sweep.set_defaults(func=_sweep)


def _sweep(args: argparse.Namespace) -> int:
    cfg = load_sweep(args.config)
    out = args.out or f"runs/sweep-{cfg['name']}"
    data = run_sweep(cfg, out, address=args.address)
    print((check_folder(out, "--out") / "summary.md").read_text(encoding="utf-8"))
    if data["interrupted"]:
        print(f"highway-loop sweep: interrupted; run the same command again to resume ({out}/)", file=sys.stderr)
        return 130
    if data["missing"]:
        print(f"highway-loop sweep: no result for {', '.join(data['missing'])} (see {out}/tune/)", file=sys.stderr)
        return 1
    print(f"highway-loop sweep: {len(data['trials'])} trials; written to {out}/")
    return 0


def _add_serve(sub) -> None:
    serve = sub.add_parser(
        "serve", help="drive the Udacity term-3 simulator (a websocket server on port 4567)",
        description="Listen for the Udacity term-3 Path Planning simulator (a plain websocket, any path) and drive its "
                    "car with a driver through the env's executor and safety filter: every telemetry is answered "
                    "with the previous path plus new points. Start it, then the simulator's Project 1 scene. "
                    "Ctrl-C stops it and prints what it did. See training/bridges/udacity_server.py.")
    serve.add_argument("--agent", default="fsm", metavar="DRIVER",
                       help="fsm, mobil, idm, random, ppo=PATH.zip or maskable_ppo=PATH.zip (default fsm)")
    serve.add_argument("--map", required=True, metavar="FILE",
                       help="the simulator's map, Udacity format (CarND-Path-Planning-Project's data/highway_map.csv)")
    serve.add_argument("--host", default="127.0.0.1", help="address to listen on (the simulator dials 127.0.0.1)")
    serve.add_argument("--port", type=_whole_number(0), default=4567, help="port (the simulator's is 4567)")
    serve.add_argument("--decision-period", type=float, default=None, metavar="S",
                       help="s between the driver's decisions, a multiple of 0.02 (default configs/env.yaml's, 1.0)")
    serve.add_argument("--watchdog", type=float, default=0.5, metavar="S",
                       help="s without a telemetry after which manual is sent again (default 0.5)")
    serve.add_argument("--log", default=None, metavar="FILE", help="write one JSON line per telemetry answered")
    serve.add_argument("--record", default=None, metavar="FILE",
                       help="write every telemetry and the reply to it, for highway-loop replay FILE")
    serve.set_defaults(func=_serve)
    replay = sub.add_parser(
        "replay", help="judge a drive recorded by serve --record again, as the simulator would",
        description="Read a serve --record file and print what the Udacity simulator would have judged of the drive "
                    "(speed, smoothed acceleration and jerk, lanes in its own frame, the collisions it saw coming), "
                    "the same verdict serve logs live.")
    replay.add_argument("record", metavar="FILE", help="a file written by highway-loop serve --record")
    replay.add_argument("--map", default=None, metavar="FILE", help="the map, if not the one the record names")
    replay.set_defaults(func=_replay)


def _serve(args: argparse.Namespace) -> int:

    return run_server(args.map, args.agent, host=args.host, port=args.port, decision_period=args.decision_period,
                      watchdog=args.watchdog, log=args.log, record=args.record)


def _replay(args: argparse.Namespace) -> int:

    verdict = replay(args.record, args.map)
    print(verdict.line())
    return 0


def _drive(args: argparse.Namespace) -> int:

    return drive(args)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as err:  # refused input: a message naming it, not a traceback
        parser.exit(2, f"highway-loop {args.command}: error: {err}\n")
    except KeyboardInterrupt as err:  # Ctrl-C (or SIGTERM) before anything was measured or saved
        parser.exit(143 if isinstance(err, Terminated) else 130, f"highway-loop {args.command}: interrupted\n")


if __name__ == "__main__":
    sys.exit(main())
