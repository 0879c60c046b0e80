"""Training: SB3 PPO, A2C, DQN or sb3-contrib MaskablePPO on HighwayLoop-v0 (or PPO on highway-env), into a run folder.

``highway-loop train --algo ppo --timesteps 200000 --n-envs 2 --out runs/NAME`` reads
``configs/ppo.yaml`` (or ``maskable_ppo.yaml``, ``dqn.yaml``, ``a2c.yaml``, or ``--config FILE``,
e.g. the recipe ``configs/recipe.yaml``), applies the command line's
``--set KEY=VALUE`` (hyper-parameters and ``training`` keys) and ``--env-config KEY=VALUE`` (env
keys), checks every key and value, and only then starts the envs and the learner. The run folder:

==========================  ==================================================================
``config.yaml``             the resolved config (the env's in full): ``--config`` it to re-run
``model.zip``               the policy at the end (or when Ctrl-C stopped the run)
``best.zip``                the policy of the best periodic evaluation (``training.best_by``:
                            fewest incidents per episode, then highest mean speed; or the
                            highest mean benchmark score)
``metrics.json``            timesteps, wall time (a resumed run's includes the time before the
                            kill, up to its checkpoint), steps/s (of the last session), the
                            evaluation history, and ``resumes`` (from which step, when)
``learning_curve.png``      mean episode speed and incidents against timesteps
``checkpoints/``            every ``checkpoint_freq`` timesteps the model (optimizer included),
                            DQN's replay buffer and the run's bookkeeping (``training.checkpoints``)
``tb/``                     TensorBoard logs (``tensorboard --logdir runs``)
==========================  ==================================================================

Evaluation runs the current policy (its most likely behaviour) on the held-apart seeds
``eval_seed + i`` with the trace recorded, and measures it with the same episode loop and judge
as ``highway-loop evaluate``. It drives a snapshot of the policy in a process of its own while
the training goes on (:class:`Evaluations`): the training waits only when an evaluation falls
due before the last one is done, and learns the same policy as without evaluations.

For speed the trainer keeps torch and numba at one thread in every process (:func:`limit_threads`),
turns torch.distributions' argument checks off while it learns, and reads MaskablePPO's action
masks from the envs' infos (``training.vec_envs``) rather than asking every env again each step.

``--env highway-v0`` / ``--env highway-fast-v0`` trains SB3 PPO on highway-env instead, with
highway-env's own observation (normalised Kinematics) and its meta-actions, from
``configs/ppo_highway_env.yaml``; the ``env`` section then holds highway-env config keys (checked
against highway-env's defaults). The run folder is the same; its evaluation measures mean speed,
collisions (its "incidents") and highway-env's return with the episode loop of ``highway-loop
evaluate --env``. MaskablePPO needs action masks, which highway-env does not give: refused.
What differs per simulator (the defaults file, the env, the evaluation) is asked of its adapter,
``training.bridges.adapter_for(env_id)``.

The config and its checks are :mod:`training.run_config`'s (``resolve_config``: bad keys and
values raise ``envs.config.ConfigError`` naming the dotted key); the training envs
:mod:`training.training_envs`'s; the periodic evaluation :mod:`training.periodic_evaluation`'s; the
checkpoints, and what ``--resume`` restores from them, :mod:`training.checkpoints`'s.

Across the suite: a ``mixture`` section (``envs.mixture.MIXTURE_SCHEMA``; ``--set
mixture.scenarios=[heavy, cut-ins]``) trains on ``envs.mixture.ScenarioMixtureEnv``, a scenario
of ``configs/scenarios.yaml`` and a density scale drawn per episode; the ``env`` section then
holds the overrides merged over every scenario (saved as given, not in full), and the periodic
evaluation drives episode i on the mixture's scenario i mod n (:func:`evaluation_plan`), its
result the mean over the episodes with each scenario's own under ``scenarios``.

``highway-loop train --resume RUN_DIR`` (:func:`resume`) goes on from the run folder's last
checkpoint to ``training.timesteps`` (``--timesteps`` may raise it) and says what it could not
restore. The command line's ``--overwrite`` empties a folder of an earlier run, but never one
that holds checkpoints: those are resumed (``--resume``) or deleted by hand (the API's
``overwrite=True``, a sweep's, empties it all unless ``keep_checkpoints``). A Ctrl-C, or an env worker
process that dies, stops the run with the model saved and a checkpoint written (a dead worker:
:class:`TrainingStopped`, one line, resumable).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import yaml
from tqdm import tqdm

from envs.config import ConfigError
from training.bridges import ENV_IDS, adapter_for
from training.checkpoints import (Checkpoint, check_observations, check_resumable, checkpoint_callback,
                                  complete_checkpoints, latest_checkpoint, read_state, restore_env_generators,
                                  save_checkpoint)
from training.evaluation.report import plot_learning_curve
from training.anchor import anchor_callback
from training.imitation import Demonstrations, warm_start
from training.outputs import check_folder
from training.periodic_evaluation import (EVALUATION_NICENESS, EvaluationPlan, Evaluations, evaluate_model,
                                          evaluate_saved, evaluation_plan, merge_evaluations, start_evaluation_process)
from training.processes import WORKER_MODULES, limit_threads, quiet_resource_tracker, subprocess_start_method
from training.run_config import (A2C_SCHEMA, ACTIVATIONS, ALGOS, DQN_SCHEMA, HYPER_SCHEMA, ON_POLICY, POLICIES,
                                 POLICY_KWARGS_SCHEMA, RESERVED, RUN_SCHEMA, SECTIONS, TOP_KEYS, TRAINING_SCHEMA,
                                 VEC_ENVS, algorithm_class, hyper_schema, hyperparameter_defaults,
                                 hyperparameter_names, load_config_file, resolve_config, training_seed)
from training.training_envs import (EnvFactory, TrainSplitSeeds, distribution_checks_off, make_vec_env,
                                    policy_kwargs_for_sb3)

__all__ = [  # the names other modules and users import from here, wherever they live
    "A2C_SCHEMA", "ACTIVATIONS", "ALGOS", "DQN_SCHEMA", "EVALUATION_NICENESS", "HYPER_SCHEMA", "ON_POLICY",
    "POLICIES", "POLICY_KWARGS_SCHEMA", "RESERVED", "RUN_SCHEMA", "SECTIONS", "TOP_KEYS", "TRAINING_SCHEMA",
    "VEC_ENVS", "WORKER_MODULES", "EnvFactory", "EvaluationPlan", "Evaluations", "Run", "TrainSplitSeeds",
    "TrainingStopped", "algorithm_class", "check_checkpoints_kept", "distribution_checks_off", "evaluate_model", "evaluate_saved",
    "evaluation_plan", "hyper_schema", "hyperparameter_defaults", "hyperparameter_names", "limit_threads",
    "load_config_file", "make_vec_env", "merge_evaluations", "policy_kwargs_for_sb3", "prepare_out", "resolve_config",
    "resume", "start_evaluation_process", "subprocess_start_method", "train", "training_seed",
]

WORKER_LOST = (EOFError, BrokenPipeError, ConnectionResetError)
"""What SB3's SubprocVecEnv raises when a worker process is gone (SplitVecEnv raises WorkerDied)."""


class TrainingStopped(RuntimeError):
    """The run could not go on (an env worker process died): the model and a checkpoint are saved,
    and the message, one line, says where and how to resume."""


# --- the run ------------------------------------------------------------------------------------

class Run:
    """The run folder and the bookkeeping that must survive a Ctrl-C (and, in each checkpoint, a kill)."""

    def __init__(self, out: Path, cfg: dict, env_id: str, earlier: dict | None = None) -> None:
        self.out, self.cfg, self.env_id = out, cfg, env_id
        earlier = earlier or {}
        self.history: list[dict] = list(earlier.get("eval_history", []))
        self.best: dict | None = earlier.get("best")
        self.start = time.perf_counter()
        self.eval_time = 0.0           # s the training waited for evaluations (and saved their snapshots)
        self.eval_process_time = 0.0   # s the evaluations took in their own process
        self.interrupted = False
        self.imitation: dict | None = earlier.get("imitation")   # the warm start's (training.imitation.warm_start)
        self.first_timesteps = int(earlier.get("timesteps", 0))  # where this session's learning starts
        self.earlier_walls = {key: float(earlier.get(key, 0.0))
                              for key in ("wall_time", "eval_wall_time", "eval_process_time")}
        self.resumes: list[dict] = list(earlier.get("resumes", []))

    def bookkeeping(self) -> dict:
        """What a checkpoint keeps of the run besides the model (``training.checkpoints``)."""
        wall = time.perf_counter() - self.start
        return {"eval_history": self.history, "best": self.best, "resumes": self.resumes,
                "wall_time": self.earlier_walls["wall_time"] + wall,
                "eval_wall_time": self.earlier_walls["eval_wall_time"] + self.eval_time,
                "eval_process_time": self.earlier_walls["eval_process_time"] + self.eval_process_time,
                **({"imitation": self.imitation} if self.imitation else {})}

    def metrics(self, timesteps: int) -> dict:
        wall = time.perf_counter() - self.start
        train_wall = max(wall - self.eval_time, 1e-9)
        t = self.cfg["training"]
        kept = self.bookkeeping()
        return {
            "algo": self.cfg["algo"], "env_id": self.env_id, "timesteps": int(timesteps),
            "timesteps_requested": t["timesteps"],
            "n_envs": t["n_envs"], "seed": t["seed"], "wall_time": kept["wall_time"],
            "eval_wall_time": kept["eval_wall_time"], "eval_process_time": kept["eval_process_time"],
            "steps_per_second": (timesteps - self.first_timesteps) / train_wall, "interrupted": self.interrupted,
            "eval_seeds": [t["eval_seed"] + i for i in range(t["eval_episodes"])] if t["eval_freq"] else [],
            "eval_history": self.history, "best": self.best,
            **({"resumes": self.resumes} if self.resumes else {}),
            **({"imitation": self.imitation} if self.imitation else {}),
        }

    def write_metrics(self, timesteps: int) -> dict:
        m = self.metrics(timesteps)
        (self.out / "metrics.json").write_text(json.dumps(m, indent=2) + "\n", encoding="utf-8")
        return m


def _callbacks(run: Run, model_holder: dict, progress: bool):
    from stable_baselines3.common.callbacks import BaseCallback

    t = run.cfg["training"]
    first, freq = run.first_timesteps, t["eval_freq"]

    class Evaluate(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next_at = (first // freq + 1) * freq if freq else 0

        def record(self, res: dict) -> None:
            for key in ("mean_speed_mph", "incidents", "reward", "collisions", "overrides"):
                if key in res:
                    self.logger.record(f"eval/{key}", res[key])
            model_holder["last_eval"] = res

        def _on_training_start(self) -> None:
            # a fresh run is evaluated at 0; a resumed one where an evaluation fell due but was lost
            due = first // freq * freq if freq else 0
            if freq and (not run.history or run.history[-1]["timesteps"] < due):
                evaluations.submit(self.model, self.num_timesteps)

        def _on_step(self) -> bool:
            if not freq:
                return True
            evaluations.poll()
            if self.num_timesteps >= self.next_at:
                while self.next_at <= self.num_timesteps:
                    self.next_at += freq
                evaluations.submit(self.model, self.num_timesteps)
            return True

    evaluate = Evaluate()
    evaluations = Evaluations(run, evaluate.record)
    cbs = [evaluate, _progress_callback(run, model_holder, progress)]
    if t["checkpoint_freq"]:
        cbs.append(checkpoint_callback(run, t["checkpoint_freq"], first))
    return cbs, evaluations


def _progress_callback(run: Run, model_holder: dict, progress: bool):
    """The callback that draws the progress bar (shown when ``progress``), with the last
    evaluation's speed and incidents; it puts its bar in ``model_holder["bar"]``."""
    from stable_baselines3.common.callbacks import BaseCallback

    t = run.cfg["training"]

    class Progress(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = tqdm(total=t["timesteps"], initial=run.first_timesteps, unit="step",
                            desc=f"train {run.cfg['algo']}", disable=not progress, dynamic_ncols=True)
            model_holder["bar"] = self.bar

        def _on_step(self) -> bool:
            self.bar.update(min(self.num_timesteps, self.bar.total) - self.bar.n)
            last = model_holder.get("last_eval")
            if last is not None:
                self.bar.set_postfix_str(f"eval {last['mean_speed_mph']:.1f} mph, {last['incidents']:.1f} incidents",
                                         refresh=False)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return Progress()


def _tensorboard_available() -> bool:
    try:
        from torch.utils.tensorboard import SummaryWriter  # noqa: F401
        return True
    except ImportError:
        return False


def check_checkpoints_kept(out: str | os.PathLike) -> None:
    """ConfigError unless the folder ``out`` holds no complete checkpoint: ``--overwrite`` never
    deletes what ``--resume`` would go on from."""
    path = Path(out)
    kept = complete_checkpoints(path)
    if kept:
        raise ConfigError(f"--out: {str(path)!r} holds checkpoints of a run (the last at {kept[-1].timesteps} "
                          f"timesteps), which --overwrite does not delete: continue the run with --resume {path}, "
                          f"or delete {path / 'checkpoints'} to start over")


def prepare_out(out: str | os.PathLike, overwrite: bool, keep_checkpoints: bool = False) -> Path:
    """The run folder: one that can be written (:func:`training.outputs.check_folder`); refuses to
    mix a new run into an old one unless ``overwrite``, and then, with ``keep_checkpoints`` (the
    command line's ``--overwrite``), to delete the checkpoints of a run (:func:`check_checkpoints_kept`).
    Creates nothing."""
    path = check_folder(out, "--out")
    if path.is_dir() and any(path.iterdir()):
        if not overwrite:
            raise ConfigError(f"--out: {str(path)!r} already holds files; pick a new folder, continue its run with "
                              f"--resume {path}, or pass --overwrite")
        if keep_checkpoints:
            check_checkpoints_kept(path)
        for name in ("model.zip", "best.zip", "metrics.json", "learning_curve.png", "config.yaml", "warm_start.zip",
                     "demonstrations.npz"):
            (path / name).unlink(missing_ok=True)
        for name in ("checkpoints", "tb"):
            shutil.rmtree(path / name, ignore_errors=True)
    return path


def _write_config(cfg: dict, out_path: Path) -> None:
    out_path.mkdir(parents=True, exist_ok=True)
    (out_path / "config.yaml").write_text(
        "# resolved by highway-loop train; re-run with: highway-loop train --config THIS_FILE\n"
        + yaml.safe_dump(cfg, sort_keys=False), encoding="utf-8")


def _build_model(cfg: dict, vec_env, out_path: Path):
    """The algorithm on ``vec_env`` with the config's hyper-parameters, logging to ``out_path/tb``
    when TensorBoard is installed; the resolved config written to ``out_path/config.yaml``."""
    t, algo = cfg["training"], cfg["algo"]
    hp = dict(cfg["hyperparameters"])
    if "policy_kwargs" in hp:
        hp["policy_kwargs"] = policy_kwargs_for_sb3(hp["policy_kwargs"])
    tb = _tensorboard_available()
    try:
        model = algorithm_class(algo)(cfg["policy"], vec_env, seed=t["seed"], device="cpu", verbose=0,
                                      tensorboard_log=str(out_path / "tb") if tb else None, **hp)
    except (AssertionError, TypeError, ValueError) as err:
        raise ConfigError(f"hyperparameters: {algo} rejected them: {err}") from None
    _write_config(cfg, out_path)
    if not tb:
        print("highway-loop train: tensorboard is not installed; no TensorBoard logs", file=sys.stderr)
    return model


def _learn(model, run: Run, progress: bool, extra_callbacks: Sequence[Any]) -> None:
    """``model.learn`` from the run's first step count on, with the run's callbacks; a Ctrl-C
    stops it (``run.interrupted``), a dead env worker too (:class:`TrainingStopped`); the model
    saved, a checkpoint written (when the run keeps them) and its last evaluation done, either way."""
    from stable_baselines3.common.callbacks import CallbackList

    from training.split_vec_env import WorkerDied

    t = run.cfg["training"]
    holder: dict = {}
    callbacks, evaluations = _callbacks(run, holder, progress)
    finished, lost = False, None
    try:
        run.start = time.perf_counter()
        try:
            with distribution_checks_off():
                model.learn(total_timesteps=t["timesteps"] - run.first_timesteps,
                            callback=CallbackList(callbacks + list(extra_callbacks)),
                            tb_log_name=run.cfg["algo"], reset_num_timesteps=run.first_timesteps == 0,
                            progress_bar=False)
        except KeyboardInterrupt:
            run.interrupted = True
            print(f"\nhighway-loop train: interrupted at {model.num_timesteps} timesteps; saving", file=sys.stderr)
        except (WorkerDied, *WORKER_LOST) as err:   # its message only: the traceback would keep the envs alive
            run.interrupted, lost = True, str(err).splitlines()[0] if str(err) else type(err).__name__
        if "bar" in holder:
            holder["bar"].close()
        model.save(run.out / "model.zip")
        if run.interrupted and t["checkpoint_freq"]:
            save_checkpoint(model, run, with_envs=False)
        if t["eval_freq"] and not run.interrupted and evaluations.last_submitted != model.num_timesteps:
            evaluations.submit(model, model.num_timesteps)
        finished = True
    finally:
        evaluations.close(wait=finished)
    if lost is not None:
        run.write_metrics(model.num_timesteps)
        how = (f"continue it with: highway-loop train --resume {run.out}" if t["checkpoint_freq"]
               else "it keeps no checkpoints (training.checkpoint_freq 0), so it cannot be resumed")
        raise TrainingStopped(f"an env worker process was lost at {model.num_timesteps} timesteps ({lost}); "
                              f"saved {run.out / 'model.zip'}; {how}") from None


def _finish(model, run: Run, adapter) -> dict:
    """The run's last files: ``best.zip`` when there were no evaluations, ``metrics.json``, the learning curve."""
    t = run.cfg["training"]
    if run.best is None and t["eval_freq"] == 0:
        shutil.copyfile(run.out / "model.zip", run.out / "best.zip")
    metrics = run.write_metrics(model.num_timesteps)
    if run.history:
        plot_learning_curve(run.history, run.out / "learning_curve.png",
                            title=f"{run.cfg['algo']} on {run.env_id}, seed {t['seed']}",
                            best_timesteps=None if run.best is None else run.best["timesteps"],
                            incidents_label=f"{adapter.incidents_name} / episode")
    return metrics


def _close(vec_env) -> None:
    try:
        vec_env.close()
    except (EOFError, BrokenPipeError, ConnectionResetError):  # workers already gone
        pass


def train(cfg: dict, out: str | os.PathLike, *, overwrite: bool = False, keep_checkpoints: bool = False,
          progress: bool | None = None, extra_callbacks: Sequence[Any] = ()) -> dict:
    """Train with the resolved ``cfg`` (see :func:`resolve_config`) into the folder ``out``;
    ``overwrite`` empties a folder of an earlier run first, its checkpoints too unless
    ``keep_checkpoints`` (then a folder with checkpoints is refused, as the command line does;
    a sweep re-trains an unfinished trial from scratch).

    Returns the metrics written to ``metrics.json``. A KeyboardInterrupt (Ctrl-C) stops the
    learner and saves the model, metrics and curve it has; an env worker that dies raises
    :class:`TrainingStopped` once the model is saved.
    """
    env_id, adapter, progress = _session(cfg, progress)
    adapter.check_algorithm(cfg["algo"], f"--algo {cfg['algo']}")
    out_path = prepare_out(out, overwrite, keep_checkpoints)
    vec_env = _training_envs(cfg, env_id)
    try:
        model = _build_model(cfg, vec_env, out_path)
        run = Run(out_path, cfg, env_id)
        if cfg.get("imitation"):
            run.imitation = warm_start(model, cfg, out_path, progress)
        _learn(model, run, progress, [*_anchor(cfg, out_path), *extra_callbacks])
        return _finish(model, run, adapter)
    finally:
        _close(vec_env)


def _session(cfg: dict, progress: bool | None) -> tuple[str, Any, bool]:
    """What a training process sets up before its envs: quiet worker warnings, one thread each,
    the simulator's id and adapter, and whether to draw progress bars (on a terminal)."""
    quiet_resource_tracker()
    limit_threads()
    env_id = cfg.get("env_id", ENV_IDS[0])
    return env_id, adapter_for(env_id), sys.stderr.isatty() if progress is None else progress


def _training_envs(cfg: dict, env_id: str):
    """The config's training envs (its mixture, its vec env kind; masks in the infos for MaskablePPO)."""
    t = cfg["training"]
    return make_vec_env(cfg["env"], t["n_envs"], env_id, masks_from_info=cfg["algo"] == "maskable_ppo",
                        vec_env=t["vec_env"], mixture=cfg.get("mixture"))


def resume(run_dir: str | os.PathLike, cfg: dict, *, progress: bool | None = None,
           extra_callbacks: Sequence[Any] = ()) -> dict:
    """Go on with the run in ``run_dir`` from its last checkpoint (``training.checkpoints``) to
    ``cfg``'s ``training.timesteps``; ``cfg`` is the run's ``config.yaml`` resolved (with any
    command-line overrides). ConfigError naming the folder, the algorithm or the observation
    before any env steps when the folder is not a run with a checkpoint, or the checkpoint is of
    another algorithm, number of envs or observation. Returns the metrics, as :func:`train`;
    what could not be restored goes to stderr."""
    ckpt = latest_checkpoint(run_dir)
    state = read_state(ckpt)
    check_resumable(ckpt, state, cfg)
    env_id, adapter, progress = _session(cfg, progress)
    out_path = Path(run_dir)
    vec_env = _training_envs(cfg, env_id)
    try:
        model = _load_checkpoint(ckpt, cfg, vec_env, state, out_path)
        run = Run(out_path, cfg, env_id, earlier=state)
        run.resumes.append({"from_timesteps": ckpt.timesteps, "at": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
        _restore_best(ckpt, run)
        _write_config(cfg, out_path)
        _learn(model, run, progress, [*_anchor(cfg, out_path), *extra_callbacks])
        return _finish(model, run, adapter)
    finally:
        _close(vec_env)


def _anchor(cfg: dict, out_path: Path) -> list:
    """The imitation anchor's callback (training.anchor) on the run's demonstrations, when the
    config asks for one."""
    im = cfg.get("imitation")
    if not im or not im["anchor_steps"]:
        return []
    demos = out_path / "demonstrations.npz"
    if not demos.is_file():
        raise ConfigError(f"imitation.anchor_steps: the run folder {out_path} has no demonstrations.npz to anchor "
                          "to (the warm start saves it); train the run again from the start")
    return [anchor_callback(Demonstrations.load(demos), im, cfg["training"]["seed"])]


def _load_checkpoint(ckpt: Checkpoint, cfg: dict, vec_env, state: dict, out_path: Path):
    """The checkpoint's model on ``vec_env``: optimizer, step count and (DQN) replay buffer, the
    envs' generators; a line on stderr for each thing not restored."""
    t = cfg["training"]
    model = algorithm_class(cfg["algo"]).load(ckpt.model, env=None, device="cpu")
    check_observations(model, vec_env, ckpt)
    model.tensorboard_log = str(out_path / "tb") if _tensorboard_available() else None
    model.set_random_seed((t["seed"] * 1_000_003 + ckpt.timesteps) % 2**32)   # before set_env: seeds no env
    notes = [f"resuming {out_path} from {ckpt.model.name} at {ckpt.timesteps} of {t['timesteps']} timesteps",
             "not restored: the episodes under way (the envs start new ones), the steps after the checkpoint "
             "(trained again), any evaluation that was running, the learner's random draws (seeded from "
             "training.seed and the step count)"]
    if hasattr(model, "replay_buffer"):
        if ckpt.replay_buffer.is_file():
            model.load_replay_buffer(ckpt.replay_buffer)
        else:
            notes.append(f"not restored: the replay buffer ({ckpt.replay_buffer.name} is missing; it fills again)")
    if not restore_env_generators(vec_env, state.get("env_generators"), t["seed"], ckpt.timesteps):
        notes.append("not restored: the envs' random generators (not saved with this checkpoint: the envs "
                     "draw their episodes from generators seeded with training.seed and the step count)")
    model.set_env(vec_env)
    for note in notes:
        print(f"highway-loop train: {note}", file=sys.stderr)
    return model


def _restore_best(ckpt: Checkpoint, run: Run) -> None:
    """``best.zip`` as it was at the checkpoint (a later best was of the steps trained again)."""
    if run.best is not None and ckpt.best.is_file():
        shutil.copyfile(ckpt.best, run.out / "best.zip")
