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


#: The figures of arms with more joints (extra ``robots``): file name -> what it shows.
ROBOT_FIGURES = {
    "panda-payload-overview.png": "the Panda payload scenario, one row per joint",
    "ur10-design.png": "tdcontrol design on example-robot-data's UR10 at 200 Hz",
    "panda-circle.png": "the Panda's flange on a circle, in task space",
}


def build_robots(out: Path = OUT) -> list[Path]:
    """Draw :data:`ROBOT_FIGURES` into ``out`` (needs MuJoCo and example-robot-data)."""
    from tdcontrol import cases
    from tdcontrol.plants import robots
    from tdcontrol.studies.design import design

    written = []
    runs = {name: cases.load("panda-payload", name).run() for name in ("antsm", "tdc")}
    fig = plotting.joint_overview_figure(
        runs, title="Panda payload scenario (7 joints): ANTSM and TDC", dpi=70)
    written += plotting.save_figure(fig, out / "panda-payload-overview.png")
    ur10 = robots.data_dir() / "ur_description" / "urdf" / "ur10_joint_limited_robot.urdf"
    designed = design(str(ur10), dt=0.005, latency_samples=1, n_samples=200, duration=6.0)
    written += plotting.save_figure(plotting.design_figure(designed), out / "ur10-design.png")
    circle = {"antsm": cases.load("panda-circle", "antsm").run()}
    fig = plotting.end_effector_figure(circle, title="panda-circle: the flange on a circle",
                                       dpi=70)
    written += plotting.save_figure(fig, out / "panda-circle.png")
    return written


def build(out: Path = OUT) -> list[Path]:
    """Draw every figure of :data:`FIGURES` and :data:`ROBOT_FIGURES` into ``out``; returns
    the files written."""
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
    return written + build_robots(out)


def on_pre_build(config, **kwargs) -> None:
    """MkDocs hook: every build redraws the figures, before the pages that show them are
    read, so the site never shows a figure of older code."""
    build()


if __name__ == "__main__":
    for path in build():
        print(path)
