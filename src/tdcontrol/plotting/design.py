"""The figure of :func:`tdcontrol.studies.design.design`: what the verification of a new
robot's design shows."""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["design_figure"]


def design_figure(design) -> Figure:
    """The verification of a :func:`tdcontrol.studies.design.design`: tracking error [deg] and
    torque as a fraction of its limit per joint, of the controller written into the run file,
    and the spectral radius of the sampled TDE loop (estimator and latency as designed) over the
    sampled configurations, with the verdict in the title.
    """
    res = design.results[design.controller]
    n = res.n
    fig = Figure(figsize=(10.0, 7.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax_e, ax_t, ax_p = fig.subplots(3, 1, height_ratios=(1.0, 1.0, 0.8))
    t = np.asarray(res.t)
    for j in range(n):
        ax_e.plot(t, np.rad2deg(res.error[:, j]), lw=0.8, label=design.joint_names[j])
    ax_e.set_ylabel("error q_d - q [deg]")
    verdict = getattr(design, "verdict", None)
    said = f"; verdict: {verdict.text}" if verdict is not None else ""
    ax_e.set_title(f"{design.name}: {design.controller} at dt = {design.dt:g} s, latency "
                   f"{getattr(design, 'latency_samples', 0)} sample(s){said}", fontsize=10)
    ax_e.legend(fontsize=7, ncol=min(n, 7), loc="upper right")
    limit = design.tau_max
    if limit is not None and np.all(np.isfinite(limit)):
        ax_t.plot(t, res.tau / np.asarray(limit), lw=0.6)
        ax_t.axhline(1.0, color="k", lw=0.6, ls="--")
        ax_t.axhline(-1.0, color="k", lw=0.6, ls="--")
        ax_t.set_ylabel("tau / tau_max")
        rec = design.verification[design.controller]
        ax_t.set_title(f"torque; at a limit in {100 * rec['saturation']:.1f} % of the samples",
                       fontsize=10)
    else:
        ax_t.plot(t, res.tau, lw=0.6)
        ax_t.set_ylabel("tau [N m]")
    ax_t.set_xlabel("t [s]")
    for ax in (ax_e, ax_t):
        ax.grid(True, lw=0.4, alpha=0.5)
    _loop_panel(ax_p, design)
    return fig


def _loop_panel(ax, design) -> None:
    """Histogram of the sampled TDE loop's spectral radius per configuration (1: the stability
    limit; the TDE error shrinks by about this factor per sample), with the predicted delay
    margin; the old pole range ``1 - mu`` when the suggestion has no loop model."""
    sug = design.suggestion
    loop = getattr(sug, "loop", None)
    if loop is None:
        ax.hist(np.asarray(sug.sample_poles).ravel(), bins=80, range=(-1.0, 1.0), color="0.4")
        ax.set_xlabel("pole 1 - mu over the samples (measured velocity, no latency)")
        ax.set_ylabel("count")
        return
    radii = np.asarray(loop.radii, dtype=float)
    lo = max(0.0, float(np.nanmin(radii)) - 0.05)
    ax.hist(radii, bins=80, range=(lo, max(1.02, float(np.nanmax(radii)) + 0.01)), color="0.4")
    ax.axvline(1.0, color="C3", lw=1.0, ls="--", label="stability limit 1")
    ax.set_xlabel(f"spectral radius of the sampled TDE loop per configuration "
                  f"({loop.settings.velocity} velocity, latency "
                  f"{loop.settings.latency_samples} sample(s))")
    ax.set_ylabel("count")
    margin = getattr(getattr(design, "verdict", None), "delay_margin", None)
    extra = "" if margin is None else f"; predicted delay margin {margin.samples} sample(s)"
    ax.set_title(f"worst spectral radius {loop.spectral_radius:.3f}{extra}", fontsize=10)
    ax.legend(fontsize=8)
