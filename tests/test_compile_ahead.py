"""The helper that compiles the world's ticks on a new machine (``envs.compile_ahead``): it
compiles the specialisation the env then uses, and at most one starts for a cache."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from envs import compile_ahead
from envs.config import env_config
from envs.env import HighwayLoopEnv
from envs.sim.world import World, advance_ticks


def test_the_helper_compiles_the_signature_the_world_advances_with():
    env = HighwayLoopEnv(config={"traffic": "heavy", "record_trace": True})
    env.reset(seed=3)
    env.step(0)
    world = env.world
    world.advance(1)   # World.advance resolves its specialisation (compiled, or loaded from the cache)
    assert advance_ticks.signatures == [compile_ahead.advance_signature(world)]
    other = World(env.road, env_config({"traffic": "light"}), np.random.default_rng(0))
    assert compile_ahead.advance_signature(other) == compile_ahead.advance_signature(world)  # no config changes it


@pytest.fixture
def cold(monkeypatch, tmp_path):
    """A cache that holds nothing for the kernels, a lock of its own, and Popen recorded, not run."""
    started = []
    monkeypatch.setattr(compile_ahead, "cached", lambda kernel: False)
    monkeypatch.setattr(compile_ahead, "_looked", False)
    monkeypatch.setattr(compile_ahead, "_lock_path", lambda: tmp_path / "lock")
    monkeypatch.setattr(compile_ahead.os, "sched_getaffinity", lambda pid: {0, 1})
    monkeypatch.delenv(compile_ahead.HELPER_ENV, raising=False)
    monkeypatch.setattr(subprocess, "Popen", lambda args, **kw: started.append((args, kw["env"])) or "process")
    return started


def test_one_helper_starts_for_a_cold_cache(cold, monkeypatch):
    assert compile_ahead.start_if_cold() == "process"
    assert compile_ahead.start_if_cold() is None   # this process looked already
    monkeypatch.setattr(compile_ahead, "_looked", False)
    assert compile_ahead.start_if_cold() is None   # another process: the lock is taken
    (args, environment), = cold
    assert args[1:] == ["-m", "envs.compile_ahead"] and environment[compile_ahead.HELPER_ENV] == "1"


def test_a_stale_lock_is_taken_over(cold, tmp_path):
    import os
    (tmp_path / "lock").touch()
    old = compile_ahead.time.time() - compile_ahead.LOCK_SECONDS - 1
    os.utime(tmp_path / "lock", (old, old))
    assert compile_ahead.start_if_cold() == "process"


@pytest.mark.parametrize("case", ["warm", "helper", "one core"])
def test_no_helper_when_warm_inside_a_helper_or_on_one_core(cold, monkeypatch, case):
    if case == "warm":
        monkeypatch.setattr(compile_ahead, "cached", lambda kernel: True)
    elif case == "helper":
        monkeypatch.setenv(compile_ahead.HELPER_ENV, "1")
    else:
        monkeypatch.setattr(compile_ahead.os, "sched_getaffinity", lambda pid: {0})
    assert compile_ahead.start_if_cold() is None
    assert cold == []
