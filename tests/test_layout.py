"""The layout of the library folders (``envs``, ``agents``, ``training``), read from their source:
no import cycle, no private name imported from another module, no module over 600 lines, and an
import inside a function only where it loads a heavy dependency that not every command needs
(torch and SB3, ray, matplotlib, websockets, highway-env, imageio), directly or through a project
module that imports one at its top."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FOLDERS = ("envs", "agents", "training")
HEAVY = {"torch", "stable_baselines3", "sb3_contrib", "ray", "matplotlib", "websockets", "highway_env", "imageio"}
MAX_MODULE_LINES = 600


def modules() -> dict[str, tuple[Path, ast.Module]]:
    """Dotted module name -> (path, parsed source), for every module of the library folders."""
    found = {}
    for folder in FOLDERS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
            found[name] = (path, ast.parse(path.read_text(encoding="utf-8"), filename=str(path)))
    return found


MODULES = modules()


def imported(node: ast.Import | ast.ImportFrom) -> list[str]:
    """The modules an import statement loads (``from a import b`` loads ``a.b`` when that is a module)."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    assert node.level == 0, "the library imports absolutely"
    return [node.module] + [f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in MODULES]


def statements(tree: ast.Module, *, top: bool) -> list[ast.Import | ast.ImportFrom]:
    """The module's import statements: at its top level (``top``; in an ``if`` or ``try`` there
    too), or inside its functions."""
    inner = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
             for n in ast.walk(f) if isinstance(n, (ast.Import, ast.ImportFrom))}
    return [n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom)) and (id(n) in inner) != top]


def heavy_at_import(name: str, seen: set[str] | None = None) -> set[str]:
    """The heavy dependencies that importing module ``name`` loads (through its top-level imports)."""
    seen = set() if seen is None else seen
    seen.add(name)
    found = set()
    for node in statements(MODULES[name][1], top=True):
        for module in imported(node):
            if module.split(".")[0] in HEAVY:
                found.add(module.split(".")[0])
            elif module in MODULES and module not in seen:
                found |= heavy_at_import(module, seen)
    return found


def test_the_library_imports_no_cycle():
    """Imports inside functions count too: a cycle through one is still two modules that need each other."""
    graph = {name: {m for node in statements(tree, top=True) + statements(tree, top=False)
                    for m in imported(node) if m in MODULES and m != name}
             for name, (_, tree) in MODULES.items()}
    state: dict[str, int] = {}
    cycles = []

    def visit(name: str, path: list[str]) -> None:
        state[name] = 1
        for dep in sorted(graph[name]):
            if state.get(dep) == 1:
                cycles.append(" -> ".join(path[path.index(dep):] + [dep]))
            elif dep not in state:
                visit(dep, path + [dep])
        state[name] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])
    assert cycles == []
    assert len(graph) >= 80  # the folders were read


def test_no_private_name_is_imported_across_modules():
    private = [f"{path.relative_to(ROOT)}:{node.lineno} {node.module}.{alias.name}"
               for path, tree in MODULES.values() for node in ast.walk(tree)
               if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in FOLDERS
               for alias in node.names if alias.name.startswith("_") and not alias.name.startswith("__")]
    assert private == []


def test_imports_inside_functions_only_load_heavy_dependencies():
    light = []
    for name, (path, tree) in MODULES.items():
        for node in statements(tree, top=False):
            module = imported(node)[0]
            if module.split(".")[0] in HEAVY or (module in MODULES and heavy_at_import(module)):
                continue
            if name == "training.processes" and module == "numba":
                continue  # limit_threads: before numba is imported it may still choose numba's thread count
            light.append(f"{path.relative_to(ROOT)}:{node.lineno} {module}")
    assert light == [], "move these to the top of their module:\n" + "\n".join(light)


def test_the_lazy_project_modules_are_the_heavy_ones():
    """The project modules imported inside functions do load torch (a check of the rule above)."""
    lazy = {imported(node)[0] for _, tree in MODULES.values() for node in statements(tree, top=False)
            if imported(node)[0] in MODULES}
    assert lazy and all("torch" in heavy_at_import(m) or "stable_baselines3" in heavy_at_import(m) for m in lazy)


def test_no_module_is_over_600_lines():
    long = [f"{path.relative_to(ROOT)} ({n} lines)" for path, _ in MODULES.values()
            if (n := len(path.read_text(encoding="utf-8").splitlines())) > MAX_MODULE_LINES]
    assert long == []
