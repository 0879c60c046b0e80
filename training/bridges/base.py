"""The interface between training / evaluation and one family of simulators: :class:`EnvAdapter`.

Everything that differs between HighwayLoop-v0 and highway-env — which config it takes and how
that is checked, which env a policy trains on, how one episode of a driver is run and what it
measures, which tables and plots report it, which algorithms it allows — sits behind this
interface. ``training.bridges.adapter_for(env_id)`` picks the implementation once; the trainer,
the evaluation harness and the CLI only call it.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from typing import Any, Iterable, Mapping, Sequence

import gymnasium as gym

from envs.config import ConfigError

# metric key -> (table label, format spec)
MetricSpec = Mapping[str, tuple[str, str]]
# (heading, metric keys) per table of the summary
TableSpec = Sequence[tuple[str, Sequence[str]]]


class EnvAdapter(ABC):
    """One simulator family as the trainer, the evaluation harness and the CLI see it.

    Attributes an implementation sets:

    ``env_id``          the Gymnasium id this adapter drives
    ``family``          the family's name; configs of one family share their ``env`` keys
    ``algorithms``      training algorithms (and model kinds of ``--agents``) it allows
    ``incidents_name``  what a policy's ``incidents`` count there ("incidents", "collisions")
    ``reward_format``   format spec of a mean episode return in printed lines
    ``metrics``         the report's metrics: key -> (label, format)
    ``tables``          the report's tables: (heading, metric keys)
    ``iqm_metrics``     the metrics with an interquartile-mean row
    ``note``            the report's sentence on what the cells mean there
    """

    env_id: str
    family: str
    algorithms: tuple[str, ...]
    incidents_name: str
    reward_format: str
    metrics: MetricSpec
    tables: TableSpec
    iqm_metrics: tuple[str, ...]
    note: str

    # --- configuration ----------------------------------------------------------------------

    @abstractmethod
    def training_defaults(self, algo: str) -> str:
        """The file in ``configs/`` holding the training defaults of ``algo`` (one it allows) here."""

    def check_algorithm(self, algo: str, where: str) -> None:
        """ConfigError (naming ``where``) unless ``algo`` trains or acts on this simulator."""
        if algo not in self.algorithms:
            raise ConfigError(f"{where}: {algo} is not available on {self.env_id}; "
                              f"choose one of {', '.join(self.algorithms)}")

    @abstractmethod
    def check_config(self, overrides: Mapping[str, Any]) -> dict:
        """The env config with ``overrides`` merged in, in full; ConfigError naming a bad key or value."""

    @abstractmethod
    def benchmark_config(self, bench: Mapping[str, Any], *, traffic: str | None = None, laps: int | None = None,
                         safety_filter: bool = True, env_sets: Iterable[str] = ()) -> dict:
        """The checked env config of ``highway-loop evaluate``: ``configs/benchmark.yaml`` (``bench``,
        resolved: every key, as ``training.evaluation.evaluate.load_benchmark`` returns it), its
        command-line options and the ``--env-config KEY=VALUE`` items."""

    # --- envs and episodes ------------------------------------------------------------------

    @abstractmethod
    def make_env(self, config: Mapping[str, Any]) -> gym.Env:
        """The env a trained policy acts on (training, and checking a model against it)."""

    def run_name(self, algo: str) -> str:
        """The stem of a default run folder of ``algo`` here."""
        return f"{algo}-{self.env_id.removesuffix('-v0')}"

    @abstractmethod
    def run_episode(self, agent, seed: int, config: Mapping[str, Any], *, native_actions: bool,
                    want_trace: bool) -> tuple[dict, dict | None]:
        """Drive one seeded episode; returns its row of measured numbers (the CSV columns after who
        drove and which episode) and, when ``want_trace`` and the simulator records one, the lap
        trace of the plots.

        ``native_actions``: the agent is a policy trained on this simulator, whose ``action`` is
        the env's own action; otherwise it is a driver whose ``act`` returns a Behaviour."""

    @abstractmethod
    def evaluate_policy(self, agent, config: Mapping[str, Any], seeds: Sequence[int]) -> dict:
        """The means over the seeds that training's periodic evaluation records (``mean_speed_mph``,
        ``incidents``, ``reward``, ... and ``episodes``), ``agent`` acting natively."""

    # --- the report -------------------------------------------------------------------------

    @abstractmethod
    def header(self, config: Mapping[str, Any]) -> dict:
        """The env's entries of the summary's header (traffic, laps, ... as run)."""

    @abstractmethod
    def title(self, config: Mapping[str, Any]) -> str:
        """The summary's Markdown title."""

    @abstractmethod
    def write_plots(self, summary: Mapping[str, Mapping], traces: Mapping[str, Mapping], config: Mapping[str, Any],
                    out: str | os.PathLike, confidence: float) -> None:
        """The plots (and their arrays) of an evaluation into the folder ``out``."""
