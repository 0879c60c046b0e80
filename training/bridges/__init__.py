"""The simulators that training and evaluation drive, each behind one :class:`EnvAdapter`.

``base.py`` defines the interface; ``highway_loop.py`` implements it for this project's
HighwayLoop-v0, ``highway_env.py`` for highway-env (``highway-v0``, ``highway-fast-v0``) through
a bridge that shows highway-env the way our drivers see HighwayLoop-v0 (later: the Udacity
simulator). :func:`adapter_for` is the one place that chooses by env id.
"""

from __future__ import annotations

from envs.config import ConfigError
from training.bridges.base import EnvAdapter
from training.bridges.highway_env import HIGHWAY_ENVS, HighwayEnvAdapter
from training.bridges.highway_loop import HighwayLoopAdapter

ADAPTERS: dict[str, EnvAdapter] = {HighwayLoopAdapter.env_id: HighwayLoopAdapter(),
                                   **{env_id: HighwayEnvAdapter(env_id) for env_id in HIGHWAY_ENVS}}
ENV_IDS = tuple(ADAPTERS)  # the first is the default


def adapter_for(env_id: str) -> EnvAdapter:
    """The adapter of ``env_id``; ConfigError naming the ids there are."""
    try:
        return ADAPTERS[env_id]
    except KeyError:
        raise ConfigError(f"--env must be one of {', '.join(ENV_IDS)}; got {env_id!r}") from None


__all__ = ["ADAPTERS", "ENV_IDS", "EnvAdapter", "adapter_for"]
