"""The package is built in layers, and the imports say so.

Each folder of ``tdcontrol`` is one layer; a module imports only its own layer and the layers
below: foundations (errors, validation, atomic writes) < core (controllers, plants, trajectories,
signals, metrics, analysis, simulation, ...) < cases < plotting < studies < cli. No module imports
another in a cycle, counting the imports inside functions; no module imports the package root;
``controllers`` never imports ``plants`` (model-free); only ``plotting`` imports matplotlib. The
modules at the top level that only re-export an old location (``paper``, ``study``, ``sweep``,
``robots``, ``bench``) and the root ``__init__`` sit above everything and nothing imports them.
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

import pytest

import tdcontrol

PACKAGE = Path(tdcontrol.__file__).resolve().parent
ROOT = "tdcontrol"

#: Modules at the top of the package that are not a layer of their own.
FOUNDATIONS = ("errors", "_validate", "_atomic", "_version", "_progress")
#: Application layers, bottom to top; every other folder or module is core.
LAYERS = ("cases", "plotting", "studies", "cli")
#: Re-export modules of old locations, and the entry points, above every layer.
TOP = ("paper", "study", "sweep", "robots", "bench", "__main__")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join([ROOT, *parts])


@cache
def all_modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def rank(module: str) -> int:
    """0 foundations, 1 core, 2.. the application layers, 9 the top (root and re-exports)."""
    parts = module.split(".")[1:]
    if not parts or parts[0] in TOP:
        return 9
    if parts[0] in FOUNDATIONS:
        return 0
    if parts[0] in LAYERS:
        return 2 + LAYERS.index(parts[0])
    return 1


def layer_name(module: str) -> str:
    r = rank(module)
    return {0: "foundations", 1: "core", 9: "top"}.get(r, LAYERS[r - 2] if 2 <= r < 9 else "?")


def imports_of(module: str, path: Path, modules: dict) -> list[tuple[str, int]]:
    """``(imported tdcontrol module, line)`` for every import in the file, at any depth;
    ``"tdcontrol"`` itself when the package root is imported."""
    is_package = path.name == "__init__.py"
    package = module.split(".") if is_package else module.split(".")[:-1]
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names
                      if a.name == ROOT or a.name.startswith(ROOT + ".")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package[: len(package) - (node.level - 1)]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
                if base != ROOT and not base.startswith(ROOT + "."):
                    continue
            for alias in node.names:
                target = f"{base}.{alias.name}"
                found.append((target if target in modules else base, node.lineno))
    return found


@cache
def graph() -> dict[str, list[tuple[str, int]]]:
    modules = all_modules()
    return {m: imports_of(m, p, modules) for m, p in modules.items()}


def test_the_scan_resolves_relative_and_lazy_imports(tmp_path):
    modules = {"tdcontrol.cases.paper": None, "tdcontrol._validate": None,
               "tdcontrol.simulation": None, "tdcontrol.studies.report": None}
    code = ("from .. import _validate as v\n"
            "from ..simulation import Result\n"
            "def f():\n"
            "    from ..studies import report\n"
            "    from .. import __version__\n")
    path = tmp_path / "paper.py"
    path.write_text(code)
    got = imports_of("tdcontrol.cases.paper", path, modules)
    assert got == [("tdcontrol._validate", 1), ("tdcontrol.simulation", 2),
                   ("tdcontrol.studies.report", 4), ("tdcontrol", 5)]


def test_layers_are_ranked_as_documented():
    assert [layer_name(m) for m in ("tdcontrol.errors", "tdcontrol.controllers.base",
                                    "tdcontrol.simulation._loop", "tdcontrol.cases.paper",
                                    "tdcontrol.plotting.figures", "tdcontrol.studies.sweep",
                                    "tdcontrol.cli.main", "tdcontrol.bench", "tdcontrol")] == [
        "foundations", "core", "core", "cases", "plotting", "studies", "cli", "top", "top"]
    # Every application layer exists as a folder, so a typo here cannot silently pass.
    for name in LAYERS:
        assert (PACKAGE / name / "__init__.py").is_file(), name


def test_dependencies_point_down():
    bad = []
    for module, edges in graph().items():
        for target, line in edges:
            if target == ROOT:
                continue  # its own test
            if rank(target) > rank(module) or (rank(target) == 9 and module != ROOT):
                bad.append(f"{module}:{line} ({layer_name(module)}) imports {target} "
                           f"({layer_name(target)})")
    assert bad == []


def test_no_module_imports_the_package_root():
    bad = [f"{m}:{line}" for m, edges in graph().items() if m != ROOT
           for target, line in edges if target == ROOT]
    assert bad == []


def test_controllers_never_import_plants():
    """Model-free means model-free: no module of tdcontrol.controllers imports plants."""
    bad = [f"{m}:{line} imports {t}" for m, edges in graph().items()
           if m.startswith("tdcontrol.controllers") for t, line in edges
           if t.startswith("tdcontrol.plants")]
    assert bad == []


def find_cycle(edges: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as ``[a, b, ..., a]``, or None (depth-first search)."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(edges):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_the_cycle_search_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_no_import_cycles():
    edges = {m: {t for t, _ in e if t != m} for m, e in graph().items()}
    assert find_cycle(edges) is None


@pytest.mark.parametrize("layer", LAYERS)
def test_every_module_of_a_layer_is_reached_by_the_scan(layer):
    names = [m for m in all_modules() if m.startswith(f"tdcontrol.{layer}")]
    assert f"tdcontrol.{layer}" in names and len(names) >= 2
