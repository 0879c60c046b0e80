"""The training envs: the env factory that a worker process calls (:class:`EnvFactory`, seeds
kept in the ``train`` split) and the vector env of ``training.vec_env`` (:func:`make_vec_env`);
and two torch settings of the learner (:func:`distribution_checks_off`,
:func:`policy_kwargs_for_sb3`). The worker processes themselves are training/processes.py's.
"""

from __future__ import annotations

import contextlib
import signal
from typing import Iterator

import gymnasium

from envs.config import ConfigError, choice
from envs.mixture import ScenarioMixtureEnv
from envs.scenarios import load_suite
from training.bridges import ENV_IDS, adapter_for
from training.processes import limit_threads, subprocess_start_method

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
ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU"}
"""The activations a config may name (``policy_kwargs.activation_fn``), by their torch class."""


def training_seed(seed: int) -> int:
    """The seed a training env is reset with when the trainer asks for ``seed`` (SB3 seeds env i
    with ``training.seed + i``): the same offset into the ``train`` split of the scenarios
    (``envs.scenarios``), so that training never plays an episode of another split."""
    first, last = load_suite().splits["train"]
    if not 0 <= seed <= last - first:
        raise ConfigError(f"training.seed: the training envs' seed {seed} leaves the train split "
                          f"({first}..{last} is {first} + 0..{last - first})")
    return first + seed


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
            return Monitor(TrainingInfo(ScenarioMixtureEnv(self.mixture, self.config)))
        env = adapter_for(self.env_id).make_env(self.config)
        return Monitor(TrainingInfo(TrainSplitSeeds(env) if self.env_id == ENV_IDS[0] else env))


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

    kind = choice(*VEC_ENVS).parse(vec_env, "training.vec_env")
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


