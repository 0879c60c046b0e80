"""The compiled kernels of the simulator and planner packages (``envs/sim``, ``envs/planning``),
read from their source: no function compiled without a CPython wrapper (``KERNEL_ONLY``) is reached
from Python code anywhere in the repo. (Cycles and private imports: tests/test_layout.py.)"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("envs/sim", "envs/planning")


def modules() -> dict[str, ast.Module]:
    """Dotted module name -> parsed source, for the two packages."""
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).glob("*.py")):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            found[name.removesuffix(".__init__")] = ast.parse(path.read_text(), filename=str(path))
    return found


def imports(tree: ast.Module) -> list[ast.ImportFrom]:
    return [node for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module]


def kernel_only(tree: ast.Module) -> set[str]:
    """Names of the functions a module compiles with ``**KERNEL_ONLY``."""
    names = set()
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            for dec in node.decorator_list:
                if isinstance(dec, ast.Call) and any(k.arg is None and ast.unparse(k.value) == "KERNEL_ONLY"
                                                     for k in dec.keywords):
                    names.add(node.name)
    return names


def python_uses(tree: ast.AST, names: set[str]) -> list[tuple[int, str]]:
    """(line, name) of every use of ``names`` outside a compiled function: a call, a reference
    passed on, or an attribute ``module.name``."""
    uses = []

    def visit(node: ast.AST, compiled: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inside = compiled
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                inside = any("njit" in ast.unparse(d) for d in child.decorator_list)
            if not compiled:
                if isinstance(child, ast.Name) and isinstance(child.ctx, ast.Load) and child.id in names:
                    uses.append((child.lineno, child.id))
                elif isinstance(child, ast.Attribute) and child.attr in names:
                    uses.append((child.lineno, child.attr))
            visit(child, inside)

    visit(tree, False)
    return uses


def test_kernels_without_a_python_wrapper_are_reached_from_compiled_code_only():
    trees = modules()
    wrapperless = {name: kernel_only(tree) for name, tree in trees.items()}
    every = set().union(*wrapperless.values())
    assert len(every) >= 30  # the decorators were found
    sources = [p for d in ("envs", "agents", "training", "tests", "benchmarks") for p in (ROOT / d).rglob("*.py")]
    offending = []
    for path in sources:
        tree = ast.parse(path.read_text(), filename=str(path))
        module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
        # the module's own wrapperless kernels, those it imports, and any reached as an attribute
        own = set(wrapperless.get(module, set()))
        for node in imports(tree):
            own |= {alias.asname or alias.name for alias in node.names
                    if alias.name in wrapperless.get(node.module, set())}
        offending += [(str(path.relative_to(ROOT)), line, name) for line, name in python_uses(tree, own)]
        offending += [(str(path.relative_to(ROOT)), n.lineno, n.attr) for n in ast.walk(tree)
                      if isinstance(n, ast.Attribute) and n.attr in every]
    assert offending == []
