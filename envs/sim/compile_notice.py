"""The one-line notice that the simulator's kernels are about to compile.

numba compiles a kernel on its first call and keeps the machine code in its on-disk cache
(``__pycache__``, or ``NUMBA_CACHE_DIR``); every later process loads it in milliseconds. On a
new machine, or after the kernels' source changed, the first reset of an env therefore sits
silent while the simulator compiles. :func:`announce_if_cold` says so once per process, on
stderr, when the cache holds no machine code for the kernels given.
"""

from __future__ import annotations

import sys
from typing import Any, TextIO

COMPILE_SECONDS = (20, 40)
"""s, about how long the first reset compiles on two cores (a helper process compiles the world's
ticks meanwhile: ``envs.compile_ahead``) and on one (``benchmarks/cold_start.py`` measures it)."""

NOTICE = f"compiling the simulator, once per machine (about {COMPILE_SECONDS[0]}-{COMPILE_SECONDS[1]} s)…"

_checked = False


def cached(kernel: Any) -> bool | None:
    """Whether numba's on-disk cache holds machine code of ``kernel`` (a ``cache=True`` dispatcher)
    for its current source: True, False, or None when it cannot tell (no cache, numba's layout
    not as expected)."""
    try:
        index = kernel._cache._cache_file._load_index()  # empty when missing or of older source
    except (AttributeError, OSError, EOFError, ValueError):
        return None
    return bool(index)


def announce_if_cold(*kernels: Any, stream: TextIO | None = None) -> bool:
    """Print :data:`NOTICE` to ``stream`` (stderr) if any of ``kernels`` has nothing cached; only
    the first call in a process looks (later calls return False at once). Whether it printed."""
    global _checked
    if _checked:
        return False
    _checked = True
    if not any(cached(k) is False for k in kernels):
        return False
    print(NOTICE, file=stream if stream is not None else sys.stderr, flush=True)
    return True
