"""The code stays readable: no function in the library folders over 100 lines or 20 parameters.

Long positional kernels were where silent argument swaps hid; named groups of arrays keep the
signatures short. Measured on the source with ``ast``, so the test names the offender.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("envs", "agents", "training")
MAX_LINES = 100
MAX_PARAMETERS = 20


def _functions():
    for folder in FOLDERS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            for node in ast.walk(tree):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    yield path.relative_to(ROOT), node


def _parameter_count(node: ast.FunctionDef) -> int:
    a = node.args
    names = [p.arg for p in a.posonlyargs + a.args + a.kwonlyargs]
    names += [p.arg for p in (a.vararg, a.kwarg) if p is not None]
    return len([n for n in names if n not in ("self", "cls")])


def test_no_function_is_longer_than_100_lines():
    long = [f"{path}:{node.lineno} {node.name} ({node.end_lineno - node.lineno + 1} lines)"
            for path, node in _functions() if node.end_lineno - node.lineno + 1 > MAX_LINES]
    assert not long, "functions over 100 lines:\n" + "\n".join(long)


def test_no_function_takes_more_than_20_parameters():
    wide = [f"{path}:{node.lineno} {node.name} ({_parameter_count(node)} parameters)"
            for path, node in _functions() if _parameter_count(node) > MAX_PARAMETERS]
    assert not wide, "functions over 20 parameters:\n" + "\n".join(wide)
