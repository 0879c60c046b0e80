"""Training across the suite: an env that draws one scenario of ``configs/scenarios.yaml`` per episode.

A policy trained on medium traffic alone learns the one density where every driver is within
1 mph of the ceiling. :class:`ScenarioMixtureEnv` draws, at every ``reset``, a scenario from a
weighted mixture and a density scale from a list, and runs the episode on a
:class:`~envs.env.HighwayLoopEnv` of that variant (built once, on its first draw, and kept)::

    env = ScenarioMixtureEnv({"scenarios": {"medium": 1, "heavy": 2, "cut-ins": 1},
                              "density_scales": [0.8, 1.0, 1.2]},
                             overrides={"laps": 5, "time_limit": 240.0})
    obs, info = env.reset(seed=3)     # info["scenario"], info["density_scale"] say which

The mixture's config (``MIXTURE_SCHEMA``, the ``mixture`` section of a training config):

``scenarios``       a list of scenario names (equal weights) or a mapping name -> weight (> 0)
``density_scales``  factors on the scenario's traffic density, one drawn per episode (uniformly)

``overrides`` are env keys merged over every scenario's config (the training config's ``env``
section: episode length, reward weights...), key by key, so ``{"traffic": {"density": 10}}``
would keep a scenario's drivers. Every variant must give the same observation and action
spaces: a mixture whose spaces differ is refused at construction, naming the scenarios.

Seeding: ``reset(seed=s)`` seeds the env's generator with ``s``; it draws the variant and the
episode's own seed, so the same seed gives the same episode, bit for bit, and a reset without a
seed continues the sequence (as a vector env's automatic resets do). Episode seeds are drawn in
``[EPISODE_SEEDS[0], EPISODE_SEEDS[1])``, far above the seeds evaluations use (10000+ during
training, 30000+ for tuning and the reports), so training never replays an evaluation episode.
"""

from __future__ import annotations

from typing import Any, Mapping

import gymnasium as gym
import numpy as np

from envs.config import env_config
from envs.env import HighwayLoopEnv
from envs.errors import ConfigError
from envs.schema import free, numbers, resolve
from envs.scenarios import Scenario, load_suite, overlay
from envs.sim.traffic_config import resolve_traffic_config, traffic_settings

EPISODE_SEEDS = (1_000_000, 2**31 - 1)
"""The range ``[low, high)`` of the seeds of a mixture's episodes (apart from every evaluation's)."""

MIXTURE_DEFAULTS: dict[str, Any] = {"scenarios": None, "density_scales": [1.0]}


def _scenario_weights(value: Any, cfg: Mapping[str, Any]) -> str | None:
    """A non-empty list of known scenario names, or a mapping of them to weights > 0."""
    known = load_suite().scenarios
    if isinstance(value, (list, tuple)):
        names, weights = list(value), [1.0] * len(value)
    elif isinstance(value, Mapping):
        names, weights = list(value), list(value.values())
    else:
        return f"must be a list of scenario names or a mapping name -> weight, got {value!r}"
    if not names:
        return "name at least one scenario"
    for name in names:
        if name not in known:
            return f"unknown scenario {name!r}; configs/scenarios.yaml has {', '.join(known)}"
    if len(set(names)) != len(names):
        return f"a scenario is named twice in {names}"
    for name, weight in zip(names, weights, strict=True):
        if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not np.isfinite(weight) or weight <= 0:
            return f"the weight of {name!r} must be a finite number > 0, got {weight!r}"
    return None


MIXTURE_SCHEMA = {
    "scenarios": free(check=_scenario_weights),
    "density_scales": numbers(gt=0, why="factors on the scenario's traffic density, e.g. [0.8, 1.0, 1.2]"),
}
"""Every key of a mixture's config (the ``mixture`` section of a training config)."""


def resolve_mixture(mixture: Mapping[str, Any], where: str = "mixture") -> dict:
    """The checked mixture config: ``scenarios`` as a mapping name -> weight (floats), the
    density scales as floats. ConfigError naming ``where.<key>``."""
    if not isinstance(mixture, Mapping):
        raise ConfigError(f"{where}: must be a mapping with scenarios and density_scales, got {mixture!r}")
    cfg = resolve(MIXTURE_DEFAULTS, mixture, MIXTURE_SCHEMA, where=where)
    if cfg["scenarios"] is None:
        raise ConfigError(f"{where}.scenarios: name the scenarios to train on (a list, or name -> weight)")
    scenarios = cfg["scenarios"]
    weights = scenarios if isinstance(scenarios, Mapping) else dict.fromkeys(scenarios, 1.0)
    return {"scenarios": {name: float(w) for name, w in weights.items()},
            "density_scales": [float(x) for x in cfg["density_scales"]]}


def variant_overrides(scenario: Scenario, scale: float, overrides: Mapping[str, Any] | None) -> dict:
    """The env overrides of ``scenario`` with ``overrides`` merged in and its traffic density
    times ``scale`` (a preset name becomes ``{"preset": name, "density": ...}``)."""
    merged = scenario.overrides(overrides)
    if scale == 1.0:
        return merged
    if merged.get("vehicles_count") is not None:
        merged["vehicles_count"] = int(round(merged["vehicles_count"] * scale))
        return merged
    traffic = merged.get("traffic", env_config()["traffic"])
    density = traffic_settings(traffic)["density"]
    traffic = {"preset": traffic} if isinstance(traffic, str) else traffic
    merged["traffic"] = overlay(traffic, {"density": density * scale})
    return merged


class ScenarioMixtureEnv(gym.Env):
    """One episode per reset on a scenario (and density scale) drawn from ``mixture``.

    ``mixture``: the mixture config (see the module; checked by :func:`resolve_mixture`);
    ``overrides``: env keys merged over every scenario. ``info`` of every step and reset holds
    the sub-env's entries plus ``scenario`` (its name) and ``density_scale``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, mixture: Mapping[str, Any], overrides: Mapping[str, Any] | None = None,
                 render_mode: str | None = None) -> None:
        cfg = resolve_mixture(mixture)
        suite = load_suite()
        self.names = list(cfg["scenarios"])
        weights = np.array([cfg["scenarios"][n] for n in self.names], dtype=float)
        self.weights = weights / weights.sum()
        self.density_scales = list(cfg["density_scales"])
        self.render_mode = render_mode
        self._configs: dict[tuple[int, int], dict] = {}
        for i, name in enumerate(self.names):
            for j, scale in enumerate(self.density_scales):
                try:
                    self._configs[i, j] = env_config(variant_overrides(suite.scenarios[name], scale, overrides))
                except ConfigError as err:
                    raise ConfigError(f"mixture: scenario {name!r} at density scale {scale:g}: {err}") from None
        self._envs: dict[tuple[int, int], HighwayLoopEnv] = {}
        self._check_variants()
        self.current: tuple[int, int] = (0, 0)

    def _check_variants(self) -> None:
        """Every scenario's spaces are the first one's, and every variant's cars fit on its road."""
        first = self._variant((0, 0))
        self.observation_space, self.action_space = first.observation_space, first.action_space
        for i, name in enumerate(self.names):
            env = self._variant((i, 0))
            if env.observation_space != self.observation_space or env.action_space != self.action_space:
                raise ConfigError(f"mixture.scenarios: {name!r} gives observations {env.observation_space} and "
                                  f"actions {env.action_space}, {self.names[0]!r} {self.observation_space} and "
                                  f"{self.action_space}; a mixture's scenarios must share their spaces")
            for j, scale in enumerate(self.density_scales):
                cfg = self._configs[i, j]
                try:
                    resolve_traffic_config(cfg["traffic"], cfg["vehicles_count"], env.road.length, env.road.lanes)
                except ConfigError as err:
                    raise ConfigError(f"mixture: scenario {name!r} at density scale {scale:g}: {err}") from None

    def _variant(self, key: tuple[int, int]) -> HighwayLoopEnv:
        if key not in self._envs:
            self._envs[key] = HighwayLoopEnv(config=self._configs[key], render_mode=self.render_mode)
        return self._envs[key]

    @property
    def env(self):
        """The HighwayLoopEnv of the current episode."""
        return self._variant(self.current)

    @property
    def config(self) -> dict:
        """The resolved env config of the current episode."""
        return self._configs[self.current]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        scenario = int(rng.choice(len(self.names), p=self.weights))
        scale = int(rng.integers(len(self.density_scales)))
        episode_seed = int(rng.integers(*EPISODE_SEEDS))
        self.current = (scenario, scale)
        obs, info = self.env.reset(seed=episode_seed, options=options)
        return obs, self._tagged(info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, self._tagged(info)

    def action_masks(self) -> np.ndarray:
        """The current episode's :meth:`HighwayLoopEnv.action_masks` (MaskablePPO's convention)."""
        return self.env.action_masks()

    def render(self):
        return self.env.render()

    def close(self) -> None:
        for env in self._envs.values():
            env.close()

    def _tagged(self, info: dict) -> dict:
        info["scenario"] = self.names[self.current[0]]
        info["density_scale"] = self.density_scales[self.current[1]]
        return info
