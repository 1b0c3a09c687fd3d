"""``design``: the first day with a new robot. From a robot description and a sample period to
a run file that works, with the reasons written down.

:func:`design` loads the model (an MJCF or URDF file through
:meth:`~tdcontrol.plants.mujoco.MujocoPlant.from_file`, so the arm is the joints its actuators
drive, or a robot of :mod:`tdcontrol.plants.robots`), then

1. chooses ``M_bar`` for the sampled loop with :func:`~tdcontrol.analysis.suggest_M_bar`, on
   configurations sampled in the region the trajectory visits (plus ``bounds_margin``, inside
   the joint limits), and reports the predicted acceleration-error poles and the
   continuous-time TDE measure;
2. takes the default gains for ``dt`` (:func:`~tdcontrol.controllers.gains_for_dt`), ``L = dt``
   and the model's torque limits as ``tau_max`` (so the TDE sees the torque actually applied);
3. runs a verification simulation of each controller compared (default TDC and ANTSM) along
   the trajectory: the user's, or by default a sum of slow sinusoids about the home
   configuration, one frequency per joint, inside the joint limits;
4. writes ``design.toml`` (a run file for ``tdcontrol run --config``), ``design.png`` and
   ``report.md``.

>>> from tdcontrol.studies.design import design                         # doctest: +SKIP
>>> d = design("arm.xml", dt=0.02, out="arm-design")            # doctest: +SKIP
>>> d.verification["antsm"]["saturation"]                       # doctest: +SKIP
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import _validate as v
from ..analysis import suggest_M_bar
from ..controllers import NAMES, build, gains_for_dt, time_scale_for_dt
from ..controllers.registry import is_model_based
from ..errors import ParameterError
from ..plants import Plant, TwoLinkArm
from ..simulation import Result, simulate
from ..trajectories import Sinusoid, Trajectory

__all__ = ["Design", "design", "default_trajectory", "load_plant", "saturation", "report",
           "CONTROLLERS"]

_OWN = "design"
#: The controllers a design can choose and compare: the model-free laws of the registry.
CONTROLLERS = tuple(name for name in NAMES if not is_model_based(name))
#: Amplitude [rad] of the default trajectory on a joint with a wide (or no) range.
DEFAULT_AMPLITUDE = 0.4
#: Lowest frequency [Hz] of the default trajectory; joint i moves at BASE * (1 + 0.3 i).
BASE_FREQUENCY = 0.1


@dataclass(frozen=True)
class Design:
    """What :func:`design` chose, why, and how it verified it.

    Attributes:
        model: the model as given (file or robot name). plant: the plant built from it.
        dt: sample period [s]. substeps: engine steps per sample of the verification.
        controller: the name of the controller written into the run file.
        gains: its gains (paper names); M_bar [kg m^2] (n,); tau_max [N m] (n,) or None.
        suggestion: the :class:`~tdcontrol.analysis.MbarSuggestion`.
        bounds: the sampled region [rad], shape (n, 2).
        time_scale: ``T_s`` of the gain rule at ``dt``.
        trajectory, duration [s]: the verification reference.
        verification: per controller compared, ``{"status", "message", "rmse" [rad],
            "max_abs_error" [rad], "saturation" (fraction of samples with a joint at its
            limit), "saturation_per_joint"}``.
        results: the verification :class:`~tdcontrol.Result` per controller.
        document: the run file (a dict; :func:`tdcontrol.config.dumps` writes it).
        name, joint_names: of the plant (generic ones for a plant without them).
        wall_time: seconds the design took. files: what was written, by role.
    """

    model: str
    plant: object
    dt: float
    substeps: int
    controller: str
    gains: dict
    M_bar: np.ndarray
    tau_max: np.ndarray | None
    suggestion: object
    bounds: np.ndarray
    time_scale: float
    trajectory: Trajectory
    duration: float
    verification: dict
    results: dict
    document: dict
    name: str = ""
    joint_names: tuple = ()
    wall_time: float = 0.0
    files: dict = field(default_factory=dict)


def saturation(result: Result, limit) -> tuple[float, np.ndarray]:
    """The fraction of samples at which some joint's torque sits at its limit, and the
    fraction per joint. ``limit`` [N m], shape (n,) (``inf`` where unlimited) or None."""
    if limit is None:
        return 0.0, np.zeros(result.n)
    at = np.abs(result.tau) >= np.asarray(limit) * (1.0 - 1e-9)
    return float(np.mean(np.any(at, axis=1))), np.mean(at, axis=0)


def default_trajectory(plant, amplitude: float = DEFAULT_AMPLITUDE,
                       base_frequency: float = BASE_FREQUENCY) -> Sinusoid:
    """Slow sinusoids about the plant's home configuration, inside its joint limits.

    Joint ``i`` moves at ``base_frequency * (1 + 0.3 i)`` [Hz] (no two joints in step, so every
    coupling of ``M(q)`` is excited) with the amplitude ``min(amplitude, range / 4)`` [rad],
    about the home clipped to keep the motion inside the range.
    """
    n = plant.n
    lim = np.asarray(getattr(plant, "joint_limits", np.full((n, 2), [-np.inf, np.inf])))
    lo, hi = lim[:, 0], lim[:, 1]
    span = np.where(np.isfinite(hi - lo), hi - lo, np.inf)
    amp = np.minimum(amplitude, span / 4.0)
    home = np.asarray(getattr(plant, "home", np.zeros(n)), dtype=float)
    centre = np.clip(home, np.where(np.isfinite(lo), lo + amp, -np.inf),
                     np.where(np.isfinite(hi), hi - amp, np.inf))
    freq = base_frequency * (1.0 + 0.3 * np.arange(n))
    return Sinusoid(amp, freq, 0.0, centre, n=n)


def load_plant(model, dt):
    """``(plant, run-file plant table, substeps)`` for ``model`` at ``dt`` [s]: the model's
    timestep is kept when ``dt`` is a whole number of it, else the engine steps ``dt /
    substeps`` with substeps chosen to be no longer than the model's step."""
    from ..plants.mujoco import MujocoPlant

    if isinstance(model, Plant):
        # A plant object: the two-link arm can be named in a run file, others cannot.
        table = ({"kind": "two-link", **model.params()} if isinstance(model, TwoLinkArm)
                 else None)
        return model, table, 10
    if isinstance(model, str) and not model.lstrip().startswith("<") and not Path(
            model).suffix:
        from ..plants import robots

        plant = robots.load(model)
        return plant, {"kind": "robot", "name": model}, 10
    path = Path(model)
    plant = MujocoPlant.from_file(path)
    step = float(plant.model.opt.timestep)
    ratio = dt / step
    if abs(ratio - round(ratio)) <= 1e-9 * ratio and round(ratio) >= 1:
        return plant, {"kind": "mujoco", "file": str(path)}, int(round(ratio))
    substeps = max(1, math.ceil(ratio - 1e-9))
    plant = MujocoPlant.from_file(path, timestep=None)
    return plant, {"kind": "mujoco", "file": str(path), "timestep": "substeps"}, substeps


def _bounds(plant, trajectory, duration, margin):
    t = np.linspace(0.0, duration, 2001)
    q = trajectory.sample(t)[0]
    lo, hi = q.min(axis=0) - margin, q.max(axis=0) + margin
    lim = np.asarray(getattr(plant, "joint_limits", np.full((plant.n, 2), [-np.inf, np.inf])))
    return np.stack([np.maximum(lo, lim[:, 0]), np.minimum(hi, lim[:, 1])], axis=1)


def _as_list(x):
    arr = np.asarray(x, dtype=float)
    return arr.tolist()


def design(model, dt: float, *, trajectory: Trajectory | None = None,
           duration: float | None = None, controller: str | None = None,
           compare=("tdc", "antsm"), out=None, bounds_margin: float = 0.2,
           n_samples: int = 500, seed: int = 0, criterion: str = "poles") -> Design:
    """Choose ``M_bar`` and gains for ``model`` at the sample period ``dt``, verify them in
    simulation, and (with ``out``) write the run file, a figure and a report.

    Args:
        model: an MJCF (``.xml``) or URDF (``.urdf``) file, a robot of
            :func:`tdcontrol.plants.robots.available` (``"panda"``), or a :class:`~tdcontrol.Plant`
            (a run file is written only for plants it can name: the two-link arm).
        dt: control sample period [s].
        trajectory: the verification reference (default :func:`default_trajectory`).
        duration: of the verification [s] (default: 10 s, or the trajectory's end if sooner).
        controller: the law written into the run file, one of :data:`CONTROLLERS`; default:
            the one of ``compare`` that completed with the lowest mean RMSE over ``t >= 1 s``
            among those at a torque limit in at most 5 % of the samples (else the lowest).
        compare: the laws simulated for the report (``controller`` is always among them).
        out: a directory to write ``design.toml``, ``design.png`` and ``report.md`` into.
        bounds_margin: [rad] added around the trajectory's range for the ``M_bar`` samples.
        n_samples, seed, criterion: for :func:`~tdcontrol.analysis.suggest_M_bar`.

    Returns:
        A :class:`Design`.
    """
    start = time.perf_counter()
    dt = v.check_number(_OWN, "dt", dt, lo=0.0, lo_open=True)
    if controller is not None:
        controller = v.check_choice(_OWN, "controller", controller, CONTROLLERS)
    compare = tuple(dict.fromkeys([*(v.check_choice(_OWN, "compare", c, CONTROLLERS)
                                     for c in compare), *([controller] if controller else [])]))
    bounds_margin = v.check_number(_OWN, "bounds_margin", bounds_margin, lo=0.0)
    plant, plant_table, substeps = load_plant(model, dt)
    n = plant.n
    if trajectory is None:
        trajectory = default_trajectory(plant)
    elif not isinstance(trajectory, Trajectory) or trajectory.n != n:
        raise ParameterError(f"{_OWN}.trajectory must be a Trajectory of {n} joints, got "
                             f"{v.fmt(trajectory)}", owner=_OWN, name="trajectory",
                             value=trajectory)
    if duration is None:
        duration = min(10.0, trajectory.duration)
    duration = round(v.check_number(_OWN, "duration", duration, lo=0.0, lo_open=True) / dt) * dt
    bounds = _bounds(plant, trajectory, duration, bounds_margin)
    sug = suggest_M_bar(plant, n_samples=n_samples, seed=seed, bounds=bounds,
                        criterion=criterion)
    M_bar = np.asarray(sug.M_bar, dtype=float)
    limit = plant.torque_limit
    tau_max = None if limit is None else np.asarray(limit, dtype=float)

    verification, results = {}, {}
    for name in compare:
        gains = gains_for_dt(name, dt)
        ctrl = build(name, n, dt=dt, M_bar=M_bar, tau_max=tau_max, **gains)
        res = simulate(plant, ctrl, trajectory, duration=duration, dt=dt, substeps=substeps)
        frac, per_joint = saturation(res, tau_max)
        m = res.metrics()
        verification[name] = {"status": res.status, "message": res.message,
                              "rmse": m["rmse"], "rmse_after_1s": m["rmse_after_1s"],
                              "max_abs_error": m["max_abs_error"],
                              "saturation": frac, "saturation_per_joint": per_joint.tolist()}
        results[name] = res

    if controller is None:
        controller = _best(verification)
    gains = gains_for_dt(controller, dt)
    ctrl_table = {"name": controller, **gains, "M_bar": _as_list(M_bar)}
    if tau_max is not None:
        # A joint without a limit gets a huge finite one (tau_max must be finite).
        ctrl_table["tau_max"] = [x if math.isfinite(x) else 1e300 for x in _as_list(tau_max)]
    document = {
        "label": f"design-{controller}",
        "run": {"duration": duration, "dt": dt, "substeps": substeps},
        "controller": ctrl_table,
        "plant": None if plant_table is None else dict(plant_table),
        "trajectory": trajectory.to_dict(),
    }
    d = Design(model=model if isinstance(model, str) else str(getattr(model, "name", model)),
               plant=plant, dt=dt, substeps=substeps, controller=controller,
               gains=gains, M_bar=M_bar, tau_max=tau_max, suggestion=sug, bounds=bounds,
               time_scale=time_scale_for_dt(dt), trajectory=trajectory, duration=duration,
               verification=verification, results=results, document=document,
               name=str(getattr(plant, "name", type(plant).__name__)),
               joint_names=tuple(getattr(plant, "joint_names",
                                         [f"joint {i + 1}" for i in range(n)])))
    files = {} if out is None else _write(d, Path(out))
    return Design(**{**d.__dict__, "wall_time": time.perf_counter() - start, "files": files})


def _best(verification: dict) -> str:
    """The law that tracked best after the start-up (see :func:`design`'s ``controller``)."""

    def score(name):
        rec = verification[name]
        after = [x for x in (rec["rmse_after_1s"] or []) if x is not None]
        rmse = float(np.mean(after)) if after else float(np.mean(rec["rmse"]))
        return (rec["status"] != "ok", rec["saturation"] > 0.05, rmse)

    return min(verification, key=score)


# -- writing -------------------------------------------------------------------------------------


def _write(d: Design, out: Path) -> dict:
    from .. import _atomic
    from ..cases.run_files import dumps

    if d.document["plant"] is None:
        raise ParameterError(f"{_OWN}.out: a run file cannot name a {type(d.plant).__name__}; "
                             "pass out=None, or a model file", owner=_OWN, name="out")
    out.mkdir(parents=True, exist_ok=True)
    doc = {**d.document, "plant": dict(d.document["plant"])}
    if doc["plant"].get("kind") == "mujoco":
        # The run file names the model relative to itself, so the folder can move with it.
        # A model inside the output folder is named relative to the run file (the folder can
        # move); any other by its absolute path.
        path = Path(doc["plant"]["file"]).resolve()
        try:
            doc["plant"]["file"] = str(path.relative_to(out.resolve()))
        except ValueError:
            doc["plant"]["file"] = str(path)
    files = {"run": out / "design.toml", "report": out / "report.md",
             "figure": out / "design.png"}
    _atomic.write_text(files["run"], dumps(doc))
    _atomic.write_text(files["report"], report(d))
    from ..plotting import design_figure, save_figure

    save_figure(design_figure(d), files["figure"])
    return files


def _fmt(values, digits=4) -> str:
    return ", ".join(f"{x:.{digits}g}" for x in values)


def report(d: Design) -> str:
    """The Markdown report of a design: what it chose, why, and the verification."""
    plant, sug = d.plant, d.suggestion
    lines = [f"# Design for {d.name} at dt = {d.dt:g} s ({1.0 / d.dt:g} Hz)", ""]
    lines += ["## Plant", "",
              f"- Model: `{Path(d.model).name if Path(d.model).suffix else d.model}`, "
              f"{plant.n} joints: {', '.join(d.joint_names)}.",
              f"- As simulated: `{plant!r}`."]
    locked = getattr(plant, "locked", ())
    if locked:
        lines.append(f"- Locked at their reference position: {', '.join(locked)} (not driven "
                     "by an actuator).")
    lim = d.tau_max
    lines.append("- Torque limits [N m]: " + (_fmt(lim) if lim is not None else "none") +
                 " (from the model's actuators; the controller gets them as `tau_max`, so the "
                 "TDE sees the torque actually applied).")
    lines.append(f"- Verification: {d.substeps} engine step(s) per sample of "
                 f"{d.dt / d.substeps:g} s.")
    lo, hi = sug.poles
    lines += ["", "## M_bar", "",
              f"- `M_bar = diag({_fmt(d.M_bar)})` kg m^2, from `analysis.suggest_M_bar` on "
              f"{len(sug.condition.values)} configurations sampled in the range the "
              "trajectory visits plus a margin, inside the joint limits:",
              "  " + ", ".join(f"[{a:.3g}, {b:.3g}]" for a, b in d.bounds) + " rad.",
              "- Why: in the sampled loop the acceleration error follows "
              "`eps_k = (I - M^-1 M_bar) eps_(k-1) + ...`; its poles `1 - mu` must stay inside "
              "the unit circle, and away from -1 (chattering, noise amplified). The rule keeps "
              f"every pole above -{sug.max_negative_pole:g} and makes the slowest as fast as "
              "that allows.",
              f"- Predicted poles over the samples: [{lo:.4f}, {hi:.4f}]; worst |pole| "
              f"{sug.worst_pole:.4f} (the TDE error shrinks at least by this factor per sample); "
              f"target for the highest pole 1 - margin = {sug.target:g}: "
              f"{'met' if sug.ok else 'not met, no diagonal does better on these samples'}.",
              f"- Continuous-time TDE measure max ||I - M^-1 M_bar||_2 = {sug.value:.4f} "
              f"({'below' if sug.value < 1 else 'not below'} 1; sufficient, not necessary)."]
    lines += ["", "## Gains", "",
              f"- `{d.controller}` (the compared law that tracked best after 1 s without "
              "sitting at a torque limit, unless one was asked for), with the paper's gains "
              f"moved to dt = {d.dt:g} s by "
              f"`controllers.gains_for_dt` (time scale T_s = {d.time_scale:g}: the paper's at "
              "1 kHz, slower below 100 Hz).",
              "- " + ", ".join(f"{k} = {val:.4g}" for k, val in d.gains.items()) + f"; "
              f"L = dt = {d.dt:g} s."]
    lines += ["", "## Verification", "",
              f"{d.duration:g} s along `{d.trajectory.to_dict().get('kind', 'trajectory')}` "
              "from q_d(0) at rest.", "",
              "| controller | status | RMSE per joint [deg] | RMSE t >= 1 s [deg] | "
              "max error [deg] | saturated |",
              "|---|---|---|---|---|---|"]
    for name, rec in d.verification.items():
        rmse = np.degrees(np.asarray(rec["rmse"], dtype=float))
        mx = np.degrees(np.asarray(rec["max_abs_error"], dtype=float))
        after = np.degrees(np.asarray([np.nan if x is None else x
                                       for x in rec["rmse_after_1s"]], dtype=float))
        lines.append(f"| {name} | {rec['status']} | {_fmt(rmse, 3)} | {_fmt(after, 3)} | "
                     f"{_fmt(mx, 3)} | {100 * rec['saturation']:.1f} % |")
    lines += ["", "Saturated: the share of samples at which some joint's torque sits at its "
              "limit.", "", "## Files", "",
              "- `design.toml`: the run file (`tdcontrol run --config design.toml`).",
              "- `design.png`: tracking errors and torques of the verification, and the "
              "predicted poles.", ""]
    return "\n".join(lines)
