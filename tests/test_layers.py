"""The package is built in layers, and the imports say so.

Each folder of ``tdcontrol`` is one layer; a module imports only its own layer and the layers
below: foundations (errors, validation, atomic writes, opening input files, the command's
start-up signal handling, fork safety) < core (controllers, plants, trajectories,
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
FOUNDATIONS = ("errors", "_validate", "_atomic", "_files", "_version", "_progress",
               "_cli_signals", "_fork", "_memo")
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


#: The core's own order: a core module imports core modules of a lower rank only (its own
#: package's modules aside). Rank 0 imports no other core module.
CORE_RANKS = {"_repr": 0, "_toml": 0, "kinematics": 0, "trajectories": 0, "signals": 0,
              "tde": 0, "metrics": 0, "analysis": 2, "_linalg": 0, "_trig": 0, "controllers": 1,
              "plants": 1, "cartesian": 1, "simulation": 2, "deploy": 3}


def core_package(module: str) -> str | None:
    """The core package or module ``module`` belongs to (``"simulation"``), or None."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and rank(module) == 1 else None


def test_every_core_module_has_a_rank():
    cores = {core_package(m) for m in all_modules()} - {None}
    assert cores == set(CORE_RANKS)


def test_core_modules_import_only_lower_ranks():
    bad = []
    for module, edges in graph().items():
        mine = core_package(module)
        if mine is None:
            continue
        for target, line in edges:
            theirs = core_package(target)
            if theirs is not None and theirs != mine and CORE_RANKS[theirs] >= CORE_RANKS[mine]:
                bad.append(f"{module}:{line} (rank {CORE_RANKS[mine]}) imports {target} "
                           f"(rank {CORE_RANKS[theirs]})")
    assert bad == []


def private_imports(module: str, path: Path) -> list[tuple[str, int]]:
    """``(dotted name, line)`` of every private name (a component starting with one
    underscore, below the package root) the file imports from another package of
    tdcontrol; the root's own modules (the foundations) are everyone's."""
    is_package = path.name == "__init__.py"
    package = module.split(".") if is_package else module.split(".")[:-1]
    mine = module.split(".")[1] if "." in module else ""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)] + (
                    node.module.split(".") if node.module else [])
            elif (node.module or "").startswith(ROOT + "."):
                base = node.module.split(".")
            else:
                continue
            names = [base + [a.name] for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name.split(".") for a in node.names if a.name.startswith(ROOT + ".")]
        else:
            continue
        for parts in names:
            if len(parts) < 3 or parts[1] == mine:
                continue  # the root's own modules, or this package's
            if any(p.startswith("_") and not p.startswith("__") for p in parts[2:]):
                found.append((".".join(parts), node.lineno))
    return found


def test_the_private_scan_finds_private_names(tmp_path):
    path = tmp_path / "mod.py"
    path.write_text("from ..controllers import _hidden as K\n"
                    "from ..metrics import summary\n"
                    "from .. import _validate\n"
                    "from ._own import x\n"
                    "def f():\n"
                    "    from ..plants.two_link import _private\n")
    assert private_imports("tdcontrol.simulation.mod", path) == [
        ("tdcontrol.controllers._hidden", 1), ("tdcontrol.plants.two_link._private", 6)]


def test_no_module_imports_another_packages_private_names():
    bad = [f"{m}:{line} imports {name}" for m, p in all_modules().items()
           for name, line in private_imports(m, p)]
    assert bad == []
