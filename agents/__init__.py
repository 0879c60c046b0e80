"""Drivers: ``agents.make(name, **kwargs)`` returns one with ``reset(seed)`` and ``act(obs, info)``.

``ppo``, ``maskable_ppo``, ``dqn`` and ``a2c`` take the model file, ``path=``, and optionally the
env they will drive, ``env=``, whose spaces the model's must match (see :mod:`agents.ppo`).
``lookahead``, the privileged search reference (:mod:`agents.lookahead`), searches copies of the
env it drives: ``env=``, or ``bind(env)`` as the harness does.
"""

from __future__ import annotations

import inspect

from agents.base import Agent
from agents.baselines import IdmAgent, RandomAgent
from agents.fsm import FsmAgent
from agents.lookahead import LookaheadAgent
from agents.mobil import MobilAgent
from envs.errors import ConfigError

from agents.ppo import A2cAgent, DqnAgent, MaskablePpoAgent, PpoAgent  # light: SB3 and torch load with a model

_REGISTRY = {"a2c": A2cAgent, "dqn": DqnAgent, "fsm": FsmAgent, "idm": IdmAgent, "lookahead": LookaheadAgent,
             "maskable_ppo": MaskablePpoAgent, "mobil": MobilAgent, "ppo": PpoAgent, "random": RandomAgent}
MODEL_AGENTS = ("ppo", "maskable_ppo", "dqn", "a2c")
"""The drivers that take a trained model: ``make(name, path="runs/NAME/best.zip")``."""


def available() -> list[str]:
    """Names ``make`` accepts."""
    return sorted(_REGISTRY)


def make(name: str, **kwargs) -> Agent:
    """A driver by name (see :func:`available`); ConfigError (a ValueError) naming the choices, or
    the argument the driver does not take, otherwise."""
    try:
        cls = _REGISTRY[name]
    except (KeyError, TypeError):
        raise ConfigError(f"unknown agent {name!r}; choose one of {', '.join(available())}") from None
    try:
        inspect.signature(cls).bind(**kwargs)
    except TypeError as err:
        raise ConfigError(f"agents.make({name!r}): {err}") from None
    return cls(**kwargs)


__all__ = ["Agent", "make", "available", "MODEL_AGENTS"]
