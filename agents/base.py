"""The agent protocol every driver follows, so the harness treats them all alike."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from envs.behaviour import Behaviour


@runtime_checkable
class Agent(Protocol):
    """A driver: ``reset(seed)`` before an episode, then ``act(obs, info)`` every decision."""

    name: str

    def reset(self, seed: int | None = None) -> None: ...

    def act(self, obs: np.ndarray, info: dict) -> Behaviour: ...
