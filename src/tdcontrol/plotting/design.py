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
    and the predicted acceleration-error poles of ``M_bar`` over the sampled configurations.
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
    ax_e.set_title(f"{design.name}: {design.controller} at dt = {design.dt:g} s, "
                   f"M_bar and gains of the design", fontsize=10)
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
    sug = design.suggestion
    ax_p.hist(np.asarray(sug.sample_poles).ravel(), bins=80, range=(-1.0, 1.0), color="0.4")
    ax_p.axvline(-sug.max_negative_pole, color="C3", lw=1.0, ls="--",
                 label=f"lowest accepted ({-sug.max_negative_pole:g})")
    ax_p.axvline(sug.target, color="C2", lw=1.0, ls="--", label=f"target ({sug.target:g})")
    ax_p.set_xlim(-1.0, 1.0)
    ax_p.set_xlabel("acceleration-error pole 1 - mu of I - M(q)^-1 M_bar over the samples")
    ax_p.set_ylabel("count")
    ax_p.set_title(f"predicted poles in [{sug.poles[0]:.3f}, {sug.poles[1]:.3f}], worst |pole| "
                   f"{sug.worst_pole:.3f}", fontsize=10)
    ax_p.legend(fontsize=8)
    return fig
