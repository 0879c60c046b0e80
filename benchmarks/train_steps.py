"""Benchmark: PPO training throughput, ``highway-loop train`` against SB3 PPO on CartPole-v1, in one run.

    python benchmarks/train_steps.py [--steps 20000] [--n-envs 2] [--vec-envs split subproc thread dummy]
                                     [--set KEY=VALUE ...] [--env-config KEY=VALUE ...]

Trains, one after the other, each in a fresh process:

* ``highway-loop train``'s default job, built by ``training.train`` as the command line builds it
  (``configs/maskable_ppo.yaml``: MaskablePPO on HighwayLoop-v0, medium traffic, its periodic
  evaluation, checkpoints and TensorBoard logs), ``--steps`` timesteps on ``--n-envs`` envs, once
  per ``--vec-envs`` kind (``training.vec_env``: split between the trainer's process and a worker,
  worker processes, threads, or one after the other; default the config's);
* stable-baselines3's PPO on CartPole-v1 with the same hyper-parameters (n_steps, batch size,
  epochs, learning rate, policy network...), the same number of envs and steps, on the CPU, as
  SB3 builds it by default (``make_vec_env``: a DummyVecEnv), with torch at one thread as the
  trainer sets it (``--sb3-threads``: under load, torch's default of one thread per core makes
  each update several times slower, and the comparison a measure of the load).

CartPole's step costs microseconds, so SB3's run is the floor of what the learner itself costs:
``highway-loop ÷ SB3`` is the share of that throughput the project's training reaches (the
issue's target is 0.6). Per run the table splits the wall time into the gradient updates (from
the end of each rollout to the start of the next, timed by a callback), the time the training
waited for its periodic evaluation (``metrics.json``'s ``eval_wall_time``; the evaluations' own
time, ``eval_process_time``, is longer when they run beside the training) and the rest, which
is rollout collection (env steps, policy inference, action masks, the rollout buffer, the other
callbacks). The CPU time of the trainer's process and of the env workers per step, which the
machine's load inflates far less than the wall time, comes last. ``--set`` and ``--env-config``
change the config as on the ``highway-loop train`` command line (``--set vec_env=dummy``: the
envs in the trainer's process), e.g. for a quick check: ``--steps 64 --n-envs 1 --set n_steps=32
--set eval_episodes=1 --env-config time_limit=5``. Timings depend on the machine's load: the
load average before and after is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from typing import Any, Sequence

from stable_baselines3.common.callbacks import BaseCallback

from training.train import VEC_ENVS, policy_kwargs_for_sb3, resolve_config, train

PARTS = ("highway-loop", "sb3")
RESULT = "RESULT "
"""The prefix of a part's JSON line (``--only``)."""


def worker_cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux ``/proc``; 0 elsewhere)."""
    try:
        fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class UpdateClock(BaseCallback):
    """The wall time of the gradient updates: from the end of each rollout to the start of the
    next one (or the end of training); and the CPU time the trainer's process and the env
    workers (of a SubprocVecEnv or SplitVecEnv) spent in training, which the machine's load inflates far less
    than the wall time."""

    def __init__(self) -> None:
        super().__init__()
        self.updates = 0.0
        self.rollouts = 0
        self.vec_env = ""
        self.threads = 0
        self.trainer_cpu = 0.0
        self.workers_cpu = 0.0
        self._rollout_ended: float | None = None
        self._workers: list[int] = []

    def _on_training_start(self) -> None:
        import torch

        envs = self.training_env.unwrapped
        self.vec_env = type(envs).__name__
        self.threads = torch.get_num_threads()
        self._workers = [p.pid for p in getattr(envs, "processes", [])]
        self.trainer_cpu = -time.process_time()
        self.workers_cpu = -sum(map(worker_cpu_seconds, self._workers))

    def _on_rollout_start(self) -> None:
        if self._rollout_ended is not None:
            self.updates += time.perf_counter() - self._rollout_ended
            self._rollout_ended = None

    def _on_rollout_end(self) -> None:
        self.rollouts += 1
        self._rollout_ended = time.perf_counter()

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self._on_rollout_start()
        self.trainer_cpu += time.process_time()
        self.workers_cpu += sum(map(worker_cpu_seconds, self._workers))

    def measured(self) -> dict:
        return {"updates": self.updates, "vec_env": self.vec_env, "threads": self.threads,
                "trainer_cpu": self.trainer_cpu, "workers_cpu": self.workers_cpu}


def highway_loop_run(cfg: dict) -> dict:
    """``highway-loop train`` with the resolved config ``cfg``, into a temporary folder."""
    clock = UpdateClock()
    with tempfile.TemporaryDirectory(prefix="train_steps_") as out:
        metrics = train(cfg, os.path.join(out, "run"), progress=False, extra_callbacks=[clock])
    return {"label": f"highway-loop train: MaskablePPO, HighwayLoop-v0 {cfg['env']['traffic']}",
            "steps": metrics["timesteps"], "wall": metrics["wall_time"], "evaluation": metrics["eval_wall_time"],
            # a trainer that evaluates in its own process says how long that took there
            "evaluation_own": metrics.get("eval_process_time", metrics["eval_wall_time"]),
            **clock.measured()}


def sb3_cartpole_run(steps: int, n_envs: int, seed: int, hyperparameters: dict[str, Any]) -> dict:
    """SB3 PPO on CartPole-v1 with these hyper-parameters, as SB3 builds it by default."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    hp = dict(hyperparameters)
    if "policy_kwargs" in hp:
        hp["policy_kwargs"] = policy_kwargs_for_sb3(hp["policy_kwargs"])
    env = make_vec_env("CartPole-v1", n_envs=n_envs, seed=seed)
    model = PPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **hp)
    clock = UpdateClock()
    start = time.perf_counter()
    model.learn(total_timesteps=steps, callback=clock)
    wall = time.perf_counter() - start
    env.close()
    return {"label": "SB3 PPO, CartPole-v1", "steps": model.num_timesteps, "wall": wall, "evaluation": 0.0,
            "evaluation_own": 0.0,
            **clock.measured()}


def print_table(runs: Sequence[dict]) -> None:
    print("| run | vec env | torch threads | steps | wall [s] | steps/s | updates [s] | evaluation: waited [s] "
          "| evaluation share | evaluation: own time [s] | collection [s] | collection steps/s "
          "| trainer CPU [ms/step] | env workers CPU [ms/step] |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for run in runs:
        collection = max(run["wall"] - run["updates"] - run["evaluation"], 1e-9)
        per_step = 1000.0 / max(run["steps"], 1)
        print(f"| {run['label']} | {run['vec_env']} | {run['threads']} | {run['steps']:,} | {run['wall']:.1f} "
              f"| {run['steps'] / run['wall']:,.0f} | {run['updates']:.1f} | {run['evaluation']:.1f} "
              f"| {run['evaluation'] / run['wall']:.1%} | {run['evaluation_own']:.1f} | {collection:.1f} "
              f"| {run['steps'] / collection:,.0f} | {run['trainer_cpu'] * per_step:.2f} "
              f"| {run['workers_cpu'] * per_step:.2f} |")


def run_part(part: str, args: argparse.Namespace, vec_env: str | None = None) -> dict:
    """One run in a fresh process (neither run's torch threads or imports reach the other)."""
    sets = [*args.sets, *([f"vec_env={vec_env}"] if vec_env else [])]
    command = [sys.executable, os.path.abspath(__file__), "--only", part, "--steps", str(args.steps),
               *sum((["--set", s] for s in sets), []), *sum((["--env-config", s] for s in args.env_sets), [])]
    if args.n_envs is not None:
        command += ["--n-envs", str(args.n_envs)]
    command += ["--sb3-threads", str(args.sb3_threads)]
    proc = subprocess.run(command, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"train_steps.py: the {part} run failed:\n{proc.stderr}")
    return json.loads(proc.stdout.splitlines()[-1].removeprefix(RESULT))


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000, help="timesteps of each run (default 20000)")
    parser.add_argument("--n-envs", type=int, default=None, help="parallel envs (default: the config's, 2)")
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                        help="a hyper-parameter or training key, as on highway-loop train's command line")
    parser.add_argument("--env-config", dest="env_sets", action="append", default=[], metavar="KEY=VALUE",
                        help="an env key of highway-loop's run, as on highway-loop train's command line")
    parser.add_argument("--vec-envs", nargs="+", choices=VEC_ENVS, default=None, metavar="KIND",
                        help=f"highway-loop runs, one per vector env kind ({', '.join(VEC_ENVS)}; "
                             "default: the config's training.vec_env)")
    parser.add_argument("--sb3-threads", type=int, default=1,
                        help="torch threads of the SB3 run (default 1, as highway-loop's trainer sets; "
                             "0: torch's own default, one per core)")
    parser.add_argument("--only", choices=PARTS, default=None, help="run one part and print its result as JSON")
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    cfg = resolve_config("maskable_ppo", sets=args.sets, env_sets=args.env_sets,
                         training={"timesteps": args.steps, "n_envs": args.n_envs})
    t = cfg["training"]
    if args.only == "highway-loop":
        print(RESULT + json.dumps(highway_loop_run(cfg)))
        return
    if args.only == "sb3":
        if args.sb3_threads:
            import torch
            torch.set_num_threads(args.sb3_threads)
        print(RESULT + json.dumps(sb3_cartpole_run(args.steps, t["n_envs"], t["seed"], cfg["hyperparameters"])))
        return

    load_before = os.getloadavg()
    loops = [run_part("highway-loop", args, kind) for kind in (args.vec_envs or [None])]
    sb3 = run_part("sb3", args)
    load_after = os.getloadavg()
    hp = cfg["hyperparameters"]
    net = hp.get("policy_kwargs") or {}
    print(f"PPO training throughput: {args.steps:,} steps requested, {t['n_envs']} envs, cpu, {os.cpu_count()} cores; "
          f"1-minute load average {load_before[0]:.2f} before, {load_after[0]:.2f} after")
    print(f"hyper-parameters of both: n_steps {hp.get('n_steps')}, batch_size {hp.get('batch_size')}, "
          f"n_epochs {hp.get('n_epochs')}, net_arch {net.get('net_arch')}, {net.get('activation_fn')}; "
          f"highway-loop evaluates {t['eval_episodes']} episodes every {t['eval_freq']:,} steps\n")
    print_table([*loops, sb3])
    print()
    for loop in loops:
        ratio = (loop["steps"] / loop["wall"]) / (sb3["steps"] / sb3["wall"])
        without_eval = (loop["steps"] / max(loop["wall"] - loop["evaluation"], 1e-9)) / (sb3["steps"] / sb3["wall"])
        print(f"highway-loop ({loop['vec_env']}) ÷ SB3: {ratio:.2f} (target >= 0.6); "
              f"without highway-loop's evaluation: {without_eval:.2f}")


if __name__ == "__main__":
    main()
