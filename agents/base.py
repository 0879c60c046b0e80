"""The agent protocol every driver follows, so the harness treats them all alike."""

from __future__ import annotations

from typing import Any, Mapping, Protocol, runtime_checkable

import numpy as np

from envs.planning.behaviour import Behaviour


@runtime_checkable
class Agent(Protocol):
    """A driver: ``reset(seed)`` before an episode, then ``act(obs, info)`` every decision."""

    name: str

    def reset(self, seed: int | None = None) -> None: ...

    def act(self, obs: np.ndarray, info: dict) -> Behaviour: ...


class RuleBasedAgent:
    """A driver that decides from ``info`` alone: subclasses give ``configure`` and ``decide``.

    ``configure(overrides) -> dict`` merges keyword overrides over the driver's YAML defaults
    (raising ValueError naming a bad key); ``decide(info)`` returns a decision with a
    ``behaviour``, kept as ``last_decision`` for inspection.
    """

    name = "rule-based"

    def __init__(self, config: Mapping[str, Any] | None = None, **kwargs: Any) -> None:
        overrides = dict(config or {})
        overrides.update(kwargs)
        self.config = self.configure(overrides)
        self.last_decision = None

    @staticmethod
    def configure(overrides: Mapping[str, Any]) -> dict:
        raise NotImplementedError

    def decide(self, info: Mapping[str, Any]):
        raise NotImplementedError

    def reset(self, seed: int | None = None) -> None:
        self.last_decision = None

    def act(self, obs: np.ndarray, info: dict) -> Behaviour:
        self.last_decision = self.decide(info)
        return self.last_decision.behaviour
