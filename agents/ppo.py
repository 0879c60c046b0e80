"""The ``ppo`` driver: a policy trained by ``highway-loop train`` (SB3 PPO, A2C or DQN, or
sb3-contrib MaskablePPO), loaded from its ``.zip``.

``agents.make("ppo", path="runs/a/best.zip")`` finds out which of the algorithms saved the
file (``agents.make("maskable_ppo", path=...)``, ``"dqn"``, ``"a2c"`` insist on theirs); a
MaskablePPO policy is given the env's ``info["action_mask"]`` at every decision. The model must have been trained on an
env with the same spaces: ``env=`` (or :meth:`PpoAgent.check_env`) compares the spaces in full,
shape, dtype and bounds, and says what differs; without it the first observation of every
episode is checked against the model's bounds. A model trained on the scene observation before it
carried the task (45 entries, ``observation.task_features: false``) reads the first 45 entries of
today's 55 (the task's 10 come last), so it still drives, blind to the task. Actions
are the policy's most likely behaviour (``deterministic=True``) unless asked otherwise. The torch
and SB3 imports happen when a model is loaded, so ``import agents`` stays light.

A policy trained on highway-env (``highway-loop train --env highway-fast-v0``) picks highway-env's
meta-actions, not behaviours: drive it with ``action(obs, info)`` (the plain integer) on
highway-env's own env. ``check_env`` tells a model of one simulator from the other by its
observation and action spaces.
"""

from __future__ import annotations

import json
import os
import warnings
import zipfile
from typing import Any

import numpy as np
from gymnasium import spaces

from envs.config import ConfigError
from envs.env import HighwayLoopEnv
from envs.planning.behaviour import Behaviour
from envs.task import TASK_FEATURES

ALGORITHMS = ("ppo", "maskable_ppo", "dqn", "a2c")
CLASS_NAMES = {"PPO": "ppo", "MaskablePPO": "maskable_ppo", "DQN": "dqn", "A2C": "a2c"}
"""The SB3 class name of each algorithm's model."""


def saved_algorithm(path: str, kind: str = "ppo") -> str:
    """``"ppo"``, ``"maskable_ppo"``, ``"dqn"`` or ``"a2c"``: which algorithm saved the SB3
    ``.zip`` at ``path`` (PPO and A2C share their policy class: PPO's model has a clip range).

    ValueError (naming the file, after ``kind``: the driver or option that asked) when it is
    missing, not a zip, or not an SB3 model.
    """
    if not os.path.isfile(path):
        raise ConfigError(f"{kind}: model file {path!r} does not exist")
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data").decode("utf-8"))
    except (zipfile.BadZipFile, KeyError, UnicodeDecodeError, json.JSONDecodeError, OSError) as err:
        raise ConfigError(f"{kind}: {path!r} is not a stable-baselines3 model .zip ({_first_line(err)})") from None
    policy = data.get("policy_class")
    module = policy.get("__module__", "") if isinstance(policy, dict) else ""
    if not module:
        raise ConfigError(f"{kind}: {path!r} names no policy class; is it a stable-baselines3 model?")
    if "maskable" in module:
        return "maskable_ppo"
    if "dqn" in module:
        return "dqn"
    return "ppo" if "clip_range" in data else "a2c"


def _first_line(err: BaseException) -> str:
    """An error's message cut to its first sentence of its first line: torch's unpickling errors
    run to a page of advice (``weights_only=False`` among it, which would load untrusted code)."""
    line = (str(err).strip().splitlines() or [""])[0]
    if "weights_only" in line or line.startswith("Weights only load failed"):
        return "the policy's weights do not load"
    return line.split(". ")[0][:200]


def no_schedule(progress_remaining: float) -> float:
    """The learning-rate and clip-range schedule of a loaded model that only acts: 0."""
    return 0.0


def _resolve(path: str) -> str:
    path = os.fspath(path)
    if not os.path.isfile(path) and os.path.isfile(path + ".zip"):
        return path + ".zip"
    return path


class PpoAgent:
    """Drives with a saved PPO / MaskablePPO policy.

    ``path``: the model ``.zip``; or ``model``: an SB3 model in memory (used by the trainer's
    periodic evaluation). ``algo``: when given (one of :data:`ALGORITHMS`), the file must hold
    that algorithm's model.

    ``copy.deepcopy`` and pickle give a driver that acts like the original: with
    ``deterministic=True`` (the default) the same action for the same observation and mask, bit
    for bit. With ``deterministic=False`` the policy samples from torch's global generator,
    which no copy of the driver owns.
    """

    def __init__(self, path: str | os.PathLike | None = None, *, model: Any = None, algo: str | None = None,
                 deterministic: bool = True, device: str = "cpu", env: Any = None) -> None:
        if (path is None) == (model is None):
            what = algo or "ppo"
            raise ConfigError(f"{what}: give the model file, agents.make({what!r}, path='runs/NAME/best.zip')")
        if algo is not None and algo not in ALGORITHMS:
            raise ConfigError(f"ppo: algo must be one of {', '.join(ALGORITHMS)}, got {algo!r}")
        self.deterministic = bool(deterministic)
        if model is not None:
            self.model = model
            self.algo = CLASS_NAMES.get(type(model).__name__, "ppo")
            self.path = None
        else:
            self.path = _resolve(path)
            found = saved_algorithm(self.path, algo or "ppo")
            if algo is not None and algo != found:
                raise ConfigError(f"{algo}: {self.path!r} holds a {found} model, not a {algo} one; "
                                  f"name it as one: {found}={self.path}")
            self.algo = found
            self.model = self._load(self.path, found, device)
        self.name = self.algo
        self._shape = tuple(self.model.observation_space.shape)
        n = getattr(self.model.action_space, "n", None)
        if n != len(Behaviour):
            raise ConfigError(f"{self.name}: the model's action space is {self.model.action_space}, "
                              f"not Discrete({len(Behaviour)}) of HighwayLoop-v0")
        self._first_obs = True  # the first observation of an episode is checked against the model's space
        # actor-critic policies are stepped without SB3's predict machinery (the same actions)
        self._policy_step = None
        if self.algo in ("maskable_ppo", "ppo", "a2c"):
            from agents.policy_step import PolicyStep
            self.model.policy.set_training_mode(False)
            self._policy_step = PolicyStep(self.model.policy)
        if env is not None:
            self.check_env(env.observation_space, env.action_space, _env_name(env))

    @staticmethod
    def _load(path: str, algo: str, device: str):
        if algo == "maskable_ppo":
            from sb3_contrib import MaskablePPO as cls
        else:
            import stable_baselines3
            cls = getattr(stable_baselines3, {"ppo": "PPO", "dqn": "DQN", "a2c": "A2C"}[algo])
        # schedules are not needed to act; replacing them avoids unpickling closures, and a
        # module-level function (not a lambda) keeps the loaded model picklable
        custom = {"learning_rate": 0.0, "lr_schedule": no_schedule, "clip_range": no_schedule}
        try:
            with warnings.catch_warnings():   # torch's note on a damaged file's pickle protocol: the error says it
                warnings.filterwarnings("ignore", module="torch._weights_only_unpickler")
                return cls.load(path, device=device, custom_objects=custom)
        except Exception as err:  # torch, pickle and zip errors all mean "cannot use this file"
            raise ConfigError(f"{algo}: cannot load the model {path!r}: it is damaged or not saved by "
                              f"stable-baselines3 ({type(err).__name__}: {_first_line(err)})") from None

    def reset(self, seed: int | None = None) -> None:
        self._first_obs = True
        if not self.deterministic and seed is not None:
            self.model.set_random_seed(int(seed))

    def check_env(self, observation_space, action_space, env_name: str = "HighwayLoop-v0") -> None:
        """ConfigError, saying what differs and where the model seems to come from, unless it was
        trained on an env with these observation and action spaces (shape, dtype and bounds)."""
        own_obs, own_act = self.model.observation_space, self.model.action_space
        if own_obs == observation_space and own_act == action_space:
            return
        if own_act == action_space and _without_task(own_obs, observation_space):
            return  # a model from before the task features: it reads the scene's entries
        differs = "; ".join(d for d in (space_difference("observations", own_obs, observation_space),
                                        space_difference("actions", own_act, action_space)) if d)
        what = self.path or "the model"
        low, high = np.asarray(own_obs.low), np.asarray(own_obs.high)
        unbounded = bool(np.isinf(low).any() or np.isinf(high).any())   # highway-env's Kinematics space
        if env_name == "HighwayLoop-v0" and unbounded:
            hint = ("it looks like a policy trained on highway-env: evaluate it with --env highway-fast-v0 "
                    "(or the highway-env id it was trained on)")
        elif env_name != "HighwayLoop-v0" and not unbounded:
            hint = "it looks like a policy trained on HighwayLoop-v0: evaluate it without --env"
        else:
            hint = "evaluate it with the env and observation config it was trained on"
        raise ConfigError(f"{self.name}: {what} was trained with observations {own_obs} and actions {own_act}, "
                          f"but {env_name} gives observations {observation_space} and actions {action_space} "
                          f"({differs}); {hint}")

    def action(self, obs: np.ndarray, info: dict) -> int:
        """The policy's action as a plain integer: a behaviour on HighwayLoop-v0, a meta-action
        (LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER) for a policy trained on highway-env."""
        obs = np.asarray(obs)
        if obs.shape != self._shape and obs.ndim == 1 and obs.shape[0] == self._shape[0] + TASK_FEATURES \
                and _without_task(self.model.observation_space, None):
            obs = obs[:self._shape[0]]  # the scene's entries: the model was trained before the task's
        if obs.shape != self._shape:
            raise ConfigError(f"{self.name}: the model expects observations of shape {self._shape}, got "
                              f"{obs.shape}; evaluate it with the observation config it was trained on")
        if self._first_obs:
            self._check_first(obs)
        if self._policy_step is not None:
            import torch

            mask = info.get("action_mask") if self.algo == "maskable_ppo" else None
            with torch.no_grad():
                action, _, _ = self._policy_step(torch.as_tensor(obs[None]),
                                                 None if mask is None else np.asarray(mask, bool)[None],
                                                 deterministic=self.deterministic, values=False)
            return int(action[0])
        action, _ = self.model.predict(obs, deterministic=self.deterministic)
        return int(np.asarray(action).reshape(-1)[0])

    def _check_first(self, obs: np.ndarray) -> None:
        """The first observation of an episode lies inside the model's observation space (an env
        with other bounds shows here when its spaces were not given to :meth:`check_env`)."""
        space = self.model.observation_space
        low, high = getattr(space, "low", None), getattr(space, "high", None)
        if low is not None and high is not None:
            outside = ~((obs >= low) & (obs <= high))
            if outside.any():
                k = np.unravel_index(int(np.argmax(outside)), obs.shape)
                where = k[0] if len(k) == 1 else k
                raise ConfigError(f"{self.name}: observation entry {where} is {float(obs[k]):g}, outside the model's "
                                  f"bounds [{float(low[k]):g}, {float(high[k]):g}] ({int(outside.sum())} of "
                                  f"{obs.size} entries are); "
                                  "the model was trained with another observation config")
        self._first_obs = False

    def act(self, obs: np.ndarray, info: dict) -> Behaviour:
        return Behaviour(self.action(obs, info))


class MaskablePpoAgent(PpoAgent):
    """``agents.make("maskable_ppo", path=...)``: a :class:`PpoAgent` whose file must hold a
    MaskablePPO model."""

    def __init__(self, path: str | os.PathLike | None = None, *, model: Any = None, deterministic: bool = True,
                 device: str = "cpu", env: Any = None) -> None:
        super().__init__(path, model=model, algo="maskable_ppo", deterministic=deterministic, device=device,
                         env=env)


class DqnAgent(PpoAgent):
    """``agents.make("dqn", path=...)``: a :class:`PpoAgent` whose file must hold an SB3 DQN model
    (its greedy action unless ``deterministic=False``, which takes DQN's exploration rate)."""

    def __init__(self, path: str | os.PathLike | None = None, *, model: Any = None, deterministic: bool = True,
                 device: str = "cpu", env: Any = None) -> None:
        super().__init__(path, model=model, algo="dqn", deterministic=deterministic, device=device, env=env)


class A2cAgent(PpoAgent):
    """``agents.make("a2c", path=...)``: a :class:`PpoAgent` whose file must hold an SB3 A2C model."""

    def __init__(self, path: str | os.PathLike | None = None, *, model: Any = None, deterministic: bool = True,
                 device: str = "cpu", env: Any = None) -> None:
        super().__init__(path, model=model, algo="a2c", deterministic=deterministic, device=device, env=env)


def _without_task(model_space: Any, env_space: Any) -> bool:
    """Whether a model of ``model_space`` is a scene model from before the task features, and
    ``env_space`` (None: any) the same scene with them."""
    if not (isinstance(model_space, spaces.Box) and len(model_space.shape) == 1
            and np.all(model_space.low == -1.0) and np.all(model_space.high == 1.0)):
        return False
    if env_space is None:
        return True
    n = model_space.shape[0] + TASK_FEATURES
    return env_space == spaces.Box(-1.0, 1.0, (n,), model_space.dtype)


def _env_name(env: Any) -> str:
    """The env's id for messages and hints: its spec's, else HighwayLoop-v0 for the bare class."""
    spec = getattr(env, "spec", None) or getattr(getattr(env, "unwrapped", env), "spec", None)
    if getattr(spec, "id", None):
        return spec.id
    return "HighwayLoop-v0" if isinstance(getattr(env, "unwrapped", env), HighwayLoopEnv) else type(env).__name__


def space_difference(what: str, model_space: Any, env_space: Any) -> str:
    """What differs between the model's space and the env's, in words ("" when they are equal):
    the kind, the shape, the dtype, the number of actions, or the bounds (the first entry that
    differs, and how many do)."""
    if model_space == env_space:
        return ""
    if type(model_space) is not type(env_space):
        return f"{what}: the env's space is a {type(env_space).__name__}, the model's a {type(model_space).__name__}"
    if hasattr(env_space, "n") and not hasattr(env_space, "low"):
        return f"{what}: the env has {env_space.n}, the model {model_space.n}"
    if tuple(model_space.shape) != tuple(env_space.shape):
        return f"{what}: shape {tuple(env_space.shape)} in the env, {tuple(model_space.shape)} in the model"
    if hasattr(env_space, "low"):
        for bound in ("low", "high"):
            mine, theirs = np.asarray(getattr(model_space, bound)), np.asarray(getattr(env_space, bound))
            differ = mine != theirs
            if differ.any():
                k = np.unravel_index(int(np.argmax(differ)), differ.shape)
                where = k[0] if len(k) == 1 else k
                return (f"{what}: the {bound} bound differs at {int(differ.sum())} of {differ.size} entries, "
                        f"e.g. entry {where}: {float(theirs[k]):g} in the env, {float(mine[k]):g} in the model")
    if getattr(model_space, "dtype", None) != getattr(env_space, "dtype", None):
        return f"{what}: dtype {env_space.dtype} in the env, {model_space.dtype} in the model"
    return f"{what}: {env_space} in the env, {model_space} in the model"
