"""Baseline drivers: ``idm`` (adaptive cruise control only) and ``random`` (uniform behaviours).

Both drive through the same executor and safety filter as every other agent; ``random`` shows
what the filter alone keeps legal.
"""

from __future__ import annotations

import numpy as np

from envs.planning.behaviour import Behaviour


class IdmAgent:
    """Keeps its lane and follows its leader: the executor's ACC, never a lane change."""

    name = "idm"

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, obs: np.ndarray, info: dict) -> Behaviour:
        return Behaviour.ACC


class RandomAgent:
    """Uniform random behaviours, seeded by ``reset(seed)``."""

    name = "random"

    def __init__(self, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self._rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray, info: dict) -> Behaviour:
        return Behaviour(int(self._rng.integers(len(Behaviour))))
