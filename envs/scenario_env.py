"""The entry point of the scenarios' Gymnasium ids (``HighwayLoop-<name>-v<version>``).

:func:`envs.scenarios.register_scenarios` registers the ids by this module's name, so Gymnasium
imports it — and with it the env and the simulator — at the first ``gymnasium.make`` of one,
never at ``import envs``.
"""

from __future__ import annotations

from typing import Any, Mapping

from envs.env import HighwayLoopEnv
from envs.scenarios import get_scenario


def make_env(scenario: str, config: Mapping[str, Any] | None = None,
             render_mode: str | None = None) -> HighwayLoopEnv:
    """A ``HighwayLoopEnv`` of the shipped scenario ``scenario`` with ``config`` merged over it
    (key by key into the scenario's nested dicts)."""
    return HighwayLoopEnv(config=get_scenario(scenario).overrides(config), render_mode=render_mode)
