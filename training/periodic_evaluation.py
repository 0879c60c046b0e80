"""The periodic evaluation of a training run: the plan of its episodes (:func:`evaluation_plan`),
a policy driven on them (:func:`evaluate_model`, :func:`evaluate_saved`), and
:class:`Evaluations`, which drives each snapshot of the policy in a process of its own while the
training goes on.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import shutil
import signal
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from agents.ppo import PpoAgent
from envs.scenarios import get_scenario
from training.bridges import adapter_for
from training.processes import exit_with, limit_threads, subprocess_start_method


def evaluate_model(model, env_config: dict, seeds: Sequence[int], deterministic: bool, env_id: str) -> dict:
    """Drive the seeds with ``model`` (its native actions); the means its simulator's adapter
    measures: mean speed [mph], incidents, reward and more per episode."""
    return adapter_for(env_id).evaluate_policy(PpoAgent(model=model, deterministic=deterministic), env_config, seeds)


EvaluationPlan = list[tuple[str | None, dict, list[int]]]
"""The periodic evaluation's groups of episodes: (the scenario's name or None, env config, seeds)."""


def evaluation_plan(cfg: Mapping[str, Any]) -> EvaluationPlan:
    """The periodic evaluation's episodes: ``eval_seed + i`` for i < ``eval_episodes`` on the env
    section; with a mixture, episode i on its scenario i mod n (in the mixture's order, at
    density scale 1), so every scenario is evaluated when there are at least as many episodes."""
    t = cfg["training"]
    seeds = [t["eval_seed"] + i for i in range(t["eval_episodes"])]
    if not cfg.get("mixture"):
        return [(None, cfg["env"], seeds)]
    names = list(cfg["mixture"]["scenarios"])
    plan = []
    for k, name in enumerate(names):
        mine = seeds[k::len(names)]
        if mine:
            plan.append((name, get_scenario(name).env_config(cfg["env"]), mine))
    return plan


def merge_evaluations(parts: Sequence[tuple[str | None, dict]]) -> dict:
    """One evaluation of several groups of episodes: each number the mean over the episodes
    (groups weighted by their episode counts, None values left out), ``episodes`` their sum, and
    with named groups each group's own result under ``scenarios``."""
    if len(parts) == 1 and parts[0][0] is None:
        return parts[0][1]
    merged: dict[str, Any] = {}
    for key in parts[0][1]:
        if key == "episodes":
            continue
        pairs = [(r[key], r["episodes"]) for _, r in parts if isinstance(r.get(key), (int, float))]
        merged[key] = sum(v * n for v, n in pairs) / sum(n for _, n in pairs) if pairs else None
    merged["episodes"] = sum(r["episodes"] for _, r in parts)
    merged["scenarios"] = {name: r for name, r in parts}
    return merged


def evaluate_saved(path: str, plan: EvaluationPlan, deterministic: bool, env_id: str) -> tuple[dict, float]:
    """:func:`evaluate_model` of the policy saved at ``path`` on every group of the
    :func:`evaluation_plan`, merged (:func:`merge_evaluations`), and the seconds it took: the
    work of the evaluation process."""
    started = time.perf_counter()
    agent = PpoAgent(path, deterministic=deterministic)
    parts = [(name, adapter_for(env_id).evaluate_policy(agent, config, seeds)) for name, config, seeds in plan]
    return merge_evaluations(parts), time.perf_counter() - started


EVALUATION_NICENESS = 19
"""The evaluation process yields the cores to the training: it runs when the trainer's
processes wait (their gradient updates leave the env worker idle), instead of slowing them."""


def start_evaluation_process(trainer: int | None = None) -> None:
    """The evaluation process's set-up: Ctrl-C is the trainer's to handle; the lowest CPU
    priority (:data:`EVALUATION_NICENESS`); one thread; no torch.distributions checks (see
    :func:`distribution_checks_off`); gone with the process ``trainer`` (its pid) when given."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if trainer is not None:
        exit_with(trainer)
    if hasattr(os, "nice"):
        os.nice(EVALUATION_NICENESS)
    limit_threads()
    from torch.distributions import Distribution
    Distribution.set_default_validate_args(False)


BEST_BY = ("speed", "score")
"""What makes an evaluation the best (``training.best_by``): fewer incidents per episode, then a
higher mean speed; or a higher mean benchmark score (docs/benchmark.md: it weighs the task, and
an at-fault collision scores 0), then fewer incidents."""


def better(a: dict, b: dict | None, by: str = "speed") -> bool:
    """Whether evaluation ``a`` is better than ``b`` (None: no evaluation yet) by ``BEST_BY``'s rule ``by``."""
    if b is None:
        return True
    if by == "score":  # a best from before the score was recorded (a resumed older run) gives way
        return (-a["score"], a["incidents"]) < (-b.get("score", -math.inf), b["incidents"])
    return (a["incidents"], -a["mean_speed_mph"]) < (b["incidents"], -b["mean_speed_mph"])



class Evaluations:
    """The run's periodic evaluations, each of a snapshot of the policy saved when it falls due,
    driven in a separate process while the training goes on.

    The training waits only to save the snapshot, and when an evaluation falls due (or the run
    ends) while the last one still runs: ``Run.eval_time``. A snapshot measures what it would
    measure in the trainer's process; the training does not depend on it (an evaluation that
    samples the policy draws from its own process's torch generator, not the trainer's), so a
    seeded run learns the same policy with or without evaluations. A finished evaluation joins
    ``Run.history`` (in the order of timesteps) and goes to ``on_result``; its snapshot becomes
    ``best.zip`` when it is the best so far.
    """

    def __init__(self, run: Any, on_result: Callable[[dict], None]) -> None:
        t = run.cfg["training"]
        self.run, self.on_result = run, on_result
        self.seeds = [t["eval_seed"] + i for i in range(t["eval_episodes"])]
        self.deterministic = t["deterministic_eval"]
        self.best_by = t["best_by"]
        self.plan = evaluation_plan(run.cfg)
        self.last_submitted: int | None = None
        self._model: Any = None
        self._pending: tuple[int, Path, Any] | None = None   # timesteps, snapshot, future
        self._pool: Any = None
        self._folder = tempfile.TemporaryDirectory(prefix="highway-loop-eval-")

    def submit(self, model, timesteps: int) -> None:
        """Evaluate ``model`` as it is now (at ``timesteps``), once the last evaluation is done."""
        self.wait()
        started = time.perf_counter()
        snapshot = Path(self._folder.name) / f"policy_{timesteps}.zip"
        model.save(snapshot)
        if self._pool is None:
            self._pool = ProcessPoolExecutor(1, mp_context=mp.get_context(subprocess_start_method()),
                                             initializer=start_evaluation_process, initargs=(os.getpid(),))
        future = self._pool.submit(evaluate_saved, str(snapshot), self.plan, self.deterministic, self.run.env_id)
        self._model, self._pending, self.last_submitted = model, (timesteps, snapshot, future), timesteps
        self.run.eval_time += time.perf_counter() - started

    def poll(self) -> None:
        """Take in the evaluation that has finished, if any; never waits."""
        if self._pending is not None and self._pending[2].done():
            self._take_in()

    def wait(self) -> None:
        """Take in the running evaluation, waiting for it."""
        if self._pending is None:
            return
        started = time.perf_counter()
        self._pending[2].result()
        self.run.eval_time += time.perf_counter() - started
        self._take_in()

    def close(self, wait: bool) -> None:
        """Take in the running evaluation (``wait``) or drop it, and stop the process. A Ctrl-C
        that reached the process while it was starting (before it ignores Ctrl-C) ended it:
        its evaluation is dropped then, with a line saying so."""
        try:
            if wait:
                try:
                    self.wait()
                except BrokenProcessPool:
                    if not self.run.interrupted:
                        raise
                    print(f"highway-loop train: the evaluation at {self._pending[0]} timesteps was lost to the "
                          "interrupt", file=sys.stderr)
                    self._pending = None
        finally:
            if self._pool is not None:
                self._pool.shutdown(wait=wait, cancel_futures=True)
            self._folder.cleanup()

    def _take_in(self) -> None:
        timesteps, snapshot, future = self._pending
        self._pending = None
        result, seconds = future.result()
        self.run.eval_process_time += seconds
        res = {"timesteps": int(timesteps), "wall_time": time.perf_counter() - self.run.start, **result}
        self.run.history.append(res)
        if better(res, self.run.best, self.best_by):
            self.run.best = res
            shutil.copyfile(snapshot, self.run.out / "best.zip")
        snapshot.unlink()
        self.run.write_metrics(self._model.num_timesteps)
        self.on_result(res)


