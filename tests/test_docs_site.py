"""The documentation site builds (``mkdocs build --strict``, as CI runs it) and its API reference
is whole: every public module and class rendered, no Sphinx role left raw, one parameter per row.

The site is built once per test session into a temporary directory, or taken from ``site/``
when CI's ``mkdocs build --strict`` left it there newer than every source; without mkdocs (the
``docs`` extra) these tests skip. The transforms of ``docs/_griffe_tdcontrol.py`` (the griffe
extension that turns the docstrings' Sphinx idioms into mkdocstrings' terms) are tested on
their own below, without a build.
"""

from __future__ import annotations

import ast
import html
import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

import tdcontrol

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
#: Public modules documented elsewhere: the command line has its own page (docs/cli.md).
# The command line has its own page; the deprecated root modules warn on import and are named
# only in the CHANGELOG.
NOT_IN_API = ("tdcontrol.cli", "tdcontrol.__main__",
              *(f"tdcontrol.{name}" for name in tdcontrol._DEPRECATED))
#: A Sphinx cross-reference role as it shows when nothing converted it.
RAW_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|data|attr|exc|obj):(?:`|<code>)")

needs_mkdocs = pytest.mark.skipif(
    any(importlib.util.find_spec(name) is None
        for name in ("mkdocs", "mkdocstrings_handlers.python", "griffe_sphinx")),
    reason="needs the docs extra (pip install -e '.[docs]')")


def public_modules() -> list[str]:
    """Every module of ``src/tdcontrol`` without a private part, less :data:`NOT_IN_API`."""
    found = []
    for path in sorted((SRC / "tdcontrol").rglob("*.py")):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        name = ".".join(parts)
        if any(part.startswith("_") for part in parts) or name.startswith(NOT_IN_API):
            continue
        found.append(name)
    return found


def public_classes(module: str) -> list[str]:
    """The public classes a module defines (not those it imports)."""
    path = SRC.joinpath(*module.split("."))
    path = path / "__init__.py" if path.is_dir() else path.with_suffix(".py")
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return [f"{module}.{node.name}" for node in tree.body
            if isinstance(node, ast.ClassDef) and not node.name.startswith("_")]


def _built_site() -> Path | None:
    """The site ``mkdocs build --strict`` left in ``site/`` (CI builds it before the tests),
    if it is newer than every source it is built from; else None."""
    page = ROOT / "site" / "api" / "index.html"
    if not page.is_file():
        return None
    # pip's egg-info (rewritten by the second install) and caches are not sources.
    sources = [ROOT / "mkdocs.yml", ROOT / "README.md",
               *(p for d in ("docs", "src", "examples") for p in (ROOT / d).rglob("*")
                 if p.is_file() and not any(part == "__pycache__" or part.endswith(".egg-info")
                                            for part in p.parts))]
    newest = max(p.stat().st_mtime for p in sources)
    return page.parent.parent if page.stat().st_mtime > newest else None


@pytest.fixture(scope="module")
def api_html(tmp_path_factory) -> str:
    """The API page of the site: the one CI's strict build left if it is up to date (the same
    command, so the same page), else a strict build into a temporary directory."""
    built = _built_site()
    if built is not None:
        return (built / "api" / "index.html").read_text(encoding="utf-8")
    site = tmp_path_factory.mktemp("site")
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                           str(site)], cwd=ROOT, capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, f"mkdocs build --strict failed:\n{done.stderr[-6000:]}"
    return (site / "api" / "index.html").read_text(encoding="utf-8")


def _anchors(page: str) -> set[str]:
    return set(re.findall(r'\bid="([^"]+)"', page))


@pytest.mark.slow
@needs_mkdocs
def test_api_page_has_no_raw_sphinx_role(api_html):
    raw = [html.unescape(api_html[max(0, m.start() - 60):m.end() + 60])
           for m in RAW_ROLE.finditer(api_html)]
    assert not raw, f"{len(raw)} raw Sphinx roles in the API page, e.g. {raw[:3]}"


@pytest.mark.slow
@needs_mkdocs
def test_api_page_documents_every_public_module_and_class(api_html):
    anchors = _anchors(api_html)
    modules = public_modules()
    assert {"tdcontrol.plants.mujoco", "tdcontrol.deploy.export_c",
            "tdcontrol.studies.design"} <= set(modules)
    missing = [name for name in modules if name not in anchors]
    assert not missing, f"public modules missing from docs/api.md: {missing}"
    classes = [cls for name in modules for cls in public_classes(name)]
    assert "tdcontrol.plants.numba_plant.NumbaPlant" in classes
    missing = [name for name in classes if name not in anchors]
    assert not missing, f"public classes missing from the API page (no docstring?): {missing}"


@pytest.mark.slow
@needs_mkdocs
def test_simulate_has_one_row_per_parameter_with_its_default(api_html):
    start = api_html.index('id="tdcontrol.simulation.closed_loop.simulate"')
    table = api_html[start:api_html.index("</table>", start)]
    rows = re.findall(r"<tr[^>]*>(.*?)</tr>", table, re.DOTALL)
    cells = {}
    for row in rows[1:]:
        text = [html.unescape(re.sub(r"<[^>]+>", "", cell)).strip()
                for cell in re.findall(r"<td[^>]*>(.*?)</td>", row, re.DOTALL)]
        cells[text[0]] = text
    assert {"plant", "controller", "q0", "dq0", "progress"} <= set(cells)
    assert cells["plant"][-1] == "required" and cells["controller"][-1] == "required"
    assert cells["q0"][-1] == "None" and cells["dq0"][-1] == "None"
    assert cells["substeps"][-1] == "10"
    # cross-references are links, in autorefs' terms
    assert 'href="#tdcontrol.controllers.base.Controller"' in table


def _extension():
    if importlib.util.find_spec("griffe") is None:
        pytest.skip("needs griffe (the docs extra)")
    spec = importlib.util.spec_from_file_location("_griffe_tdcontrol",
                                                  ROOT / "docs" / "_griffe_tdcontrol.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_grouped_items_split_one_per_name():
    ext = _extension()
    doc = "\n".join([
        "Run.",
        "",
        "Args:",
        "    plant: the robot. controller: a controller.",
        "    q0, dq0: initial state; default ``q_d(0)``, 0.",
        "        more about it.",
        "    q1, q2 [rad], dq1 [rad/s]: state.",
        "    note: e.g. other: not a parameter.",
        "",
        "Returns:",
        "    A thing: x.",
    ])
    known = {"plant", "controller", "q0", "dq0", "q1", "q2", "dq1", "note"}
    assert ext.split_grouped_items(doc, known).split("\n") == [
        "Run.",
        "",
        "Args:",
        "    plant: the robot.",
        "    controller: a controller.",
        "    q0: initial state; default ``q_d(0)``, 0.",
        "        more about it.",
        "    dq0: initial state; default ``q_d(0)``, 0.",
        "        more about it.",
        "    q1: [rad] state.",
        "    q2: [rad] state.",
        "    dq1: [rad/s] state.",
        "    note: e.g. other: not a parameter.",
        "",
        "Returns:",
        "    A thing: x.",
    ]


def test_doctest_paragraphs_become_code_blocks():
    ext = _extension()
    assert ext.fence_doctests("Text.\n\n>>> a = 1\n>>> a\n1\n\nMore.") == (
        "Text.\n\n```pycon\n>>> a = 1\n>>> a\n1\n```\n\nMore.")
    indented = "Examples:\n    >>> a = 1"
    assert ext.fence_doctests(indented) == indented


@pytest.mark.slow
def test_roles_become_cross_references():
    ext = _extension()
    import griffe

    pkg = griffe.load("tdcontrol", search_paths=[str(SRC)])
    index = ext._Index(pkg)
    simulate = pkg["simulation.closed_loop.simulate"]
    text = ext.convert_roles(
        simulate, ":class:`~tdcontrol.controllers.Controller`, :class:`Result`, "
        ":func:`text <tdcontrol.simulate>`, :mod:`.mujoco_loop`, :func:`_dispatch`, "
        ":class:`numpy.random.Generator`", index)
    assert text == ("[`Controller`][tdcontrol.controllers.base.Controller], "
                    "[`Result`][tdcontrol.simulation.result.Result], "
                    "[`text`][tdcontrol.simulation.closed_loop.simulate], "
                    "[`mujoco_loop`][tdcontrol.simulation.mujoco_loop], `_dispatch`, "
                    "`numpy.random.Generator`")


def test_rst_blocks_become_markdown():
    ext = _extension()
    text = ("Law:\n\n.. math::\n    s = e + k\n\nLayout::\n\n    DIR/\n\n"
            ".. code-block:: toml\n\n    a = 1\n")
    assert ext.convert_directives(text).split("\n") == [
        "Law:", "", "```latex", "s = e + k", "```", "", "Layout:", "", "    DIR/", "",
        "```toml", "a = 1", "```", ""]
