"""The document model of the reports: a list of blocks (headings, paragraphs, lists, tables,
figures, charts) and its two renderings, Markdown (:func:`blocks_to_markdown`) and one
self-contained HTML page (:func:`blocks_to_html`), with the number formats of their text.

The HTML works offline: every figure is a base64 PNG that enlarges on a click, the time series
are interactive charts (zoom, pan, values on hover) drawn by a small script embedded with its
style sheet (``_report_assets/``), headings carry anchors listed in a table of contents, verdicts
are coloured badges and the symbols of the text are set as such (``K_hat`` as K̂, ``>=`` as ≥).
Inline markup in the text: ```code``` and ``**bold**``.
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
from collections.abc import Mapping
from importlib import resources
from pathlib import Path

__all__ = ["blocks_to_markdown", "blocks_to_html"]


# -- the document model ---------------------------------------------------------------------

def _h(level: int, text: str):
    return ("h", level, text)


def _p(text: str):
    return ("p", text)


def _ul(items):
    return ("ul", list(items))


def _table(header, rows, note: str = ""):
    return ("table", list(header), [list(r) for r in rows], note)


def _fig(rel_path: str, png: bytes | None, caption: str):
    return ("img", rel_path, png, caption)


def _charts(key: str, charts: list, colors: Mapping):
    """Interactive charts of a set's time series (HTML only; the Markdown says where they
    are)."""
    return ("charts", key, charts, dict(colors))


def _inline_md(text: str) -> str:
    return text


#: Plain-text symbols of the report and how the HTML sets them (outside code spans).
_SYMBOLS = ((r"\bh - h_hat\b", "h − ĥ"), (r"\bh_hat\b", "ĥ"), (r"\bK_hat\b", "K̂"),
            (r"\bK_min\b", "K<sub>min</sub>"), (r"\bK_max\b", "K<sub>max</sub>"),
            (r"\bq_d\b", "q<sub>d</sub>"), (r"\btau\b", "τ"), (r"\bDelta\b", "Δ"),
            (r"\bM_bar\b", "M̄"), (r"&gt;=", "≥"), (r"&lt;=", "≤"), (r"\+-", "±"))
#: CSS class of each verdict's badge.
_BADGE = {"holds": "v-holds", "partly holds": "v-partly", "does not hold": "v-not",
          "not evaluated": "v-none"}
_NUMERIC = re.compile(r"^[\s\d.,:;/%+\-−e()]*\d[\s\d.,:;/%+\-−e()]*$|^n/a$|^—$")


def _symbols(text: str) -> str:
    for pattern, repl in _SYMBOLS:
        text = re.sub(pattern, repl, text)
    return text


def _badge(verdict: str) -> str:
    return f'<span class="badge {_BADGE[verdict]}">{verdict}</span>'


def _inline_html(text: str) -> str:
    out = html.escape(text, quote=False)
    parts = re.split(r"(`[^`]+`)", out)
    out = "".join(f"<code>{p[1:-1]}</code>" if p.startswith("`") and p.endswith("`") and
                  len(p) > 1 else _symbols(p) for p in parts)
    out = re.sub(r"\*\*(" + "|".join(_BADGE) + r")\*\*", lambda m: _badge(m.group(1)), out)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", out)


def _cell_html(cell) -> str:
    """A table cell: a verdict as its badge, a number (or a joint 1 / joint 2 pair) aligned
    right, text aligned left."""
    text = str(cell)
    if text in _BADGE:
        return f"<td>{_badge(text)}</td>"
    cls = ' class="num"' if _NUMERIC.match(text) else ""
    return f"<td{cls}>{_inline_html(text)}</td>"


def _slug(text: str, seen: set) -> str:
    base = re.sub(r"[^a-z0-9]+", "-", re.sub(r"`|\*", "", text).lower()).strip("-")[:60]
    slug, k = base or "section", 2
    while slug in seen:
        slug, k = f"{base}-{k}", k + 1
    seen.add(slug)
    return slug


def _asset(name: str) -> str:
    return resources.files(__package__).joinpath("_report_assets", name).read_text("utf-8")


def _md_cell(text) -> str:
    return str(text).replace("|", "\\|")


def blocks_to_markdown(blocks) -> str:
    """Markdown (GitHub flavour) of a block list."""
    out = []
    for block in blocks:
        kind = block[0]
        if kind == "h":
            out.append("#" * block[1] + " " + block[2])
        elif kind == "p":
            out.append(_inline_md(block[1]))
        elif kind == "ul":
            out.append("\n".join(f"- {_inline_md(item)}" for item in block[1]))
        elif kind == "table":
            header, rows, note = block[1], block[2], block[3]
            lines = ["| " + " | ".join(_md_cell(h) for h in header) + " |",
                     "|" + "|".join(["---"] * len(header)) + "|"]
            lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in rows]
            if note:
                lines += ["", f"*{note}*"]
            out.append("\n".join(lines))
        elif kind == "charts":
            out.append(f"*Interactive charts of {block[1]}'s tracking errors and torques: "
                       "see report.html.*")
        elif kind == "img":
            if block[1].lower().endswith((".png", ".svg")):
                out.append(f"![{block[3]}]({block[1]})\n\n*{block[3]}*")
            else:  # a PDF cannot be shown inline: link it
                out.append(f"[Figure ({Path(block[1]).suffix[1:].upper()}): {block[3]}]"
                           f"({block[1]})")
        else:
            raise AssertionError(kind)
    return "\n\n".join(out) + "\n"


def blocks_to_html(blocks, title: str) -> str:
    """A self-contained HTML page of a block list: figures embedded as base64 PNG, charts as
    JSON drawn by the embedded script, a table of contents of the headings."""
    body, toc, seen = [], [], set()
    for block in blocks:
        kind = block[0]
        if kind == "h":
            level, text = block[1], block[2]
            if level == 1:
                body.append(f"<h1>{_inline_html(text)}</h1>")
                body.append("<!--toc-->")
                continue
            slug = _slug(text, seen)
            body.append(f'<h{level} id="{slug}">{_inline_html(text)}'
                        f'<a class="anchor" href="#{slug}" aria-label="link">#</a></h{level}>')
            if level <= 3:
                toc.append((level, slug, text))
        elif kind == "p":
            body.append(f"<p>{_inline_html(block[1])}</p>")
        elif kind == "ul":
            items = "".join(f"<li>{_inline_html(i)}</li>" for i in block[1])
            body.append(f"<ul>{items}</ul>")
        elif kind == "table":
            header, rows, note = block[1], block[2], block[3]
            head = "".join(f"<th>{_inline_html(str(h))}</th>" for h in header)
            trs = "".join("<tr>" + "".join(_cell_html(c) for c in row) + "</tr>"
                          for row in rows)
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{trs}</tbody></table>")
            if note:
                body.append(f'<p class="note">{_inline_html(note)}</p>')
        elif kind == "img":
            rel, png, caption = block[1], block[2], block[3]
            if png is not None:
                src = "data:image/png;base64," + base64.b64encode(png).decode("ascii")
            else:
                src = html.escape(rel)
            body.append(f'<figure><img src="{src}" alt="{html.escape(caption)}" '
                        f'title="click to enlarge"><figcaption>{_inline_html(caption)}'
                        "</figcaption></figure>")
        elif kind == "charts":
            body.append(_charts_html(block[1], block[2], block[3], seen))
        else:
            raise AssertionError(kind)
    nav = _toc_html(toc)
    page = "\n".join(nav if b == "<!--toc-->" else b for b in body)
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{html.escape(title)}</title><style>{_asset('report.css')}</style>"
            f"</head><body>\n{page}\n<script>{_asset('report.js')}</script>\n</body></html>\n")


def _toc_html(toc) -> str:
    items, open_sub = [], False
    for level, slug, text in toc:
        link = f'<a href="#{slug}">{_inline_html(text)}</a>'
        if level == 2:
            if open_sub:
                items.append("</ul></li>")
                open_sub = False
            items.append(f"<li>{link}")
            items.append("<ul>")
            open_sub = True
        else:
            items.append(f"<li>{link}</li>")
    if open_sub:
        items.append("</ul></li>")
    html_items = "".join(items).replace("<ul></ul>", "")
    return f'<nav class="toc"><strong>Contents</strong><ul>{html_items}</ul></nav>'


def _charts_html(key: str, charts: list, colors: Mapping, seen: set) -> str:
    """A legend and one canvas per chart, with the chart's data as JSON (``</`` escaped so
    that it cannot end the script element)."""
    names = list(charts[0]["series"]) if charts else []
    legend = "".join(f'<span><i style="background:{colors.get(n, "#555")}"></i>'
                     f"{html.escape(n)}</span>" for n in names)
    parts = [f'<div class="chart"><p class="note">Interactive: wheel to zoom the time axis, '
             f"drag to pan, double-click for the whole run, hover for the values. Each curve "
             f"keeps the smallest and largest sample of every pixel column, so no peak is "
             f'lost.</p><p class="legend">{legend}</p>']
    for chart in charts:
        cid = _slug(f"chart-{key}-{chart['id']}", seen)
        data = json.dumps({**chart, "colors": {n: colors.get(n, "#555") for n in names}},
                          separators=(",", ":")).replace("</", "<\\/")
        parts.append(f'<canvas data-chart="{cid}" width="1100" height="230"></canvas>'
                     f'<script type="application/json" id="{cid}">{data}</script>')
    parts.append("</div>")
    return "".join(parts)


# -- formatting helpers ---------------------------------------------------------------------

def _num(x, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    x = float(x)
    if x == 0.0:
        return "0"
    if abs(x) >= 1e4 or abs(x) < 1e-3:
        return f"{x:.{digits - 1}e}"
    return f"{x:.{digits}g}"


def _deg(x) -> str:
    return "n/a" if x is None else _num(math.degrees(x))


def _pair(values, fn=_num) -> str:
    return " / ".join(fn(x) for x in values)
