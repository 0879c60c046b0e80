"""The notice that the simulator compiles (``envs.sim.compile_notice``): it tells a kernel with
nothing in numba's cache from one with machine code there, and prints once."""

from __future__ import annotations

import importlib
import io
import sys

import pytest

from envs.sim import compile_notice

KERNEL = '''
from numba import njit


@njit(cache=True)
def twice(x):
    return 2.0 * x
'''


@pytest.fixture
def fresh_kernel(tmp_path, monkeypatch):
    """A cache=True kernel in a module numba has never cached (its cache lands beside it, or in
    ``NUMBA_CACHE_DIR``, under a path of its own)."""
    (tmp_path / "fresh_kernel_mod.py").write_text(KERNEL)
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop("fresh_kernel_mod", None)
    yield importlib.import_module("fresh_kernel_mod").twice
    sys.modules.pop("fresh_kernel_mod", None)


def test_a_kernel_is_cached_only_once_it_has_compiled(fresh_kernel):
    assert compile_notice.cached(fresh_kernel) is False
    assert fresh_kernel(1.5) == 3.0  # compiles, and writes its cache
    assert compile_notice.cached(fresh_kernel) is True
    assert compile_notice.cached(object()) is None  # not a cached dispatcher: cannot tell


def test_the_notice_is_printed_once_while_a_kernel_is_cold(fresh_kernel, monkeypatch):
    monkeypatch.setattr(compile_notice, "_checked", False)
    out = io.StringIO()
    assert compile_notice.announce_if_cold(fresh_kernel, stream=out)
    assert out.getvalue() == compile_notice.NOTICE + "\n"
    assert "compiling the simulator, once per machine" in out.getvalue()
    assert not compile_notice.announce_if_cold(fresh_kernel, stream=out)  # once per process
    assert out.getvalue().count("\n") == 1


def test_no_notice_when_the_cache_is_warm(fresh_kernel, monkeypatch):
    fresh_kernel(1.0)
    monkeypatch.setattr(compile_notice, "_checked", False)
    out = io.StringIO()
    assert not compile_notice.announce_if_cold(fresh_kernel, object(), stream=out)
    assert out.getvalue() == ""
