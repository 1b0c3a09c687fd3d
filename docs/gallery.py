"""Regenerate the figures of the gallery page (docs/gallery/*.png).

Run it directly (``python docs/gallery.py``) or let ``mkdocs build`` run it: it is also the
site's build hook, so the figures on the site always come from the code being documented.
The PNGs are build products, not committed.
"""

from __future__ import annotations

from pathlib import Path

from tdcontrol import plotting
from tdcontrol.cases import paper

OUT = Path(__file__).resolve().parent / "gallery"
CONTROLLERS = ("antsm", "cntsm", "ntsm", "tdc")
#: file name -> (case, noise variant or None, what the figure shows)
FIGURES = {
    "case1-overview.png": (1, None, "overview"),
    "case1-zoom.png": (1, None, "zoom"),
    "case2B-overview.png": (2, "B", "overview"),
    "case3-overview.png": (3, None, "overview"),
    "case1-antsm-quick-look.png": (1, None, "quick look"),
}


def _results(case: int, variant: str | None) -> dict:
    extra = {"noise_variant": variant} if variant else {}
    return {name: paper.run(case, name, **extra) for name in CONTROLLERS}


def build(out: Path = OUT) -> list[Path]:
    """Draw every figure of :data:`FIGURES` into ``out``; returns the files written."""
    out.mkdir(parents=True, exist_ok=True)
    cache, written = {}, []
    for filename, (case, variant, kind) in FIGURES.items():
        key = (case, variant)
        if key not in cache:
            cache[key] = _results(case, variant)
        results = cache[key]
        title = f"Case {case}" + (f", noise variant {variant}" if variant else "")
        if kind == "overview":
            fig = plotting.case_figure(results, case, title=title, dpi=70)
        elif kind == "zoom":
            fig = plotting.zoom_figure(results, paper.WINDOWS[case], title=title, dpi=70)
        else:
            fig = results["antsm"].plot(dpi=70)
        written += plotting.save_figure(fig, out / filename)
    return written


def on_pre_build(config, **kwargs) -> None:
    """MkDocs hook: every build redraws the figures, before the pages that show them are
    read, so the site never shows a figure of older code."""
    build()


if __name__ == "__main__":
    for path in build():
        print(path)
