"""The drivers and episode tasks of ``highway-loop evaluate``, shared by every backend.

An ``--agents`` entry becomes an :class:`AgentSpec`: a name from ``agents.available()``, a model
kind with its file (``ppo=PATH.zip``), or a driver of the user's own, ``MODULE:FACTORY[:LABEL]``
(the entry-point form of gymnasium and uvicorn): ``FACTORY`` is imported from ``MODULE`` (on
``sys.path`` / ``PYTHONPATH``) and called with no arguments for an object with ``reset(seed)`` and
``act(obs, info)``. A name of the project's own wins over a module of the same name.

One episode of one agent is an :class:`EpisodeTask`; :func:`run_task` drives it in whichever
process the backend chose (this one, a pool worker, a Ray worker) and returns an
:class:`EpisodeResult`. An episode that goes on past its time limit is stopped from inside by
:func:`time_limit` (``EpisodeTimeout``); a failure is described by :func:`failure_record` — who,
where, which seed, the error on one line and its traceback — for ``summary.json``'s ``failed``.
"""

from __future__ import annotations

import importlib
import importlib.util
import signal
import sys
import threading
import time
import traceback
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Mapping, NamedTuple, Sequence

from tqdm import tqdm

import agents
from agents.ppo import ALGORITHMS
from envs.config import ConfigError, number
from training.bridges import adapter_for

MODEL_KINDS = ALGORITHMS
"""The drivers that take a model file: ``ppo=PATH.zip``, ``maskable_ppo=...``, ``dqn=...``, ``a2c=...``."""
FACTORY_KIND = "factory"
"""The ``kind`` of a driver of the user's own (``MODULE:FACTORY``), in the rows."""
DRIVER_METHODS = ("reset", "act")
"""What every driver must offer: ``reset(seed)`` and ``act(obs, info) -> Behaviour``."""
TASK_RETRIES = 2
"""How many times a failed episode is tried again before it is reported as failed."""
EPISODE_TIMEOUT = 1800.0
"""The default time limit of one episode [s of wall time]: generous (a lap takes 5-60 s)."""
TIMEOUT_SPEC = number(gt=0)
TRACEBACK_CHARS = 8000
"""A failure's traceback is cut to its last this many characters."""


# --- the agents ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class AgentSpec:
    """One ``--agents`` entry: the driver kind, the group (row) it belongs to, its model file, or
    for a driver of the user's own its ``MODULE:FACTORY`` and the folder the module was found in."""

    text: str
    kind: str
    group: str
    path: str | None = None
    factory: str | None = None
    search_path: str | None = None

    @property
    def member(self) -> str:
        return self.path if self.path is not None else self.group


def _module_folder(module: str) -> str | None:
    """The ``sys.path`` entry ``module`` is found under (for workers that lack it), if any."""
    try:
        spec = importlib.util.find_spec(module.partition(".")[0])
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or not spec.has_location:
        return None
    origin = Path(spec.origin).resolve()
    return str(origin.parent.parent if origin.name == "__init__.py" else origin.parent)


def _factory_spec(entry: str) -> AgentSpec:
    """``MODULE:FACTORY[:LABEL]`` as a spec (its module is imported later, by :func:`check_factories`)."""
    module, _, rest = entry.partition(":")
    factory, colon, label = rest.partition(":")
    if "=" in entry:
        raise ConfigError(f"--agents {entry!r}: a MODULE:FACTORY driver takes no model file")
    if not module or not factory or (colon and not label) or ":" in label:
        raise ConfigError(f"--agents {entry!r}: expected MODULE:FACTORY or MODULE:FACTORY:LABEL")
    return AgentSpec(text=entry, kind=FACTORY_KIND, group=label or f"{module}:{factory}",
                     factory=f"{module}:{factory}", search_path=_module_folder(module))


def parse_agents(texts: Sequence[str], available: Sequence[str]) -> list[AgentSpec]:
    """``--agents`` entries as specs; ConfigError naming a bad one."""
    if not texts:
        raise ConfigError("--agents: name at least one agent")
    kinds = [k for k in available if k not in MODEL_KINDS] + list(MODEL_KINDS)
    specs: list[AgentSpec] = []
    seen: set[tuple[str, str]] = set()
    for entry in texts:
        head, sep, path = entry.partition("=")
        kind, colon, label = head.partition(":")
        if kind not in kinds and colon:
            spec = _factory_spec(entry)
        else:
            if not kind or (colon and not label):
                raise ConfigError(f"--agents {entry!r}: expected NAME, NAME:LABEL, ppo=PATH.zip, ppo:LABEL=PATH.zip "
                                  "or MODULE:FACTORY[:LABEL]")
            if kind not in kinds:
                raise ConfigError(f"--agents: unknown agent {kind!r}; choose one of {', '.join(sorted(kinds))} "
                                  "(ppo and maskable_ppo take a model: ppo=PATH.zip), or your own as "
                                  "MODULE:FACTORY")
            if kind in MODEL_KINDS and not (sep and path):
                raise ConfigError(f"--agents {entry!r}: {kind} needs a model file: {kind}=PATH.zip")
            if kind not in MODEL_KINDS and sep:
                raise ConfigError(f"--agents {entry!r}: {kind} takes no model file")
            spec = AgentSpec(text=entry, kind=kind, group=label or kind, path=path or None)
        if (spec.group, spec.member) in seen:
            raise ConfigError(f"--agents: {entry!r} is given twice (label a second copy: {kind}:LABEL)")
        seen.add((spec.group, spec.member))
        specs.append(spec)
    for group in {s.group for s in specs}:
        members = [s for s in specs if s.group == group]
        if len(members) > 1 and any(s.path is None for s in members):
            raise ConfigError(f"--agents: group {group!r} mixes drivers without a model; give them different labels")
    return specs


def _import_factory(spec: AgentSpec):
    """The callable ``spec.factory`` names; ConfigError saying what did not import or exist."""
    module_name, _, attr = spec.factory.partition(":")
    if spec.search_path and spec.search_path not in sys.path:
        sys.path.append(spec.search_path)   # a worker started elsewhere finds the module where the run did
    try:
        module = importlib.import_module(module_name)
    except Exception as err:  # noqa: BLE001  (a user module may raise anything on import)
        hint = " (is its folder on PYTHONPATH?)" if isinstance(err, ModuleNotFoundError) else ""
        raise ConfigError(f"--agents {spec.text}: cannot import module {module_name!r}{hint}: "
                          f"{type(err).__name__}: {err}") from None
    target: Any = module
    for part in attr.split("."):
        if not hasattr(target, part):
            raise ConfigError(f"--agents {spec.text}: module {module_name!r} has no {attr!r}")
        target = getattr(target, part)
    if not callable(target):
        raise ConfigError(f"--agents {spec.text}: {attr!r} in {module_name!r} is not callable "
                          f"(a {type(target).__name__}); name a function or class that returns a driver")
    return target


def build_factory_agent(spec: AgentSpec) -> Any:
    """Call ``spec``'s factory with no arguments; ConfigError when it raises or what it returns
    lacks ``reset(seed)`` or ``act(obs, info)`` (naming the missing method)."""
    factory = _import_factory(spec)
    try:
        agent = factory()
    except Exception as err:  # noqa: BLE001
        raise ConfigError(f"--agents {spec.text}: calling {spec.factory}() raised {type(err).__name__}: {err}") from None
    missing = [m for m in DRIVER_METHODS if not callable(getattr(agent, m, None))]
    if missing:
        need = " and ".join({"reset": "reset(seed)", "act": "act(obs, info)"}[m] for m in missing)
        raise ConfigError(f"--agents {spec.text}: {spec.factory}() returned a {type(agent).__name__} without "
                          f"{need}; a driver needs reset(seed) and act(obs, info) -> Behaviour")
    return agent


def check_factories(specs: Sequence[AgentSpec]) -> None:
    """Build each user driver once here, before any episode: ConfigError naming a bad one."""
    for spec in specs:
        if spec.kind == FACTORY_KIND:
            build_factory_agent(spec)


def make_agent(spec: AgentSpec) -> Any:
    """A new driver for ``spec``: a project's one by name, a loaded model, or the user's factory's."""
    if spec.kind == FACTORY_KIND:
        return build_factory_agent(spec)
    if spec.kind in MODEL_KINDS:
        return agents.make("ppo", path=spec.path, algo=spec.kind)
    return agents.make(spec.kind)


_MODEL_CACHE: dict[tuple[str, str], Any] = {}


def _agent_for(spec: AgentSpec) -> Any:
    """A fresh rule-based (or user) agent per episode; a loaded policy is reused (it keeps no state)."""
    if spec.kind not in MODEL_KINDS:
        return make_agent(spec)
    key = (spec.kind, spec.path)
    if key not in _MODEL_CACHE:
        _MODEL_CACHE[key] = make_agent(spec)
    return _MODEL_CACHE[key]


def use_model(spec: AgentSpec, agent: Any) -> None:
    """Drive ``spec``'s episodes in this process with ``agent``, a policy loaded elsewhere (a Ray
    worker loads it from the bytes of ``spec.path``, which its node may not have)."""
    _MODEL_CACHE[(spec.kind, spec.path)] = agent


# --- one episode ----------------------------------------------------------------------------------

class EpisodeTask(NamedTuple):
    """One episode of one agent: its index in ``--agents``, the episode number and seed, the env
    config, whether to keep its lap trace, the simulator, and (in a suite) the scenario."""

    index: int
    spec: AgentSpec
    episode: int
    seed: int
    env_cfg: dict | None
    want_trace: bool
    env_id: str
    scenario: str | None = None


class EpisodeResult(NamedTuple):
    """What one episode measured: its task's index and episode, the CSV row, the lap trace (when
    asked for and recorded) and the wall time [s]."""

    index: int
    episode: int
    row: dict
    trace: dict | None
    wall: float


def run_task(task: EpisodeTask) -> EpisodeResult:
    """Drive one (agent, episode) task on its simulator; returns its CSV row (who drove, which
    episode, then what the simulator's adapter measured), the lap trace when asked and one was
    recorded, and the wall time. A suite's task names its scenario, which leads the row."""
    started = time.perf_counter()
    spec = task.spec
    agent = _agent_for(spec)
    measured, trace = adapter_for(task.env_id).run_episode(agent, task.seed, task.env_cfg,
                                                           native_actions=spec.kind in MODEL_KINDS,
                                                           want_trace=task.want_trace)
    wall = time.perf_counter() - started
    row: dict[str, Any] = {"scenario": task.scenario} if task.scenario is not None else {}
    row.update({"agent": spec.group, "member": spec.member, "kind": spec.kind, "episode": task.episode})
    row.update(measured)
    return EpisodeResult(task.index, task.episode, row, trace, wall)


def describe_task(task: EpisodeTask) -> dict:
    """Who and what a task drives: agent, member, scenario (a suite's), episode and seed."""
    return {"agent": task.spec.group, "member": task.spec.member, "scenario": task.scenario,
            "episode": task.episode, "seed": task.seed}


# --- failures -------------------------------------------------------------------------------------

class EpisodeTimeout(BaseException):
    """An episode went on past ``--episode-timeout`` (a BaseException, so that a driver's
    ``except Exception`` cannot swallow it)."""


def check_timeout(value: Any, option: str = "--episode-timeout") -> float:
    """A time limit in seconds, > 0; ConfigError naming ``option`` otherwise."""
    return float(TIMEOUT_SPEC.parse(value, option))


@contextmanager
def time_limit(seconds: float | None) -> Iterator[None]:
    """Raise :class:`EpisodeTimeout` in this thread once ``seconds`` of wall time have passed
    (SIGALRM; only the main thread can take it, elsewhere the limit is the caller's to keep)."""
    if not seconds or threading.current_thread() is not threading.main_thread():
        yield
        return

    def expire(signum: int, frame: Any) -> None:
        raise EpisodeTimeout(f"the episode ran past its time limit of {seconds:g} s (--episode-timeout)")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def one_line(err: BaseException) -> str:
    """``Type: the message's last line`` (the line that says what went wrong)."""
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[-1] if text else ''}".rstrip(": ")


def format_traceback(err: BaseException) -> str:
    """The traceback of ``err`` as text (its last ``TRACEBACK_CHARS`` characters)."""
    text = "".join(traceback.format_exception(type(err), err, err.__traceback__))
    return text[-TRACEBACK_CHARS:]


def failure_record(who: Mapping[str, Any], error: str, trace: str, tries: int) -> dict:
    """One entry of ``summary.json``'s ``failed``: who and which seed, the error and its traceback."""
    return {**who, "error": error, "traceback": trace[-TRACEBACK_CHARS:], "tries": tries}


def report_failure(failure: Mapping[str, Any]) -> None:
    """The line a failed episode prints on stderr (through tqdm, beside a progress bar)."""
    where = f" in {failure['scenario']}" if failure.get("scenario") else ""
    tqdm.write(f"highway-loop evaluate: {failure['agent']} ({failure['member']}){where}, seed {failure['seed']}: "
               f"failed {failure['tries']} time{'s' if failure['tries'] > 1 else ''} ({failure['error']}); left out",
               file=sys.stderr)
