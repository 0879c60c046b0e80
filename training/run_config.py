"""A training run's config: its schemas (``RUN_SCHEMA``, ``TRAINING_SCHEMA``, the algorithms'
hyper-parameters) and :func:`resolve_config`, which checks a config file with the command line's
overrides before any env or learner starts.

The config is checked the way every config of the project is, by ``envs.config.resolve`` against
a schema: ``RUN_SCHEMA`` for the file's top level, ``TRAINING_SCHEMA`` for the ``training``
section (over the defaults file's), ``hyper_schema(algo)`` for the hyper-parameters (over the
constructor's own defaults: ``HYPER_SCHEMA`` for PPO and MaskablePPO, ``A2C_SCHEMA``,
``DQN_SCHEMA``), the simulator's adapter for the ``env`` section. Bad keys and values raise
``envs.config.ConfigError`` naming the dotted key: ``training.n_envs: must be an integer >= 1,
got 0``.
"""

from __future__ import annotations

import inspect
from typing import Any, Iterable, Mapping, Sequence

from envs.config import (ConfigError, Spec, choice, flag, free, integer, load_yaml, mapping, number, numbers, require,
                         resolve, text)
from envs.mixture import ScenarioMixtureEnv, resolve_mixture
from envs.scenarios import load_suite
from training.bridges import ENV_IDS, adapter_for
from training.imitation import resolve_imitation
from training.overrides import assign, parse_assignments, read_yaml_file
from training.periodic_evaluation import BEST_BY
from training.training_envs import ACTIVATIONS, VEC_ENVS, training_seed  # noqa: F401 - also the config's names

ALGOS = ("ppo", "maskable_ppo", "dqn", "a2c")
ON_POLICY = ("ppo", "maskable_ppo", "a2c")
"""The algorithms that learn from rollouts of ``n_steps`` per env (DQN learns from a replay buffer)."""
POLICIES = ("MlpPolicy",)
# keyword arguments of PPO that the trainer sets itself
RESERVED = ("policy", "env", "tensorboard_log", "verbose", "seed", "device", "_init_setup_model",
            "rollout_buffer_class", "replay_buffer_class")


# --- the schemas of a training config -----------------------------------------------------------

def _known_env_id(value: str, cfg: Mapping[str, Any]) -> str | None:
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


def _training_seeds_in_train(seed: int, cfg: Mapping[str, Any]) -> str | None:
    """The training envs' seeds (``training_seed(seed) ..``, n_envs of them) lie in the train split."""
    first, last = load_suite().splits["train"]
    if seed + cfg["n_envs"] - 1 > last - first:
        return (f"the training envs' seeds {first + seed}..{first + seed + cfg['n_envs'] - 1} leave the train "
                f"split ({first}..{last})")
    return None


def _eval_seeds_in_validation(eval_seed: int, cfg: Mapping[str, Any]) -> str | None:
    """The periodic evaluation plays only validation seeds, of every scenario it may run."""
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
    "best_by": choice(*BEST_BY),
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
    if env_id is not None:
        adapter_for(env_id)
    cfg = _run_of(load_config_file(config_file, algo, env_id), algo, env_id, config_file)
    algo, env_id = cfg["algo"], cfg["env_id"]
    _apply_overrides(cfg, algo, hyperparameter_names(algo), sets, env_sets, training)
    cfg["policy"] = RUN_SCHEMA["policy"].parse(cfg["policy"], "policy")
    defaults = load_config_file(None, algo, env_id)["training"]
    cfg["training"] = resolve(defaults, cfg["training"], TRAINING_SCHEMA, where="training")
    if cfg["training"]["best_by"] == "score" and env_id != ENV_IDS[0]:
        raise ConfigError(f"training.best_by: the benchmark score is HighwayLoop-v0's; use speed with --env {env_id}")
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


