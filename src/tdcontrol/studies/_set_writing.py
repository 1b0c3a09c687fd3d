"""The one writer of a set of runs (:func:`_write_set`), paper case or robot scenario: its
metrics, results and figures; and the checks every study makes of its selection.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from pathlib import Path

from .. import _validate as v
from ..controllers import registry
from ..errors import ParameterError
from . import documents

#: Controllers drawn in the figures: the TDC family (the model-based reference is left out).
FIGURE_CONTROLLERS = registry.names(space="joint", model_free=True)

Progress = Callable[[str, int, int, str], None]


def _check_selection(controllers, allowed, duration, seed) -> tuple:
    """The controllers (a name or names of ``allowed``, duplicates dropped), the shortening
    ``duration`` [s] and the noise ``seed`` of a study, checked."""
    own = "study"
    if isinstance(controllers, str):
        controllers = (controllers,)
    controllers = tuple(dict.fromkeys(
        v.check_choice(own, "controllers", c, allowed) for c in controllers))
    if not controllers:
        raise ParameterError("study.controllers must name at least one controller, got none",
                             owner=own, name="controllers")
    if duration is not None:
        duration = v.check_number(own, "duration", duration, lo=0.0, lo_open=True)
    return controllers, duration, v.check_int(own, "seed", seed, lo=0)


def _drawn(results: Mapping, figure_controllers) -> dict:
    """The runs the figures show: those named in ``figure_controllers`` (all when None, or
    when none of them is there)."""
    drawn = {c: r for c, r in results.items()
             if figure_controllers is None or c in figure_controllers}
    return drawn or dict(results)


def _diverged_note(drawn: Mapping) -> str:
    """Title suffix naming every drawn run that diverged, and when."""
    return "".join(f" [{name} diverged at t = {res.t[-1]:.4g} s]"
                   for name, res in drawn.items() if res.status != "ok")


def _png(fig, written, plotting) -> bytes:
    for p in written:
        if p.suffix == ".png":
            return p.read_bytes()
    return plotting.png_bytes(fig)


def _write_set(out: Path, make_document: Callable[[], dict], results: Mapping, *, key: str,
               formats, figure_controllers, titles: tuple[str, str], draw_overview,
               zoom_windows, draw_zoom) -> dict:
    """The one writer of a set of runs, paper case or robot scenario: ``metrics.json``,
    ``metrics.csv``, ``results/*.npz``, the overview figure and, when some drawn run reaches
    a zoom window, the zoom figure.

    ``make_document()`` computes the metrics document; ``draw_overview(drawn, title)`` and
    ``draw_zoom(drawn, windows, title)`` make the figures; ``zoom_windows`` is a sequence of
    ``(t0, t1)`` or a mapping label -> ``(t0, t1)``. The paths returned carry ``timings``:
    seconds spent on the ``files`` (metrics and results) and on the ``figures``.
    """
    from .. import plotting

    start = time.perf_counter()
    document = make_document()
    paths = documents.write_numbers(out, document, results)
    paths["document"] = document
    files_done = time.perf_counter()
    drawn = _drawn(results, figure_controllers)
    note = _diverged_note(drawn)
    fig = draw_overview(drawn, titles[0] + note)
    paths["figures"]["overview"] = plotting.save_figure(fig, out / f"{key}-overview", formats)
    paths["png"]["overview"] = _png(fig, paths["figures"]["overview"], plotting)

    # A diverged run stops early: zoom only into windows that some drawn run reaches.
    def reached(w):
        return any(r.t.size and w[0] < r.t[-1] - 1e-12 for r in drawn.values())

    if isinstance(zoom_windows, Mapping):
        wins = {label: w for label, w in zoom_windows.items() if reached(w)}
    else:
        wins = [w for w in zoom_windows if reached(w)]
    if wins:
        fig = draw_zoom(drawn, wins, titles[1] + note)
        paths["figures"]["zoom"] = plotting.save_figure(fig, out / f"{key}-zoom", formats)
        paths["png"]["zoom"] = _png(fig, paths["figures"]["zoom"], plotting)
    paths["timings"] = {"files": files_done - start,
                        "figures": time.perf_counter() - files_done}
    return paths


def _relative(path, out: Path) -> str:
    path = Path(path)
    try:
        return path.relative_to(out).as_posix()
    except ValueError:
        return path.as_posix()
