"""Griffe extension of the API reference: the docstrings' Sphinx idioms in mkdocstrings' terms.

The docstrings of ``src/tdcontrol`` are Google style, with Sphinx habits that mkdocstrings
does not read by itself:

* **Sphinx roles** for cross-references (``:func:`~tdcontrol.simulate```, ``:class:`Result```,
  ``:mod:`.task_space```, ``:meth:`text <target>```; roles ``func``, ``class``, ``meth``,
  ``mod``, ``data``, ``attr``, ``exc``, ``obj``, ``const``, optionally ``py:``-prefixed).
  Griffe has no maintained extension that converts them (``griffe-sphinx``, which this site
  also uses, reads the ``#:`` attribute comments, not roles), so this one rewrites each role into
  an autorefs cross-reference, ``[`title`][canonical.path]``, resolving the target the way Sphinx
  does: a full path as given, a short name in the scope of the documented object (its members
  and imports, then its parents'), a leading dot relative to the module, else the one object of
  the package whose path ends with it. ``~`` shortens the title to the last component.
  A target outside the package (``numpy...``) or private (``_loop_matrices``), so never on the
  site, becomes plain code: ``mkdocs build --strict`` then fails only on a public object the
  API page does not render, which is what it should fail on.
* **Grouped items**: ``q0, dq0: initial state`` in an ``Args``, ``Attributes``, ``Raises``...
  section is split into one item per name with the same description (what griffe's Numpy
  parser does for ``q0, dq0 : ...``), so that each name gets its own row, type and default; a
  unit written after a name (``q [rad], dq [rad/s]: ...``) moves to the start of its
  description, and an item that goes on with another parameter or attribute of the object after
  a full stop or semicolon (``dt: [s]. substeps: RK4 steps per sample.``) is split there.
* **rST blocks**: ``.. math::`` and ``.. code-block:: LANG`` become fenced code (the LaTeX
  shown as source: the site renders no math), and a paragraph's closing ``::`` before a
  literal block becomes ``:``.
* **Doctest paragraphs** outside an ``Examples:`` section (``>>>`` lines, as rST shows them)
  become ``pycon`` code blocks instead of running text.

It is loaded by mkdocstrings (``extensions:`` of the Python handler in ``mkdocs.yml``) and acts
on the raw docstring text before it is parsed, once the whole package is loaded (``on_package``).
``tests/test_docs_site.py`` builds the site and fails on a role left raw in the API page.
"""

from __future__ import annotations

import re
from itertools import pairwise

import griffe

#: A Sphinx cross-reference role: ``:role:`target``` or ``:role:`title <target>```.
ROLE = re.compile(r":(?:py:)?(?P<role>func|class|meth|mod|data|attr|exc|obj|const):"
                  r"`(?P<body>[^`]+)`")
_EXPLICIT = re.compile(r"^(?P<title>.*?)\s*<(?P<target>[^<>]+)>$", re.DOTALL)
#: Google sections whose items are ``name: description`` (or ``name (type): description``).
_ITEM_SECTIONS = re.compile(
    r"^(?P<indent>\s*)(Args|Arguments|Params|Parameters|Attributes|Other Parameters|"
    r"Other Args|Other Arguments|Keyword Args|Keyword Arguments|Raises|Exceptions|Warns|"
    r"Warnings):\s*$")
_NAME = r"[*\w.]+(?:\s*\[[^\]]*\])?"           # a name, with its unit: ``q [rad]``
#: The head of an item: one or more names (each with an optional unit), an optional type.
_HEAD = re.compile(rf"^(?P<names>{_NAME}(?:\s*,\s*{_NAME})*)(?P<type>\s*\([^)]*\))?\s*:"
                   r"(?P<rest>\s.*|)$")
#: Where a second item starts on the line of another: ``dt: [s]. substeps: RK4 steps``.
_NEXT_ITEM = re.compile(rf"[.;]\s+(?P<names>{_NAME}(?:\s*,\s*{_NAME})*)\s*:\s")
_UNIT = re.compile(r"^(?P<name>[*\w.]+)\s*(?:\[(?P<unit>[^\]]*)\])?$")

logger = griffe.get_logger(__name__)


def _names(group: str) -> list[tuple[str, str]]:
    """``"q1, q2 [rad], dq1 [rad/s]"`` -> ``[("q1", "rad"), ("q2", "rad"), ("dq1", "rad/s")]``:
    a unit applies to the names before it back to the previous unit."""
    parsed, pending = [], []
    for token in group.split(","):
        m = _UNIT.match(token.strip())
        pending.append(m["name"])
        if m["unit"] is not None:
            parsed += [(name, m["unit"]) for name in pending]
            pending = []
    return parsed + [(name, "") for name in pending]


def _expand(indent: str, head: re.Match, continuation: list[str]) -> list[str]:
    """One item per name of ``head``, its unit at the start of the description."""
    names = _names(head["names"])
    if len(names) == 1 and not names[0][1]:
        return [f"{indent}{head.string}", *continuation]
    lines = []
    for name, unit in names:
        rest = f" [{unit}]{head['rest']}" if unit else head["rest"]
        lines += [f"{indent}{name}{head['type'] or ''}:{rest}", *continuation]
    return lines


def _split_item(block: list[str], known: set[str]) -> list[str]:
    """The lines of one item, split into one item per name (see the module docstring)."""
    indent = block[0][: len(block[0]) - len(block[0].lstrip())]
    joined = " ".join(line.strip() for line in block)
    starts = [m.start("names") for m in _NEXT_ITEM.finditer(joined)
              if all(name in known for name, _ in _names(m["names"]))]
    if starts and _HEAD.match(joined):
        bounds = [0, *starts, len(joined)]
        items = [(joined[a:b].strip(), []) for a, b in pairwise(bounds)]
    else:
        items = [(block[0].strip(), block[1:])]
    lines = []
    for text, continuation in items:
        head = _HEAD.match(text)
        lines += _expand(indent, head, continuation) if head else [indent + text, *continuation]
    return lines


def split_grouped_items(text: str, known: set[str] = frozenset()) -> str:
    """The items of the item sections of a docstring, one per name.

    ``a, b: text`` becomes ``a: text`` and ``b: text``; ``q [rad], dq [rad/s]: x`` becomes
    ``q: [rad] x`` and ``dq: [rad/s] x``; an item that holds further items of ``known`` names
    after a full stop or semicolon (``dt: [s]. substeps: RK4 steps``) is split there.
    """
    lines = text.split("\n")
    out: list[str] = []
    i = 0
    while i < len(lines):
        header = _ITEM_SECTIONS.match(lines[i])
        out.append(lines[i])
        i += 1
        if not header:
            continue
        base = len(header["indent"])
        item_indent = None
        while i < len(lines):
            line = lines[i]
            indent = len(line) - len(line.lstrip())
            if line.strip() and indent <= base:
                break                          # the section ends
            if not line.strip() or (item_indent is not None and indent > item_indent):
                out.append(line)
                i += 1
                continue
            item_indent = indent if item_indent is None else item_indent
            block = [line]                     # an item and its continuation lines
            i += 1
            while i < len(lines) and (not lines[i].strip()
                                      or len(lines[i]) - len(lines[i].lstrip()) > item_indent):
                block.append(lines[i])
                i += 1
            trailing = []
            while block and not block[-1].strip():
                trailing.insert(0, block.pop())
            out += _split_item(block, set(known))
            out += trailing
    return "\n".join(out)


def fence_doctests(text: str) -> str:
    """Unindented doctest paragraphs (``>>>`` lines up to a blank line) as ``pycon`` code.

    Indented ones belong to a section (``Examples:``), which griffe reads itself.
    """
    out: list[str] = []
    inside = False
    for line in text.split("\n"):
        if not inside and line.startswith(">>>") and (not out or not out[-1].strip()):
            out.append("```pycon")
            inside = True
        elif inside and not line.strip():
            out.append("```")
            inside = False
        out.append(line)
    if inside:
        out.append("```")
    return "\n".join(out)


_DIRECTIVE = re.compile(r"^(?P<indent>\s*)\.\. (?P<name>math|code-block|code|sourcecode)::"
                        r"\s*(?P<arg>.*)$")


def convert_directives(text: str) -> str:
    """rST blocks in Markdown: ``.. math::`` (LaTeX, shown as its source: the site renders no
    math) and ``.. code-block:: LANG`` become fenced code; a paragraph ending in ``::`` before an
    indented literal block ends in ``:`` (the block is Markdown's indented code already)."""
    lines = text.split("\n")
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        directive = _DIRECTIVE.match(line)
        if not directive:
            following = next((ln for ln in lines[i + 1:] if ln.strip()), "")
            indent = len(line) - len(line.lstrip())
            if (line.rstrip().endswith("::") and not line.rstrip().endswith(":::")
                    and len(following) - len(following.lstrip()) > indent):
                line = line.rstrip()[:-1].rstrip(" :") + ":" if line.strip() != "::" else ""
            out.append(line)
            i += 1
            continue
        indent = directive["indent"]
        math = directive["name"] == "math"
        body = [directive["arg"]] if math and directive["arg"] else []
        i += 1
        while i < len(lines) and (not lines[i].strip()
                                  or len(lines[i]) - len(lines[i].lstrip()) > len(indent)):
            if not (lines[i].strip().startswith(":") and not any(b.strip() for b in body)):
                body.append(lines[i])          # (a directive's options are left out)
            i += 1
        while body and not body[-1].strip():
            body.pop()
        while body and not body[0].strip():
            body.pop(0)
        depth = min((len(b) - len(b.lstrip()) for b in body if b.strip()), default=0)
        language = "latex" if math else (directive["arg"] or "text")
        out += [f"{indent}```{language}", *(f"{indent}{b[depth:]}" for b in body),
                f"{indent}```", ""]
    return "\n".join(out)


class _Index:
    """The objects of a package by path, for Sphinx's suffix search."""

    def __init__(self, pkg: griffe.Module):
        self.root = pkg.name
        self.collection = pkg.modules_collection
        self.paths: list[str] = []
        self._walk(pkg)

    def _walk(self, obj: griffe.Object) -> None:
        self.paths.append(obj.path)
        for member in obj.members.values():
            if not member.is_alias:
                self._walk(member)

    def get(self, path: str):
        try:
            return self.collection[path]
        except (KeyError, ValueError, griffe.AliasResolutionError, griffe.CyclicAliasError):
            return None

    def by_suffix(self, suffix: str):
        found = [p for p in self.paths if p == suffix or p.endswith("." + suffix)]
        return self.get(found[0]) if len(found) == 1 else None


def _scopes(obj: griffe.Object):
    """``obj`` if it can hold names (module, class), then its parents."""
    scope = obj if (obj.is_module or obj.is_class) else obj.parent
    while scope is not None:
        yield scope
        scope = scope.parent


def _resolve(obj: griffe.Object, target: str, index: _Index):
    """The object ``target`` names in a docstring of ``obj``, or None."""
    if target.startswith("."):
        relative = target.lstrip(".")
        for scope in _scopes(obj):
            if scope.is_module and (found := index.get(f"{scope.path}.{relative}")) is not None:
                return found
        return index.by_suffix(relative)
    head, _, rest = target.partition(".")
    for scope in _scopes(obj):
        if head in scope.members:
            try:
                path = scope.resolve(head)
            except griffe.NameResolutionError:
                continue
            found = index.get(f"{path}.{rest}" if rest else path)
            if found is not None:
                return found
    found = index.get(target) or index.by_suffix(target)
    parts = target.split(".")
    for k in range(1, len(parts)):             # a stale path: ``tdcontrol.runner.run_chunk``
        if found is not None:
            break
        found = index.by_suffix(".".join(parts[k:]))
    return found


def _public(path: str) -> bool:
    return not any(part.startswith("_") and not part.startswith("__")
                   for part in path.split("."))


def _link_path(found) -> str | None:
    """The path to cross-reference ``found`` by, or None if the API page does not show it.

    The page shows the public objects with a docstring at their home module, and the names a
    module lists in ``__all__`` (an alias): an object defined in a private module is linked
    through such a re-export or not at all.
    """
    try:
        target = found.final_target if found.is_alias else found
        if not (target.has_docstring or target.is_module):
            return None
        if _public(target.path):
            return target.path
        aliases = [found, *target.aliases.values()]
        return next((alias.path for alias in aliases if alias.is_alias and not alias.inherited
                     and alias.parent.is_module and alias.is_exported and _public(alias.path)),
                    None)
    except (griffe.AliasResolutionError, griffe.CyclicAliasError):
        return None


def convert_roles(obj: griffe.Object, text: str, index: _Index) -> str:
    """Every Sphinx role of ``text`` (a docstring of ``obj``) as an autorefs link or code."""

    def replace(match: re.Match) -> str:
        explicit = _EXPLICIT.match(match["body"])
        if explicit:
            title = " ".join(explicit["title"].split())
            target = "".join(explicit["target"].split())
        else:
            target = "".join(match["body"].split()).lstrip("!")
            title = target.lstrip("~.")
            if target.startswith("~"):
                target = target[1:]
                title = title.rsplit(".", 1)[-1]
        target = target.lstrip("~")
        found = _resolve(obj, target, index)
        path = _link_path(found) if found is not None else None
        if path is None:
            if found is None and target.split(".")[0] == index.root and _public(obj.path):
                logger.warning("%s: no object for the reference %r", obj.path, match[0])
            return f"`{title}`"
        return f"[`{title}`][{path}]"

    return ROLE.sub(replace, text)


def _known_names(obj: griffe.Object) -> set[str]:
    """The names an item of ``obj``'s docstring can document: parameters and members."""
    known = set(obj.members) if (obj.is_class or obj.is_module) else set()
    try:
        known.update(parameter.name for parameter in obj.parameters)
    except (AttributeError, griffe.AliasResolutionError):
        pass
    return known


class SphinxIdioms(griffe.Extension):
    """Rewrite Sphinx roles and grouped parameter items in every docstring of the package."""

    def on_package(self, *, pkg: griffe.Module, **kwargs) -> None:
        index = _Index(pkg)
        for path in index.paths:
            obj = index.get(path)
            if obj is None or obj.is_alias or not obj.docstring:
                continue
            text = split_grouped_items(obj.docstring.value, _known_names(obj))
            text = fence_doctests(convert_directives(text))
            obj.docstring.value = convert_roles(obj, text, index)
