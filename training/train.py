"""Training: SB3 PPO, A2C, DQN or sb3-contrib MaskablePPO on HighwayLoop-v0 (or PPO on highway-env), into a run folder.

``highway-loop train --algo ppo --timesteps 200000 --n-envs 2 --out runs/NAME`` reads
``configs/ppo.yaml`` (or ``maskable_ppo.yaml``, ``dqn.yaml``, ``a2c.yaml``, or ``--config FILE``,
e.g. the recipe ``configs/recipe.yaml``), applies the command line's
``--set KEY=VALUE`` (hyper-parameters and ``training`` keys) and ``--env-config KEY=VALUE`` (env
keys), checks every key and value, and only then starts the envs and the learner. The run folder:

==========================  ==================================================================
``config.yaml``             the resolved config (the env's in full): ``--config`` it to re-run
``model.zip``               the policy at the end (or when Ctrl-C stopped the run)
``best.zip``                the policy of the best periodic evaluation (fewest incidents per
                            episode, then highest mean speed)
``metrics.json``            timesteps, wall time, steps/s, the evaluation history
``learning_curve.png``      mean episode speed and incidents against timesteps
``checkpoints/``            ``model_<steps>_steps.zip`` every ``checkpoint_freq`` timesteps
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

The config is checked the way every config of the project is, by ``envs.config.resolve`` against
a schema: ``RUN_SCHEMA`` for the file's top level, ``TRAINING_SCHEMA`` for the ``training``
section (over the defaults file's), ``hyper_schema(algo)`` for the hyper-parameters (over the
constructor's own defaults: ``HYPER_SCHEMA`` for PPO and MaskablePPO, ``A2C_SCHEMA``,
``DQN_SCHEMA``), the simulator's adapter for the ``env`` section. Bad keys and values raise
``envs.config.ConfigError`` naming the dotted key: ``training.n_envs: must be an integer >= 1,
got 0``.

Across the suite: a ``mixture`` section (``envs.mixture.MIXTURE_SCHEMA``; ``--set
mixture.scenarios=[heavy, cut-ins]``) trains on ``envs.mixture.ScenarioMixtureEnv``, a scenario
of ``configs/scenarios.yaml`` and a density scale drawn per episode; the ``env`` section then
holds the overrides merged over every scenario (saved as given, not in full), and the periodic
evaluation drives episode i on the mixture's scenario i mod n (:func:`evaluation_plan`), its
result the mean over the episodes with each scenario's own under ``scenarios``.
"""

from __future__ import annotations

import contextlib
import inspect
import json
import os
import shutil
import signal
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import gymnasium
import yaml

from envs.config import (ConfigError, Spec, choice, flag, free, integer, load_yaml, mapping, number, numbers,
                         require, resolve, text)
from training.outputs import check_folder
from training.overrides import assign, parse_assignments, read_yaml_file

ALGOS = ("ppo", "maskable_ppo", "dqn", "a2c")
ON_POLICY = ("ppo", "maskable_ppo", "a2c")
"""The algorithms that learn from rollouts of ``n_steps`` per env (DQN learns from a replay buffer)."""
VEC_ENVS = ("split", "subproc", "thread", "dummy")
"""How ``n_envs > 1`` training envs run: half in the trainer's process and half in one worker
process, both parts at once, handing over through shared memory
(``training.split_vec_env.SplitVecEnv``), one worker process each (SubprocVecEnv), at the same
time in threads of the trainer's process (``training.vec_envs.ThreadVecEnv``: the env's compiled
kernels release the GIL), or one after the other there (``training.vec_envs.SequentialVecEnv``,
SB3's DummyVecEnv without its deep copy of every info). One env always runs in the trainer's
process. All give the same transitions, so the same policy. On 2 cores ``split`` trains fastest
(``benchmarks/train_steps.py --vec-envs split dummy subproc thread``): the configs' default;
``dummy`` for trials that share the cores (``split`` spins while it waits)."""
POLICIES = ("MlpPolicy",)
ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU"}
# keyword arguments of PPO that the trainer sets itself
RESERVED = ("policy", "env", "tensorboard_log", "verbose", "seed", "device", "_init_setup_model",
            "rollout_buffer_class", "replay_buffer_class")


# --- the schemas of a training config -----------------------------------------------------------

def _known_env_id(value: str, cfg: Mapping[str, Any]) -> str | None:
    from training.bridges import ENV_IDS  # here: the bridges import numba, which limit_threads must precede

    return None if value in ENV_IDS else f"must be one of {', '.join(ENV_IDS)}, got {value!r}"


RUN_SCHEMA: dict[str, Spec] = {
    "algo": choice(*ALGOS),
    "env_id": text(check=_known_env_id),
    "policy": choice(*POLICIES),
    "training": mapping(null=True),           # resolved against TRAINING_SCHEMA
    "hyperparameters": mapping(null=True),    # against HYPER_SCHEMA, over the algorithm's own defaults
    "env": mapping(null=True),                # by the simulator's adapter
    "mixture": mapping(null=True),            # envs.mixture.MIXTURE_SCHEMA; null: every episode on the env section
    "imitation": mapping(null=True),          # training.imitation.IMITATION_SCHEMA; null: no warm start
}
"""The top level of a training config file (``configs/ppo.yaml``, a run's ``config.yaml``)."""
TOP_KEYS = tuple(RUN_SCHEMA)
SECTIONS = ("training", "hyperparameters", "env")


def training_seed(seed: int) -> int:
    """The seed a training env is reset with when the trainer asks for ``seed`` (SB3 seeds env i
    with ``training.seed + i``): the same offset into the ``train`` split of the scenarios
    (``envs.scenarios``), so that training never plays an episode of another split."""
    from envs.scenarios import load_suite

    first, last = load_suite().splits["train"]
    if not 0 <= seed <= last - first:
        raise ConfigError(f"training.seed: the training envs' seed {seed} leaves the train split "
                          f"({first}..{last} is {first} + 0..{last - first})")
    return first + seed


def _training_seeds_in_train(seed: int, cfg: Mapping[str, Any]) -> str | None:
    """The training envs' seeds (``training_seed(seed) ..``, n_envs of them) lie in the train split."""
    from envs.scenarios import load_suite

    first, last = load_suite().splits["train"]
    if seed + cfg["n_envs"] - 1 > last - first:
        return (f"the training envs' seeds {first + seed}..{first + seed + cfg['n_envs'] - 1} leave the train "
                f"split ({first}..{last})")
    return None


def _eval_seeds_in_validation(eval_seed: int, cfg: Mapping[str, Any]) -> str | None:
    """The periodic evaluation plays only validation seeds, of every scenario it may run."""
    from envs.scenarios import load_suite

    suite = load_suite()
    last = eval_seed + cfg["eval_episodes"] - 1
    for where, splits in [("the suite", suite.splits)] + [(s.name, s.splits) for s in suite.scenarios.values()]:
        first_v, last_v = splits["validation"]
        if cfg["eval_freq"] and not (first_v <= eval_seed and last <= last_v):
            return (f"the evaluation seeds {eval_seed}..{last} leave the validation split of {where} "
                    f"({first_v}..{last_v}); the periodic evaluation uses validation seeds only")
    return None


TRAINING_SCHEMA: dict[str, Spec] = {
    "timesteps": integer(ge=1),
    "n_envs": integer(ge=1),
    "vec_env": choice(*VEC_ENVS),
    "seed": integer(ge=0, check=_training_seeds_in_train),
    "eval_freq": integer(ge=0, why="0: no evaluation"),
    "eval_episodes": integer(ge=1),
    "eval_seed": integer(ge=0, check=_eval_seeds_in_validation),
    "deterministic_eval": flag(),
    "checkpoint_freq": integer(ge=0, why="0: no checkpoints"),
}
"""Every key of a config's ``training`` section (units in ``configs/ppo.yaml``); its defaults
are the algorithm's defaults file on the run's simulator."""

_LAYERS = numbers(item="int", ge=1, min_len=0, why="layer widths, e.g. [128, 128], or {pi: [...], vf: [...]}")
_NET_ARCH = "hyperparameters.policy_kwargs.net_arch"


def _layer_widths(arch: Any, cfg: Mapping[str, Any]) -> str | None:
    """``net_arch``: one list of layer widths for both networks, or one per network (pi, vf)."""
    if isinstance(arch, Mapping):
        resolve({"pi": [], "vf": []}, arch, {"pi": _LAYERS, "vf": _LAYERS}, where=_NET_ARCH)
    else:
        _LAYERS.parse(arch, _NET_ARCH)
    return None


POLICY_KWARGS_SCHEMA: dict[str, Spec] = {
    "activation_fn": choice(*ACTIVATIONS),
    "net_arch": free(check=_layer_widths),
}
"""The entries of ``policy_kwargs`` checked here (SB3's policy checks any others)."""


def _policy_kwargs(value: Mapping[str, Any], cfg: Mapping[str, Any]) -> str | None:
    known = {key: value[key] for key in POLICY_KWARGS_SCHEMA if key in value}
    resolve(known, None, POLICY_KWARGS_SCHEMA, where="hyperparameters.policy_kwargs")
    return None


def _gradient_steps(value: int, cfg: Mapping[str, Any]) -> str | None:
    return None if value != 0 else "must be >= 1, or -1 (as many as the env steps since the last update), got 0"


def _discrete_actions(value: bool, cfg: Mapping[str, Any]) -> str | None:
    return None if value is False else f"must be false (the action space is discrete), got {value!r}"


HYPER_SCHEMA: dict[str, Spec] = {
    # YAML 1.1 reads 3e-4 (no dot) as text: the float parameters accept it
    "learning_rate": number(gt=0, from_text=True),
    "n_steps": integer(ge=1),
    "batch_size": integer(ge=2),
    "n_epochs": integer(ge=1),
    "gamma": number(gt=0, le=1, from_text=True),
    "gae_lambda": number(ge=0, le=1, from_text=True),
    "clip_range": number(gt=0, from_text=True),
    "clip_range_vf": number(gt=0, null=True, from_text=True),
    "normalize_advantage": flag(),
    "ent_coef": number(ge=0, from_text=True),
    "vf_coef": number(ge=0, from_text=True),
    "max_grad_norm": number(gt=0, from_text=True),
    "use_sde": flag(check=_discrete_actions),
    "sde_sample_freq": integer(),
    "target_kl": number(gt=0, null=True, from_text=True),
    "stats_window_size": integer(ge=1),
    "policy_kwargs": mapping(null=True, check=_policy_kwargs),
    "rollout_buffer_kwargs": mapping(null=True),
}
"""Every keyword argument of PPO and MaskablePPO a config may set (MaskablePPO has no ``use_sde``
or ``sde_sample_freq``); resolved over the constructor's own defaults, so a parameter a new
stable-baselines3 adds is held to its default's kind until it gets a line here."""

A2C_SCHEMA: dict[str, Spec] = {
    **{key: HYPER_SCHEMA[key] for key in ("learning_rate", "n_steps", "gamma", "gae_lambda", "ent_coef", "vf_coef",
                                          "max_grad_norm", "use_sde", "sde_sample_freq", "normalize_advantage",
                                          "stats_window_size", "policy_kwargs", "rollout_buffer_kwargs")},
    "rms_prop_eps": number(gt=0, from_text=True),
    "use_rms_prop": flag(),
}
"""Every keyword argument of SB3's A2C a config may set (its rollout keys are PPO's)."""

DQN_SCHEMA: dict[str, Spec] = {
    **{key: HYPER_SCHEMA[key] for key in ("learning_rate", "batch_size", "gamma", "max_grad_norm",
                                          "stats_window_size", "policy_kwargs")},
    "n_steps": integer(ge=1, why="steps of the n-step return"),
    "buffer_size": integer(ge=1, why="transitions kept in the replay buffer"),
    "learning_starts": integer(ge=0, why="steps of experience before the first update"),
    "tau": number(gt=0, le=1, from_text=True),
    "train_freq": integer(ge=1, why="env steps (per env) between updates"),
    "gradient_steps": integer(ge=-1, check=_gradient_steps),
    "replay_buffer_kwargs": mapping(null=True),
    "optimize_memory_usage": flag(),
    "target_update_interval": integer(ge=1),
    "exploration_fraction": number(ge=0, le=1, from_text=True),
    "exploration_initial_eps": number(ge=0, le=1, from_text=True),
    "exploration_final_eps": number(ge=0, le="exploration_initial_eps", from_text=True),
}
"""Every keyword argument of SB3's DQN a config may set."""


def hyper_schema(algo: str) -> dict[str, Spec]:
    """The schema of ``algo``'s hyper-parameters: HYPER_SCHEMA (PPO, MaskablePPO), A2C_SCHEMA or DQN_SCHEMA."""
    return {"dqn": DQN_SCHEMA, "a2c": A2C_SCHEMA}.get(algo, HYPER_SCHEMA)


def algorithm_class(algo: str):
    """The SB3 class of ``algo`` (one of :data:`ALGOS`)."""
    algo = RUN_SCHEMA["algo"].parse(algo, "--algo")
    if algo == "maskable_ppo":
        from training.rollouts import MaskablePPO   # sb3-contrib's, with a leaner rollout collection
        return MaskablePPO
    import stable_baselines3
    return getattr(stable_baselines3, {"ppo": "PPO", "dqn": "DQN", "a2c": "A2C"}[algo])


def hyperparameter_defaults(algo: str) -> dict[str, Any]:
    """The keyword arguments of the algorithm's constructor that a config may set, with their defaults."""
    params = inspect.signature(algorithm_class(algo).__init__).parameters
    return {name: p.default for name, p in params.items()
            if name not in ("self", *RESERVED) and p.kind == inspect.Parameter.POSITIONAL_OR_KEYWORD}


def hyperparameter_names(algo: str) -> list[str]:
    """The keyword arguments of the algorithm's constructor that a config may set."""
    return list(hyperparameter_defaults(algo))


def load_config_file(path: str | None, algo: str | None, env_id: str | None = None) -> dict:
    """``--config FILE``, else the defaults of ``algo`` on ``env_id`` (``configs/<algo>.yaml`` on
    HighwayLoop-v0, ``configs/ppo_highway_env.yaml`` on highway-env)."""
    from training.bridges import ENV_IDS, adapter_for

    if path is not None:
        return read_yaml_file(path, "--config")
    algo = algo or "ppo"
    RUN_SCHEMA["algo"].parse(algo, "--algo")
    adapter = adapter_for(env_id or ENV_IDS[0])
    adapter.check_algorithm(algo, f"--algo {algo}")
    return load_yaml(adapter.training_defaults(algo))


def resolve_config(algo: str | None = None, config_file: str | None = None, *,
                   sets: Iterable[str] = (), env_sets: Iterable[str] = (),
                   training: Mapping[str, Any] | None = None, env_id: str | None = None) -> dict:
    """The checked training config: the file, then ``--set`` / ``--env-config`` assignments,
    then explicit ``training`` values (``--timesteps``, ``--n-envs``, ``--seed``...).

    ``env_id`` (``--env``): HighwayLoop-v0 (the default) or a highway-env id; without
    ``config_file`` it picks the defaults file. Raises ConfigError naming the first bad key or
    value. The env section comes back in full (``configs/env.yaml``, or highway-env's config,
    with the overrides merged), so the saved config reproduces the run; the hyper-parameters
    as given (the algorithm's defaults fill in the rest).
    """
    from training.bridges import adapter_for

    if env_id is not None:
        adapter_for(env_id)
    cfg = _run_of(load_config_file(config_file, algo, env_id), algo, env_id, config_file)
    algo, env_id = cfg["algo"], cfg["env_id"]
    _apply_overrides(cfg, algo, hyperparameter_names(algo), sets, env_sets, training)
    cfg["policy"] = RUN_SCHEMA["policy"].parse(cfg["policy"], "policy")
    defaults = load_config_file(None, algo, env_id)["training"]
    cfg["training"] = resolve(defaults, cfg["training"], TRAINING_SCHEMA, where="training")
    cfg["hyperparameters"] = _hyperparameters(cfg["hyperparameters"], algo, cfg["training"]["n_envs"])
    cfg["imitation"] = _checked_imitation(cfg["imitation"], algo, env_id)
    # the env section: every key and value (the traffic preset, the map...), by building one env
    if cfg["mixture"] is None:
        cfg["env"] = adapter_for(env_id).check_config(cfg["env"])
    else:
        cfg["mixture"], cfg["env"] = _checked_mixture(cfg["mixture"], cfg["env"], env_id)
    return cfg


def _checked_mixture(mixture: Mapping[str, Any], env: Mapping[str, Any], env_id: str) -> tuple[dict, dict]:
    """The resolved mixture, and the env section as given: overrides merged over each of its
    scenarios (kept as overrides, so that they do not replace the scenarios' own keys). Every
    variant's config is checked, and one env built and reset."""
    from training.bridges import ENV_IDS
    from envs.mixture import ScenarioMixtureEnv, resolve_mixture

    if env_id != ENV_IDS[0]:
        raise ConfigError(f"mixture: the scenario suite is HighwayLoop-v0's; drop the mixture or --env {env_id}")
    resolved = resolve_mixture(mixture)
    env = dict(env)
    env.pop("record_trace", None)
    probe = ScenarioMixtureEnv(resolved, env)
    try:
        probe.reset(seed=0)
    finally:
        probe.close()
    return resolved, env


def _checked_imitation(section: Mapping[str, Any] | None, algo: str, env_id: str) -> dict | None:
    """The resolved ``imitation`` section (``training.imitation.IMITATION_SCHEMA``), for an
    algorithm with a policy network on HighwayLoop-v0 (the teachers drive its scenes)."""
    from training.bridges import ENV_IDS
    from training.imitation import resolve_imitation

    if section is None:
        return None
    if env_id != ENV_IDS[0]:
        raise ConfigError(f"imitation: the teachers drive HighwayLoop-v0; drop the imitation section or --env {env_id}")
    if algo == "dqn":
        raise ConfigError("imitation: the warm start fits a policy network (ppo, maskable_ppo, a2c); dqn has none")
    return resolve_imitation(section)


def _run_of(data: Mapping[str, Any], algo: str | None, env_id: str | None, config_file: str | None) -> dict:
    """The file's top level resolved (``RUN_SCHEMA``), its algorithm and env id agreeing with
    ``--algo`` and ``--env`` (which win); the three sections as mappings, empty when unset."""
    from training.bridges import ENV_IDS, adapter_for

    base = {"algo": algo or "ppo", "env_id": ENV_IDS[0], "policy": POLICIES[0],
            **{section: {} for section in SECTIONS}, "mixture": None, "imitation": None}
    cfg = resolve(base, data, RUN_SCHEMA)
    if algo is not None and config_file is not None and cfg["algo"] != algo:
        raise ConfigError(f"--algo {algo} but {config_file} is a {cfg['algo']!r} config")
    file_env = cfg["env_id"]
    if env_id is not None and adapter_for(env_id).family != adapter_for(file_env).family:
        raise ConfigError(f"--env {env_id} but {config_file} is a config for {file_env} (its env section holds "
                          f"{file_env}'s keys); drop --config, or --env")
    cfg["env_id"] = env_id or file_env
    adapter_for(cfg["env_id"]).check_algorithm(cfg["algo"], f"--algo {cfg['algo']}")
    for section in SECTIONS:
        cfg[section] = cfg[section] or {}
    return cfg


def _apply_overrides(cfg: dict, algo: str, names: Sequence[str], sets: Iterable[str], env_sets: Iterable[str],
                     training: Mapping[str, Any] | None) -> None:
    """``--set`` into the hyper-parameters or the training section (by the key's name),
    ``--env-config`` into the env section, then the explicit ``training`` values."""
    for path, value in parse_assignments(sets, "--set"):
        head = path[0]
        if head in ("training", "hyperparameters") and len(path) > 1:
            section, path = head, path[1:]
        elif head == "policy" and len(path) == 1:
            cfg["policy"] = value
            continue
        elif head in ("mixture", "imitation") and len(path) > 1:
            cfg[head] = dict(cfg[head] or {})
            assign(cfg[head], path[1:], value)
            continue
        elif head in names:
            section = "hyperparameters"
        elif head in TRAINING_SCHEMA:
            section = "training"
        else:
            hint = ("it is set by the trainer or its own option (--seed, --n-envs)" if head in RESERVED
                    else f"known hyper-parameters: {', '.join(names)}; training keys: {', '.join(TRAINING_SCHEMA)}")
            raise ConfigError(f"--set {'.'.join(path)}: unknown key for {algo}; {hint}")
        assign(cfg[section], path, value)
    for path, value in parse_assignments(env_sets, "--env-config"):
        assign(cfg["env"], path, value)
    for key, value in (training or {}).items():
        if value is not None:
            cfg["training"][key] = value


def _hyperparameters(given: Mapping[str, Any], algo: str, n_envs: int) -> dict:
    """The hyper-parameters ``given``, checked over the constructor's defaults (``HYPER_SCHEMA``),
    none of them one the trainer sets; an on-policy rollout of ``n_steps`` on ``n_envs`` envs of
    2+ steps."""
    for key in given:
        if key in RESERVED:
            raise ConfigError(f"hyperparameters.{key}: set by the trainer, not the config")
    resolved = resolve(hyperparameter_defaults(algo), given, hyper_schema(algo), where="hyperparameters")
    n_steps = resolved["n_steps"]
    require(algo not in ON_POLICY or n_steps * n_envs >= 2, "hyperparameters.n_steps",
            f"n_steps * n_envs must be >= 2, got {n_steps} * {n_envs}")
    return {key: resolved[key] for key in given}


# --- the envs -----------------------------------------------------------------------------------

def limit_threads() -> None:
    """One thread for torch and numba in this process (the cores go to the parallel envs)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if "numba" not in sys.modules:
        # Only before numba is imported: once its thread pool runs, a changed NUMBA_NUM_THREADS
        # makes the next compilation (which re-reads the environment) raise RuntimeError.
        os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    # numba first: its first set_num_threads starts its OpenMP pool, which sets OpenMP's thread
    # count to the pool's size, and torch's count is OpenMP's (torch after numba stays at 1)
    try:
        import numba
        numba.set_num_threads(1)
    except (ImportError, ValueError):  # pragma: no cover
        pass
    try:
        import torch
        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


class TrainSplitSeeds(gymnasium.Wrapper):
    """A training env whose seeded resets land in the scenarios' ``train`` split
    (:func:`training_seed`); an unseeded reset continues the env's generator as ever. A scenario
    mixture needs none: the seeds it draws for its episodes lie in that split already."""

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        return self.env.reset(seed=None if seed is None else training_seed(int(seed)), options=options)


class EnvFactory:
    """Builds one monitored training env inside a worker (picklable for SubprocVecEnv): the
    simulator's env of ``config``, or with ``mixture`` an ``envs.mixture.ScenarioMixtureEnv``
    (``config`` then holds the overrides merged over each scenario); its infos cut down to what
    the learner reads (``training.vec_envs.TrainingInfo``)."""

    def __init__(self, config: dict, in_subprocess: bool, env_id: str, mixture: dict | None = None) -> None:
        self.config = config
        self.in_subprocess = in_subprocess
        self.env_id = env_id
        self.mixture = mixture

    def __call__(self):
        if self.in_subprocess:
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
            limit_threads()
        from stable_baselines3.common.monitor import Monitor

        from training.vec_envs import TrainingInfo
        if self.mixture is not None:
            from envs.mixture import ScenarioMixtureEnv
            return Monitor(TrainingInfo(ScenarioMixtureEnv(self.mixture, self.config)))
        from training.bridges import ENV_IDS, adapter_for
        env = adapter_for(self.env_id).make_env(self.config)
        return Monitor(TrainingInfo(TrainSplitSeeds(env) if self.env_id == ENV_IDS[0] else env))


WORKER_MODULES = ("torch", "stable_baselines3", "sb3_contrib", "envs", "training.bridges", "agents.ppo")
"""What the env workers and the evaluation process import: the forkserver imports it once, and
every process it forks starts with it (instead of each importing torch and the env again)."""


def subprocess_start_method() -> str:
    """How worker processes start: forkserver where there is one (its processes fork from a
    clean one that has imported ``WORKER_MODULES``, before it starts), else spawn; never fork
    (a forked copy of torch and numba thread pools can hang)."""
    import multiprocessing as mp

    if "forkserver" not in mp.get_all_start_methods():
        return "spawn"
    mp.set_forkserver_preload(list(WORKER_MODULES))   # no effect once the forkserver runs
    return "forkserver"


def make_vec_env(env_config: dict, n_envs: int, env_id: str, *, masks_from_info: bool = False,
                 vec_env: str = "subproc", mixture: dict | None = None):
    """``n_envs`` training envs: the first half (rounded up) here and the rest in one worker
    process, at once (``vec_env="split"``, SplitVecEnv), in worker processes (``"subproc"``,
    SubprocVecEnv), in threads of this one (``"thread"``, ThreadVecEnv) or one after the other
    here (``"dummy"``, SequentialVecEnv; always for one env). With ``masks_from_info``,
    MaskablePPO's action masks come from the envs' infos rather than one more call into every
    env per step (``training.vec_envs.ActionMasksFromInfo``). With ``mixture``, each env draws a
    scenario per episode (:class:`EnvFactory`)."""
    from stable_baselines3.common.vec_env import SubprocVecEnv

    from training.vec_envs import SequentialVecEnv

    kind = TRAINING_SCHEMA["vec_env"].parse(vec_env, "training.vec_env")
    if n_envs == 1 or kind == "dummy":
        envs = SequentialVecEnv([EnvFactory(env_config, False, env_id, mixture) for _ in range(n_envs)])
    elif kind == "split":
        from training.split_vec_env import SplitVecEnv
        local = (n_envs + 1) // 2
        envs = SplitVecEnv([EnvFactory(env_config, False, env_id, mixture) for _ in range(local)],
                           [EnvFactory(env_config, True, env_id, mixture) for _ in range(n_envs - local)],
                           start_method=subprocess_start_method())
    elif kind == "thread":
        from training.vec_envs import ThreadVecEnv
        envs = ThreadVecEnv([EnvFactory(env_config, False, env_id, mixture) for _ in range(n_envs)])
    else:
        envs = SubprocVecEnv([EnvFactory(env_config, True, env_id, mixture) for _ in range(n_envs)],
                             start_method=subprocess_start_method())
    if masks_from_info:
        from training.vec_envs import ActionMasksFromInfo
        envs = ActionMasksFromInfo(envs)
    return envs


@contextlib.contextmanager
def distribution_checks_off() -> Iterator[None]:
    """torch.distributions' argument checks off meanwhile: on these small networks re-checking
    every step's logits and samples costs about a third of a policy step, and changes no result."""
    from torch.distributions import Distribution

    before = Distribution._validate_args  # torch has no public getter of the default
    Distribution.set_default_validate_args(False)
    try:
        yield
    finally:
        Distribution.set_default_validate_args(before)


def policy_kwargs_for_sb3(policy_kwargs: dict | None) -> dict | None:
    """The YAML policy_kwargs with the activation's name replaced by the torch class."""
    if not policy_kwargs:
        return policy_kwargs
    out = dict(policy_kwargs)
    if isinstance(out.get("activation_fn"), str):
        import torch.nn as nn
        out["activation_fn"] = getattr(nn, ACTIVATIONS[out["activation_fn"]])
    return out


# --- evaluation during training -----------------------------------------------------------------

def evaluate_model(model, env_config: dict, seeds: Sequence[int], deterministic: bool, env_id: str) -> dict:
    """Drive the seeds with ``model`` (its native actions); the means its simulator's adapter
    measures: mean speed [mph], incidents, reward and more per episode."""
    from agents.ppo import PpoAgent
    from training.bridges import adapter_for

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
    from envs.scenarios import get_scenario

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
    from agents.ppo import PpoAgent
    from training.bridges import adapter_for

    started = time.perf_counter()
    agent = PpoAgent(path, deterministic=deterministic)
    parts = [(name, adapter_for(env_id).evaluate_policy(agent, config, seeds)) for name, config, seeds in plan]
    return merge_evaluations(parts), time.perf_counter() - started


EVALUATION_NICENESS = 19
"""The evaluation process yields the cores to the training: it runs when the trainer's
processes wait (their gradient updates leave the env worker idle), instead of slowing them."""


def start_evaluation_process() -> None:
    """The evaluation process's set-up: Ctrl-C is the trainer's to handle; the lowest CPU
    priority (:data:`EVALUATION_NICENESS`); one thread; no torch.distributions checks (see
    :func:`distribution_checks_off`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(os, "nice"):
        os.nice(EVALUATION_NICENESS)
    limit_threads()
    from torch.distributions import Distribution
    Distribution.set_default_validate_args(False)


def _better(a: dict, b: dict | None) -> bool:
    """Fewer incidents per episode first, then a higher mean speed."""
    if b is None:
        return True
    return (a["incidents"], -a["mean_speed_mph"]) < (b["incidents"], -b["mean_speed_mph"])


# --- the run ------------------------------------------------------------------------------------

class Run:
    """The run folder and the bookkeeping that must survive a Ctrl-C."""

    def __init__(self, out: Path, cfg: dict, env_id: str) -> None:
        self.out, self.cfg, self.env_id = out, cfg, env_id
        self.history: list[dict] = []
        self.best: dict | None = None
        self.start = time.perf_counter()
        self.eval_time = 0.0           # s the training waited for evaluations (and saved their snapshots)
        self.eval_process_time = 0.0   # s the evaluations took in their own process
        self.interrupted = False
        self.imitation: dict | None = None   # the warm start's (training.imitation.warm_start)

    def metrics(self, timesteps: int) -> dict:
        wall = time.perf_counter() - self.start
        train_wall = max(wall - self.eval_time, 1e-9)
        t = self.cfg["training"]
        return {
            "algo": self.cfg["algo"], "env_id": self.env_id, "timesteps": int(timesteps),
            "timesteps_requested": t["timesteps"],
            "n_envs": t["n_envs"], "seed": t["seed"], "wall_time": wall, "eval_wall_time": self.eval_time,
            "eval_process_time": self.eval_process_time,
            "steps_per_second": timesteps / train_wall, "interrupted": self.interrupted,
            "eval_seeds": [t["eval_seed"] + i for i in range(t["eval_episodes"])] if t["eval_freq"] else [],
            "eval_history": self.history, "best": self.best,
            **({"imitation": self.imitation} if self.imitation else {}),
        }

    def write_metrics(self, timesteps: int) -> dict:
        m = self.metrics(timesteps)
        (self.out / "metrics.json").write_text(json.dumps(m, indent=2) + "\n", encoding="utf-8")
        return m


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

    def __init__(self, run: Run, on_result: Callable[[dict], None]) -> None:
        import tempfile

        t = run.cfg["training"]
        self.run, self.on_result = run, on_result
        self.seeds = [t["eval_seed"] + i for i in range(t["eval_episodes"])]
        self.deterministic = t["deterministic_eval"]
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
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor
            self._pool = ProcessPoolExecutor(1, mp_context=mp.get_context(subprocess_start_method()),
                                             initializer=start_evaluation_process)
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
        from concurrent.futures.process import BrokenProcessPool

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
        if _better(res, self.run.best):
            self.run.best = res
            shutil.copyfile(snapshot, self.run.out / "best.zip")
        snapshot.unlink()
        self.run.write_metrics(self._model.num_timesteps)
        self.on_result(res)


def _callbacks(run: Run, model_holder: dict, progress: bool):
    from stable_baselines3.common.callbacks import BaseCallback

    t = run.cfg["training"]

    class Evaluate(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next_at = t["eval_freq"]

        def record(self, res: dict) -> None:
            for key in ("mean_speed_mph", "incidents", "reward", "collisions", "overrides"):
                if key in res:
                    self.logger.record(f"eval/{key}", res[key])
            model_holder["last_eval"] = res

        def _on_training_start(self) -> None:
            if t["eval_freq"]:
                evaluations.submit(self.model, self.num_timesteps)

        def _on_step(self) -> bool:
            if not t["eval_freq"]:
                return True
            evaluations.poll()
            if self.num_timesteps >= self.next_at:
                while self.next_at <= self.num_timesteps:
                    self.next_at += t["eval_freq"]
                evaluations.submit(self.model, self.num_timesteps)
            return True

    evaluate = Evaluate()
    evaluations = Evaluations(run, evaluate.record)
    cbs = [evaluate, _progress_callback(run, model_holder, progress)]
    if t["checkpoint_freq"]:
        from stable_baselines3.common.callbacks import CheckpointCallback
        cbs.append(CheckpointCallback(save_freq=max(t["checkpoint_freq"] // t["n_envs"], 1),
                                      save_path=str(run.out / "checkpoints"), name_prefix="model"))
    return cbs, evaluations


def _progress_callback(run: Run, model_holder: dict, progress: bool):
    """The callback that draws the progress bar (shown when ``progress``), with the last
    evaluation's speed and incidents; it puts its bar in ``model_holder["bar"]``."""
    from stable_baselines3.common.callbacks import BaseCallback

    t = run.cfg["training"]

    class Progress(BaseCallback):
        def _on_training_start(self) -> None:
            from tqdm import tqdm
            self.bar = tqdm(total=t["timesteps"], unit="step", desc=f"train {run.cfg['algo']}",
                            disable=not progress, dynamic_ncols=True)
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


def prepare_out(out: str | os.PathLike, overwrite: bool) -> Path:
    """The run folder: one that can be written (:func:`training.outputs.check_folder`); refuses to
    mix a new run into an old one unless ``overwrite``. Creates nothing."""
    path = check_folder(out, "--out")
    if path.is_dir() and any(path.iterdir()):
        if not overwrite:
            raise ConfigError(f"--out: {str(path)!r} already holds files; pick a new folder or pass --overwrite")
        for name in ("model.zip", "best.zip", "metrics.json", "learning_curve.png", "config.yaml", "warm_start.zip",
                     "demonstrations.npz"):
            (path / name).unlink(missing_ok=True)
        for name in ("checkpoints", "tb"):
            shutil.rmtree(path / name, ignore_errors=True)
    return path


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
    out_path.mkdir(parents=True, exist_ok=True)
    (out_path / "config.yaml").write_text(
        "# resolved by highway-loop train; re-run with: highway-loop train --config THIS_FILE\n"
        + yaml.safe_dump(cfg, sort_keys=False), encoding="utf-8")
    if not tb:
        print("highway-loop train: tensorboard is not installed; no TensorBoard logs", file=sys.stderr)
    return model


def _learn(model, run: Run, progress: bool, extra_callbacks: Sequence[Any]) -> None:
    """``model.learn`` with the run's callbacks; a Ctrl-C stops it (``run.interrupted``); the
    model saved, and its last evaluation done, either way."""
    from stable_baselines3.common.callbacks import CallbackList

    t = run.cfg["training"]
    holder: dict = {}
    callbacks, evaluations = _callbacks(run, holder, progress)
    finished = False
    try:
        run.start = time.perf_counter()
        try:
            with distribution_checks_off():
                model.learn(total_timesteps=t["timesteps"], callback=CallbackList(callbacks + list(extra_callbacks)),
                            tb_log_name=run.cfg["algo"], progress_bar=False)
        except KeyboardInterrupt:
            run.interrupted = True
            if "bar" in holder:
                holder["bar"].close()
            print(f"\nhighway-loop train: interrupted at {model.num_timesteps} timesteps; saving", file=sys.stderr)
        model.save(run.out / "model.zip")
        if t["eval_freq"] and not run.interrupted and evaluations.last_submitted != model.num_timesteps:
            evaluations.submit(model, model.num_timesteps)
        finished = True
    finally:
        evaluations.close(wait=finished)


def train(cfg: dict, out: str | os.PathLike, *, overwrite: bool = False, progress: bool | None = None,
          extra_callbacks: Sequence[Any] = ()) -> dict:
    """Train with the resolved ``cfg`` (see :func:`resolve_config`) into the folder ``out``.

    Returns the metrics written to ``metrics.json``. A KeyboardInterrupt (Ctrl-C) stops the
    learner and saves the model, metrics and curve it has.
    """
    from training.bridges import ENV_IDS, adapter_for

    limit_threads()
    if progress is None:
        progress = sys.stderr.isatty()
    t, algo = cfg["training"], cfg["algo"]
    env_id = cfg.get("env_id", ENV_IDS[0])
    adapter = adapter_for(env_id)
    adapter.check_algorithm(algo, f"--algo {algo}")
    out_path = prepare_out(out, overwrite)
    vec_env = make_vec_env(cfg["env"], t["n_envs"], env_id, masks_from_info=algo == "maskable_ppo",
                           vec_env=t["vec_env"], mixture=cfg.get("mixture"))
    try:
        model = _build_model(cfg, vec_env, out_path)
        run = Run(out_path, cfg, env_id)
        if cfg.get("imitation"):
            from training.imitation import warm_start
            run.imitation = warm_start(model, cfg, out_path, progress)
        _learn(model, run, progress, extra_callbacks)
        if run.best is None and t["eval_freq"] == 0:
            shutil.copyfile(out_path / "model.zip", out_path / "best.zip")
        metrics = run.write_metrics(model.num_timesteps)
        if run.history:
            from training.evaluation.report import plot_learning_curve
            plot_learning_curve(run.history, out_path / "learning_curve.png",
                                title=f"{algo} on {env_id}, seed {t['seed']}",
                                best_timesteps=None if run.best is None else run.best["timesteps"],
                                incidents_label=f"{adapter.incidents_name} / episode")
        return metrics
    finally:
        try:
            vec_env.close()
        except (EOFError, BrokenPipeError, ConnectionResetError):  # workers already gone
            pass
