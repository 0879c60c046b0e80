"""Drivers of a user's own that fail on purpose, for the tests of ``evaluate``'s failure handling.

They are what ``--agents MODULE:FACTORY`` imports. A factory takes no arguments, so what goes
wrong, and on which seeds, is spelt in the factory's name, which every worker (a spawned process,
a Ray worker) receives with the task: ``faulty_drivers:faulty__raise_3__hang_6_7__mark_TOKEN``.

==================  ==========================================================================
``raise_S...``      on these seeds ``act`` raises RuntimeError
``hang_S...``       on these seeds ``act`` sleeps forever (a driver that hangs)
``stubborn_S...``   on these seeds it hangs and swallows every exception, the time limit's too
                    (only killing its process stops it)
``kill_S...``       on these seeds its process SIGKILLs itself, once
``mark_TOKEN``      the files ``highway-loop-faulty-TOKEN-{hang,kill}-SEED`` in the temporary
                    folder mark what happened (a kill happens only while its file is absent)
==================  ==========================================================================

Otherwise it drives as ``idm`` does, so its rows equal idm's seed for seed. Also here: factories
that fail to build a driver, for the bad-input tests.
"""

from __future__ import annotations

import os
import signal
import tempfile
import time
from pathlib import Path

import agents


def marker(token: str, what: str, seed: int) -> Path:
    """The file that says ``what`` (hang, kill) happened on ``seed`` in the run marked ``token``."""
    return Path(tempfile.gettempdir()) / f"highway-loop-faulty-{token}-{what}-{seed}"


class FaultyDriver:
    """``idm``, except on the seeds its faults name (see the module docstring)."""

    def __init__(self, faults: dict[str, set[int]], token: str | None) -> None:
        self.inner = agents.make("idm")
        self.faults, self.token = faults, token
        self.seed: int | None = None

    def reset(self, seed: int) -> None:
        self.seed = seed
        self.inner.reset(seed)

    def _mark(self, what: str) -> Path | None:
        return None if self.token is None else marker(self.token, what, self.seed)

    def act(self, obs, info):
        if self.seed in self.faults.get("raise", ()):
            raise RuntimeError(f"faulty driver: seed {self.seed} always raises")
        if self.seed in self.faults.get("kill", ()):
            mark = self._mark("kill")
            if mark is not None and not mark.exists():
                mark.touch()
                os.kill(os.getpid(), signal.SIGKILL)
        stubborn = self.seed in self.faults.get("stubborn", ())
        if stubborn or self.seed in self.faults.get("hang", ()):
            mark = self._mark("hang")
            if mark is not None:
                mark.touch()
            while True:
                try:
                    time.sleep(0.05)
                except BaseException:   # noqa: BLE001  (the point: it ignores the time limit)
                    if not stubborn:
                        raise
        return self.inner.act(obs, info)


def __getattr__(name: str):
    """``faulty__...``: the factory of a driver with the faults its name spells."""
    head, *parts = name.split("__")
    if head != "faulty":
        raise AttributeError(name)
    faults: dict[str, set[int]] = {}
    token = None
    for part in parts:
        what, *values = part.split("_")
        if what == "mark":
            token = "_".join(values)
        else:
            faults[what] = {int(v) for v in values}
    return lambda: FaultyDriver(faults, token)


class _NoAct:
    def reset(self, seed: int) -> None:
        pass


def make_without_act() -> _NoAct:
    return _NoAct()


def make_raising():
    raise ValueError("this factory cannot build a driver")


NOT_CALLABLE = 42
