"""The scenario suite: named, versioned env configs in ``configs/scenarios.yaml``, checked like the env's.

A *scenario* is a full description of one benchmark task — the map, the traffic (a preset or a
dict of ``configs/traffic.yaml`` overrides, driver spreads included), the car count, the
planner's latency, the decision period, the laps and the time limit — written as overrides of
``configs/env.yaml``. The file gives each a ``version`` (bumped whenever its meaning changes, so
that numbers measured on ``slow`` v0 are never compared with ``slow`` v1), a one-line
``description``, and names *suites*, selections of scenarios; the file's own ``version`` is the
suite's. Every scenario's config is resolved against ``ENV_SCHEMA`` (and its traffic against
``TRAFFIC_SCHEMA``) when the file is read: an unknown key or a bad value is a
:class:`~envs.config.ConfigError` naming the file, the scenario and the key.

Two ways to drive one, Gymnasium's and the project's one-config-dict style:

* the registered ids ``HighwayLoop-<name>-v<version>`` (``import envs`` registers them,
  highway-env's ``highway-fast-v0`` convention: a variant is an id, its version the id's)::

      env = gymnasium.make("HighwayLoop-slow-v0", config={"laps": 2})   # your keys over the scenario's

* the resolved dict, for ``HighwayLoop-v0`` (or anything that takes an env config)::

      env = gymnasium.make("HighwayLoop-v0", config=scenario_config("slow", {"laps": 2}))

Both give the same ``env.unwrapped.config``. Overrides are merged key by key into the scenario's
nested dicts (``{"traffic": {"density": 10}}`` keeps the scenario's drivers); a value that is not
a dict (``traffic: heavy``) replaces the scenario's whole. A relative ``map`` path in the file is
relative to the ``configs`` folder (the shipped maps live in ``configs/maps/``); in a suite file of
your own, to that file's folder.

``highway-loop evaluate --suite [NAME]`` / ``--scenario NAME`` runs them
(``training.evaluation.evaluate.evaluate_suite``).
"""

from __future__ import annotations

import copy
import functools
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml
from gymnasium.envs.registration import register, registry

from envs.config import env_config
from envs.errors import ConfigError
from envs.schema import integer, load_yaml, mapping, number, resolve, text

SUITE_FILE = "scenarios.yaml"
"""The suite's file in ``configs/``."""

WHOLE_SUITE = "all"
"""The selection of every scenario (``--suite`` alone); not a name a suite may take."""

ENV_ID = "HighwayLoop-{name}-v{version}"
"""The registered id of a scenario."""

_NAME = re.compile(r"^[a-z][a-z0-9]*(-[a-z0-9]+)*$")  # fits a Gymnasium id and a file name

SPLITS = ("train", "validation", "test")
"""The seed splits of every scenario: training draws only from ``train``, the periodic evaluation
uses ``validation`` (and tuning does), the reports ``test``."""

DEFAULT_SPLITS = {"train": [1_000_000, 2_147_483_646], "validation": [10_000, 59_999], "test": [60_000, 99_999]}
"""The splits of a scenario that names none (inclusive seed ranges): ``train`` holds the seeds a
scenario mixture draws for its episodes (``envs.mixture.EPISODE_SEEDS``) and the demonstrations'."""

TRAINING_POPULATION = "train"
"""The traffic a scenario describes itself: the one training meets (``--population train``)."""

_FILE_DEFAULTS = {"version": 0, "suites": {}, "scoring": {"min_gap_mph": 1.0}, "splits": DEFAULT_SPLITS,
                  "populations": {}, "scenarios": {}}
_FILE_SCHEMA = {"version": integer(ge=0), "suites": mapping(), "scoring.min_gap_mph": number(ge=0),
                "splits": mapping(), "populations": mapping(), "scenarios": mapping()}
_ENTRY_DEFAULTS = {"version": 0, "description": "", "config": {}, "splits": None}
_ENTRY_SCHEMA = {"version": integer(ge=0), "description": text(), "config": mapping(),
                 "splits": mapping(null=True)}


def checked_splits(value: Any, where: str) -> dict[str, tuple[int, int]]:
    """Seed splits ``{train: [first, last], validation: [...], test: [...]}``: inclusive ranges of
    seeds >= 0 that never overlap; ConfigError naming ``where`` and the split."""
    if not isinstance(value, Mapping) or set(value) != set(SPLITS):
        raise ConfigError(f"{where}: must name exactly the splits {', '.join(SPLITS)}, got {value!r}")
    out: dict[str, tuple[int, int]] = {}
    for name in SPLITS:
        span = value[name]
        ok = isinstance(span, (list, tuple)) and len(span) == 2 and all(
            isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in span)
        if not ok or span[0] > span[1]:
            raise ConfigError(f"{where}.{name}: must be [first, last], seeds >= 0 with first <= last, got {span!r}")
        out[name] = (int(span[0]), int(span[1]))
    for i, a in enumerate(SPLITS):
        for b in SPLITS[i + 1:]:
            (a0, a1), (b0, b1) = out[a], out[b]
            if a0 <= b1 and b0 <= a1:
                raise ConfigError(f"{where}.{b}: seeds {b0}..{b1} overlap {a} ({a0}..{a1}); the splits must "
                                  "never share a seed")
    return out


def split_seeds(splits: Mapping[str, tuple[int, int]], split: str, episodes: int, seed: int | None = None,
                where: str = "--split") -> list[int]:
    """The seeds of ``episodes`` episodes of ``split``: from ``seed`` (default: the split's first),
    every one inside the split; ConfigError naming the problem otherwise."""
    if split not in SPLITS:
        raise ConfigError(f"--split: unknown split {split!r}; the splits are {', '.join(SPLITS)}")
    first, last = splits[split]
    start = first if seed is None else int(seed)
    end = start + int(episodes) - 1
    if start < first or end > last:
        raise ConfigError(f"{where}: seeds {start}..{end} leave the {split} split ({first}..{last}); "
                          f"choose --seed in {first}..{last - int(episodes) + 1} or fewer --episodes")
    return list(range(start, end + 1))


@dataclass(frozen=True)
class Scenario:
    """One benchmark task: ``config`` holds its overrides of ``configs/env.yaml`` (checked; a
    relative map path already made absolute)."""

    name: str
    version: int
    description: str
    config: dict
    splits: dict = None  # split name -> (first, last) seeds; see SPLITS (None: DEFAULT_SPLITS)

    def __post_init__(self) -> None:
        if self.splits is None:
            object.__setattr__(self, "splits", checked_splits(DEFAULT_SPLITS, "splits"))

    def seeds(self, split: str, episodes: int, seed: int | None = None) -> list[int]:
        """The seeds of ``episodes`` episodes of ``split`` (see :func:`split_seeds`)."""
        return split_seeds(self.splits, split, episodes, seed, where=f"--split {split} on {self.name}")

    @property
    def env_id(self) -> str:
        """Its registered Gymnasium id, ``HighwayLoop-<name>-v<version>``."""
        return ENV_ID.format(name=self.name, version=self.version)

    def overrides(self, config: Mapping[str, Any] | None = None) -> dict:
        """Its env overrides with ``config`` merged in key by key (a fresh dict)."""
        return overlay(self.config, config)

    def with_traffic(self, traffic: Mapping[str, Any]) -> "Scenario":
        """The scenario among other drivers: ``traffic`` (keys of ``configs/traffic.yaml``) merged
        over its own traffic (a preset name becomes ``{preset: name}``)."""
        own = self.config.get("traffic", "medium")
        own = {"preset": own} if isinstance(own, str) else own
        return Scenario(self.name, self.version, self.description, {**self.config, "traffic": overlay(own, traffic)},
                        self.splits)

    def env_config(self, config: Mapping[str, Any] | None = None) -> dict:
        """The resolved env config: ``configs/env.yaml`` ← the scenario ← ``config``."""
        return env_config(self.overrides(config))


@dataclass(frozen=True)
class Suite:
    """The scenarios of one suite file, in file order, and its named selections."""

    version: int
    scenarios: dict[str, Scenario]
    suites: dict[str, tuple[str, ...]]
    source: str                     # the file, for messages
    min_gap_mph: float = 1.0        # mph: the least reference gain over IDM for a scenario to enter the IQM
    splits: dict = None             # the splits of a scenario that names none (None: DEFAULT_SPLITS)
    populations: dict = None        # population name -> traffic overrides (``train``: {}, the scenario's own)

    def population(self, scenario: Scenario, name: str | None) -> Scenario:
        """``scenario`` among the drivers of population ``name`` (None or ``train``: its own);
        ConfigError naming the populations there are."""
        known = self.populations or {TRAINING_POPULATION: {}}
        if name is None or name == TRAINING_POPULATION:
            return scenario
        if name not in known:
            raise ConfigError(f"--population: unknown population {name!r}; {self.source} has {', '.join(known)}")
        return scenario.with_traffic(known[name])

    def __post_init__(self) -> None:
        if self.splits is None:
            object.__setattr__(self, "splits", checked_splits(DEFAULT_SPLITS, "splits"))

    def select(self, suite: str | None = None, scenarios: Sequence[str] = ()) -> list[Scenario]:
        """The scenarios of ``suite`` (a name of ``suites``, or :data:`WHOLE_SUITE` / None for
        all) or, when given, those named in ``scenarios``; ConfigError naming the unknown one."""
        if scenarios:
            for name in scenarios:
                if name not in self.scenarios:
                    raise ConfigError(f"--scenario: unknown scenario {name!r}; {self.source} has "
                                      f"{', '.join(self.scenarios)}")
            return [self.scenarios[name] for name in dict.fromkeys(scenarios)]
        if suite is None or suite == WHOLE_SUITE:
            return list(self.scenarios.values())
        if suite not in self.suites:
            raise ConfigError(f"--suite: unknown suite {suite!r}; {self.source} has "
                              f"{', '.join([WHOLE_SUITE, *self.suites])}")
        return [self.scenarios[name] for name in self.suites[suite]]


def overlay(base: Mapping[str, Any] | None, over: Mapping[str, Any] | None) -> dict:
    """``base`` with ``over`` merged in: dicts key by key, anything else replaced (deep copies)."""
    out = copy.deepcopy(dict(base or {}))
    for key, value in (over or {}).items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = overlay(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def configs_folder() -> Path:
    """The ``configs`` package's folder (where relative map paths of the suite point)."""
    return Path(str(resources.files("configs")))


def _checked_entry(name: Any, entry: Any, where: str, folder: Path, splits: dict) -> Scenario:
    here = f"{where}: scenarios.{name}"
    if not isinstance(name, str) or not _NAME.match(name):
        raise ConfigError(f"{where}: scenario name {name!r} must be lower-case words joined by '-' "
                          "(it becomes the Gymnasium id HighwayLoop-<name>-v<version>)")
    if name == WHOLE_SUITE:
        raise ConfigError(f"{here}: {WHOLE_SUITE!r} means the whole suite; choose another name")
    if not isinstance(entry, Mapping) or "version" not in entry:
        raise ConfigError(f"{here}: needs a version (an integer >= 0) and a config, got {entry!r}")
    try:
        fields = resolve(_ENTRY_DEFAULTS, entry, _ENTRY_SCHEMA, where=f"scenarios.{name}")
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None
    config = copy.deepcopy(fields["config"])
    map_name = config.get("map")
    if isinstance(map_name, str) and map_name != "default" and not Path(map_name).is_absolute():
        config["map"] = str(folder / map_name)
    try:
        env_config(config)
    except ConfigError as err:
        raise ConfigError(f"{here}.config: {err}") from None
    own = fields["splits"]
    return Scenario(name=name, version=fields["version"], description=fields["description"], config=config,
                    splits=checked_splits(own, f"{here}.splits") if own is not None else splits)


def _check_name(kind: str, name: Any, reserved: str, meaning: str, where: str) -> None:
    """A suite's or a population's name: lower-case words joined by '-', not the reserved one."""
    if not isinstance(name, str) or not _NAME.match(name) or name == reserved:
        raise ConfigError(f"{where}: {kind} name {name!r} must be lower-case words joined by '-', "
                          f"not {reserved!r} (that is {meaning})")


def _checked_suites(suites: Mapping[str, Any], known: Mapping[str, Scenario], where: str) -> dict:
    out: dict[str, tuple[str, ...]] = {}
    for name, members in suites.items():
        here = f"{where}: suites.{name}"
        _check_name("suite", name, WHOLE_SUITE, "the whole suite", where)
        if not isinstance(members, list) or not members:
            raise ConfigError(f"{here}: must be a non-empty list of scenario names, got {members!r}")
        for member in members:
            if member not in known:
                raise ConfigError(f"{here}: unknown scenario {member!r}; known: {', '.join(known)}")
        out[name] = tuple(dict.fromkeys(members))
    return out


def read_suite(data: Mapping[str, Any], where: str = f"configs/{SUITE_FILE}", folder: Path | None = None) -> Suite:
    """The suite a parsed file holds, every scenario checked; ConfigError naming ``where``, the
    scenario (or suite) and the key. Relative map paths are taken from ``folder`` (default: the
    ``configs`` folder)."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: must hold a mapping with version, suites and scenarios")
    if "version" not in data:
        raise ConfigError(f"{where}: version: the suite needs a version (an integer >= 0)")
    try:
        top = resolve(_FILE_DEFAULTS, data, _FILE_SCHEMA)
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None
    if not top["scenarios"]:
        raise ConfigError(f"{where}: scenarios: name at least one scenario")
    folder = configs_folder() if folder is None else folder
    splits = checked_splits(top["splits"], f"{where}: splits")
    scenarios = {name: _checked_entry(name, entry, where, folder, splits) for name, entry in top["scenarios"].items()}
    populations = _checked_populations(top["populations"], scenarios, where)
    return Suite(version=top["version"], scenarios=scenarios, suites=_checked_suites(top["suites"], scenarios, where),
                 source=where, min_gap_mph=top["scoring"]["min_gap_mph"], splits=splits, populations=populations)


def _checked_populations(populations: Mapping[str, Any], scenarios: Mapping[str, Scenario], where: str) -> dict:
    """The populations of drivers (``train``, the scenarios' own, always there): each a mapping of
    traffic overrides that every scenario accepts."""
    out: dict[str, dict] = {TRAINING_POPULATION: {}}
    for name, traffic in populations.items():
        here = f"{where}: populations.{name}"
        _check_name("population", name, TRAINING_POPULATION, "the scenarios' own traffic", where)
        if not isinstance(traffic, Mapping) or not traffic:
            raise ConfigError(f"{here}: must be a non-empty mapping of traffic keys, got {traffic!r}")
        for scenario in scenarios.values():
            try:
                env_config(scenario.with_traffic(traffic).config)
            except ConfigError as err:
                raise ConfigError(f"{here} (in {scenario.name}): {err}") from None
        out[name] = copy.deepcopy(dict(traffic))
    return out


def load_suite(path: str | Path | None = None) -> Suite:
    """The suite of ``configs/scenarios.yaml`` (read and checked once), or of the file ``path``
    (its relative map paths taken from its folder)."""
    if path is None:
        return _shipped_suite()
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except OSError as err:
        raise ConfigError(f"suite file {str(path)!r} cannot be read ({err.strerror or err})") from None
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML ({err})") from None
    return read_suite(data, str(path), Path(path).resolve().parent)


@functools.lru_cache(maxsize=1)
def _shipped_suite() -> Suite:
    return read_suite(load_yaml(SUITE_FILE))


def get_scenario(name: str) -> Scenario:
    """The shipped scenario ``name``; ConfigError naming the ones there are."""
    return load_suite().select(scenarios=[name])[0]


def scenario_config(name: str, config: Mapping[str, Any] | None = None) -> dict:
    """The resolved env config of the shipped scenario ``name`` with ``config`` merged in (the
    dict to pass to ``gymnasium.make("HighwayLoop-v0", config=...)``)."""
    return get_scenario(name).env_config(config)


# --- Gymnasium ids -------------------------------------------------------------------------------

def register_scenarios() -> list[str]:
    """Register ``HighwayLoop-<name>-v<version>`` for every shipped scenario (once); the ids. The
    entry point, ``envs.scenario_env:make_env``, is imported by Gymnasium at the first ``make``."""
    ids = []
    for entry in load_suite().scenarios.values():
        if entry.env_id not in registry:
            register(id=entry.env_id, entry_point="envs.scenario_env:make_env", kwargs={"scenario": entry.name},
                     disable_env_checker=False)
        ids.append(entry.env_id)
    return ids
