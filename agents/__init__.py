"""Drivers: ``agents.make(name, **kwargs)`` returns one with ``reset(seed)`` and ``act(obs, info)``."""

from __future__ import annotations

from agents.base import Agent
from agents.baselines import IdmAgent, RandomAgent
from agents.fsm import FsmAgent
from agents.mobil import MobilAgent

from agents.ppo import PpoAgent  # noqa: E402  (light: SB3 and torch load with a model)
_REGISTRY = {"fsm": FsmAgent, "idm": IdmAgent, "mobil": MobilAgent, "ppo": PpoAgent, "random": RandomAgent}


def available() -> list[str]:
    """Names ``make`` accepts."""
    return sorted(_REGISTRY)


def make(name: str, **kwargs) -> Agent:
    """A driver by name (see :func:`available`); ValueError naming the choices otherwise."""
    try:
        cls = _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown agent {name!r}; choose one of {', '.join(available())}") from None
    return cls(**kwargs)


__all__ = ["Agent", "make", "available"]
