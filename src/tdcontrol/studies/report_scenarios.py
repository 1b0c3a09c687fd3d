"""The report's sections on robot scenarios (MuJoCo arms, joint and task space) and the
report of a single scenario run (:func:`render_scenario_run`, ``tdcontrol run --robot``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from ..controllers import registry
from .ranking import rms_over_joints, rmse_columns, rmse_values, scenario_winners
from .report_blocks import (
    _fig,
    _h,
    _num,
    _p,
    _table,
    _ul,
    blocks_to_html,
    blocks_to_markdown,
)

__all__ = ["render_scenario_run", "scenario_section", "robot_section", "task_space_section"]


def _law_gains(name: str) -> tuple:
    """The gains a table shows for controller ``name`` (none for a name it does not know)."""
    return registry.law_gains(name) if name in registry.NAMES else ()


def _joints(values, fn=_num) -> str:
    """A per-joint value: one number when every joint has the same, else ``j1 / j2 / ...``."""
    if not isinstance(values, list | tuple):
        return str(values) if isinstance(values, str | bool) else fn(values)
    if len(set(values)) == 1:
        return fn(values[0])
    return " / ".join(fn(x) for x in values)



def _rmse_table_blocks(document: Mapping) -> list:
    """The RMSE per controller, per joint and over all joints [deg], for the whole run, after
    the start-up and in each window of a scenario's document, with the largest share of
    saturated samples: a caption and a table per window."""
    recs = document["controllers"]
    n = len(next(iter(recs.values()))["rmse"])
    blocks = []
    for label, key, span in rmse_columns(document):
        rows = []
        for c, rec in recs.items():
            vals = rmse_values(rec, key, span) or [None] * n
            deg = [None if x is None else math.degrees(x) for x in vals]
            total = rms_over_joints(deg)
            sat = max(rec.get("saturation_fraction") or [0.0])
            rows.append([c, *("-" if x is None else f"{x:.4f}" for x in deg),
                         "-" if total is None else f"{total:.4f}", f"{sat:.2%}"])
        blocks.append(_p(f"RMSE [deg], {label}:"))
        blocks.append(_table(["controller", *(f"J{j + 1}" for j in range(n)), "all",
                              "saturated"], rows))
    return blocks


def _scenario_items(document) -> list[str]:
    """The settings of a scenario's runs, one sentence each."""
    s = document["settings"]
    sc = s["scenario"]
    tde = s.get("tde")
    ctrls = s.get("controllers", {})
    limit = sc.get("torque_limit")
    n = len(limit) if limit else len(next(iter(document["controllers"].values()))["rmse"])
    traj = s.get("trajectory", {})
    items = [
        f"Plant: the {sc['robot']} model in MuJoCo ({n} joints), integrated by fixed-step RK4 "
        f"at {s['substeps']} substeps per control sample of T = {s['dt'] * 1e3:g} ms, the "
        "torque held between samples"
        + (f"; torque limits {_joints(limit)} N m (the plant clips the torque and every "
           "controller is told the limit)" if limit else "") + ".",
        f"Reference: quintic segments through {len(traj.get('times', []))} configurations at "
        f"t = {', '.join(f'{x:g}' for x in traj.get('times', []))} s, at rest at each; "
        f"simulated {s['duration']:g} s"
        + (f" of the scenario's {s.get('full_duration', s['duration']):g} s (shortened)"
           if s.get("shortened") else "") + ".",
    ]
    if sc.get("payload_mass", 0.0) > 0.0:
        text = (f"Payload: a {sc['payload_mass']:g} kg point mass at the flange from "
                f"t = {sc['payload_time']:g} s")
        if sc["payload_time"] >= s["duration"]:
            text += ", after the end of this run: the run has no payload phase"
        items.append(text + ".")
    else:
        items.append("No payload.")
    sigma = sc.get("noise_sigma")
    if sigma and (max(sigma) if isinstance(sigma, list) else sigma) > 0.0:
        where = {"A": "added to the position that forms e, derivatives from the clean signal",
                 "B": "added to the measured position and carried through the finite "
                      "differences"}.get(sc.get("noise_variant"), "")
        items.append(f"Position-measurement noise: Gaussian, sigma = {_joints(sigma)} rad, "
                     f"variant {sc.get('noise_variant')} ({where}), seed {s.get('seed')}.")
    else:
        items.append("No measurement noise.")
    items.append(
        f"Added friction (on top of the model's): viscous Fv = {_joints(sc['Fv'])} N m s/rad, "
        f"Coulomb Fc = {_joints(sc['Fc'])} N m; disturbance tau_d = A sin(2 pi f t + phase) "
        f"with A = {_joints(sc['disturbance_amplitude'])} N m, "
        f"f = {_joints(sc['disturbance_frequency'])} Hz.")
    items.append(f"Gain rule: the paper's sliding-mode gains rescaled with the error scale "
                 f"eps = {sc['error_scale']:g} and the time scale T_s = {sc['time_scale']:g} "
                 "(`tdcontrol.cases.scenarios`).")
    for name, params in ctrls.items():
        keys = [k for k in _law_gains(name) if k in params]
        text = f"`{name}`: " + ", ".join(f"{k} = {_joints(params[k])}" for k in keys)
        if name == "computed-torque":
            text += (f"; nominal model {params.get('model', '')} (mass scale "
                     f"{sc.get('mass_scale', 1.0):g}, friction scale "
                     f"{_joints(sc.get('friction_scale', 1.0))}): it knows neither the "
                     "disturbance nor the payload")
        items.append(text + ".")
    if tde:
        source = tde.get("source")
        if source == "suggest_M_bar":
            source = "`suggest_M_bar` on the nominal model"
        text = (f"M_bar = diag({', '.join(_num(x, 3) for x in tde['M_bar'])}) kg m^2 "
                f"({source}); TDE condition max_q ||I - M(q)^-1 M_bar||_2 = "
                f"{tde['condition']:.4f} without the payload")
        if tde.get("condition_with_payload") is not None:
            text += f", {tde['condition_with_payload']:.4f} with it"
        text += (f", on configurations sampled in the box the via points span plus "
                 f"{tde.get('bounds_margin', 0):g} rad")
        if tde.get("source") == "suggest_M_bar" and not tde.get("suggestion_ok", True):
            text += (f"; no diagonal brings the highest sampled-loop pole to the target "
                     f"{tde['suggestion_target']:.3g} there, so this is the best one "
                     f"({tde['suggestion_best']:.4f})")
        items.append(text + ".")
    return items


_WINDOW_TEXT = {"whole run": "Over the whole run", "t >= 1 s": "After the start-up (t >= 1 s)",
                "before payload": "Before the payload", "after payload": "After the payload"}


def _winner_sentences(winners) -> list[str]:
    """One sentence per window naming the controller with the smallest RMSE, from the
    numbers of :func:`scenario_winners`."""
    out = []
    for w in winners:
        head = _WINDOW_TEXT.get(w["window"], f"In the window {w['window']!r}")
        if w["span"]:
            head += f" ({w['span'][0]:g}-{w['span'][1]:g} s)"
        ranking = dict(w["ranking"])
        best = w["winner"]
        text = (f"{head}: **{best}** has the smallest RMSE over all joints, "
                f"{math.degrees(ranking[best]):.4g} deg")
        if w["runner_up"] is not None:
            runner = w["runner_up"]
            text += (f", {w['ratio']:.3g} times below the runner-up {runner} "
                     f"({math.degrees(ranking[runner]):.4g} deg)" if w["ratio"] else
                     f", as does {runner}")
        text += f"; it is best on {w['joints_won'][best]} of {w['n_joints']} joints"
        rest = [f"{c} on {k}" for c, k in w["joints_won"].items() if k and c != best]
        if rest:
            text += f" ({', '.join(rest)})"
        names = [c for c, _ in w["ranking"]]
        if best != "antsm" and "antsm" in names:
            text += (f"; the proposed antsm ranks {names.index('antsm') + 1} of {len(names)} "
                     f"({math.degrees(ranking['antsm']):.4g} deg)")
        if w["left_out"]:
            text += f"; no value for {', '.join(w['left_out'])}"
        out.append(text + ".")
    return out


def _peak_table(entry: Mapping) -> tuple:
    """Peak torque per joint and controller as a share of the torque limit."""
    limit = entry["torque_limit"]
    peaks = entry["peaks"]
    n = len(next(iter(peaks.values())))
    header = ["controller"] + [f"J{j + 1}" for j in range(n)]
    rows = []
    for name, peak in peaks.items():
        if limit:
            rows.append([name] + [f"{p:.3g} ({p / lim:.0%})" for p, lim in
                                  zip(peak, limit, strict=True)])
        else:
            rows.append([name] + [f"{p:.3g}" for p in peak])
    if limit:
        rows.append(["limit"] + [f"{x:g}" for x in limit])
    return header, rows


def _scenario_figures(entry: Mapping, key: str) -> list:
    blocks = []
    for kind, caption in (
            ("overview", f"{key}: per joint the tracking error, the torque with its limit, the "
                         "TDE error h - h_hat and the adaptive gain K_hat; the dotted line marks "
                         "the payload."),
            ("zoom", f"{key}: tracking errors before, around and after the payload.")):
        fig = entry["figures"].get(kind)
        if fig:
            blocks.append(_fig(fig["path"], fig["png"], caption))
    return blocks


def scenario_section(entry: Mapping, level: int = 3, key: str | None = None) -> list:
    """The report blocks of one robot scenario: its settings, which controller tracks best,
    its figures, the RMSE table and the peak torques.

    Args:
        entry: one robot scenario of the study (its ``name``, ``title``, ``document``,
            durations and figures).
        level: the heading level of the section.
        key: the name the figure captions give the scenario; default its name.
    """
    document = entry["document"]
    key = key or entry["name"]
    blocks = [_h(level, f"{entry['name']}: {entry['title']}")]
    if entry["shortened"]:
        blocks.append(_p(f"**Shortened** to {entry['duration']:g} s of "
                         f"{entry['full_duration']:g} s: the numbers describe the shortened "
                         "runs."))
    blocks.append(_p("Settings (per-joint values read joint 1 / joint 2 / ...; a single value "
                     "holds for every joint):"))
    blocks.append(_ul(_scenario_items(document)))
    winners = scenario_winners(document)
    if len(document["controllers"]) > 1 and winners:
        blocks.append(_p("Which controller tracks best, from the RMSE over all joints (the RMS "
                         "of the per-joint RMSEs) in each window:"))
        blocks.append(_ul(_winner_sentences(winners)))
    blocks += _scenario_figures(entry, key)
    blocks.append(_p("Errors in degrees; `all` is the RMS over the joints of the per-joint "
                     "RMSE; `saturated` is the largest share of samples at which a joint's "
                     "torque sat at its limit (`metrics.json` holds the values in radians)."))
    blocks += _rmse_table_blocks(document)
    header, rows = _peak_table(entry)
    blocks.append(_p("Peak torque |tau| [N m] per joint, as a share of the limit:"))
    blocks.append(_table(header, rows))
    return blocks


def robot_section(robots) -> list:
    """The report's "Robots" section: an introduction, then :func:`scenario_section` of every
    entry of ``robots`` (the robot scenarios of the study)."""
    blocks = [_h(2, "Robots")]
    blocks.append(_p(
        "Beyond the paper: the same controllers on MuJoCo models of real arms, the scenarios "
        "of `tdcontrol.cases.scenarios`. The sliding-mode gains keep the paper's dimensionless "
        "structure, rescaled to each arm; M_bar is a constant diagonal chosen on the nominal "
        "model; computed torque uses the nominal model. The figures show the TDC family, as "
        "for the paper's cases; computed torque is in the tables. Simulating the "
        f"{sum(len(e['document']['controllers']) for e in robots)} robot runs took "
        f"{sum(e['wall_time'] for e in robots):.1f} s."))
    for entry in robots:
        blocks += scenario_section(entry)
    return blocks


#: What each controller of a task-space scenario stands for.
_TASK_ROLES = {"antsm": "proposed, eq. 39, in task space", "cntsm": "Controller 2, eq. 37, "
               "in task space", "ntsm": "Controller 3, eq. 38, in task space",
               "tdc": "classical TDC, eq. 6, in task space",
               "antsm-joint": "ANTSM in joint space, through inverse kinematics",
               "computed-torque": "operational-space computed torque, nominal model"}


def task_space_section(entries) -> list:
    """The task-space scenarios: the end effector's position RMSE [mm] and figure. Each entry:
    ``name``, ``document`` (:func:`tdcontrol.studies.task_space.task_scenario_document`) and
    ``figure`` (``{"path", "png"}`` or None)."""
    blocks = [_h(2, "Robots in task space")]
    blocks.append(_p(
        "The same laws on the end-effector error (`tdcontrol.cases.task_space`): the sliding "
        "surface and reaching law act on x_d - x, the TDE stays in joint space, the task "
        "acceleration is resolved by damped least squares with a nullspace posture task. "
        "Errors are the Euclidean distance |x_d - x| in mm."))
    for entry in entries:
        doc = entry["document"]
        blocks.append(_h(3, f"{entry['name']}: {doc['title']}"))
        labels = list(doc["windows"])
        rows = []
        for name, rec in doc["controllers"].items():
            rows.append([name, _TASK_ROLES.get(name, ""),
                         *(_num(rec["position_rmse_mm"][w], 4) for w in labels),
                         _num(rec["position_rmse_mm_whole_run"], 4), rec["status"]])
        blocks.append(_table(["controller", "role", *(f"{w} [mm]" for w in labels),
                              "whole run [mm]", "status"], rows))
        fig = entry.get("figure")
        if fig:
            blocks.append(_fig(fig["path"], fig["png"],
                               f"{entry['name']}: the end effector against its reference, the "
                               "distance |x_d - x| (log scale) and the path."))
    return blocks


def render_scenario_run(entry: Mapping, out, *, command: str = "", version: str = "",
                        key: str | None = None) -> tuple[str, str]:
    """The Markdown and HTML report of a single robot-scenario run (``tdcontrol run
    --robot``).

    Args:
        entry: the written scenario set as plain data
            (:func:`tdcontrol.studies.reproduce.report_entry`).
        out: the output directory (figure links in the entry are relative to it).
        command: the command line that made the run, quoted in the report.
        version: the tdcontrol version that made it.
        key: the figures' file name prefix.

    Returns:
        ``(markdown, html)``.
    """
    records = entry["document"]["controllers"]
    title = f"tdcontrol run: {entry['name']} with {', '.join(records)}"
    blocks = [_h(1, title)]
    blocks.append(_p(f"Generated by tdcontrol {version}"
                     + (f" (`{command}`)" if command else "") + ". Simulating took "
                     f"{entry['wall_time']:.1f} s."))
    for name, rec in records.items():
        if rec["status"] != "ok":
            blocks.append(_p(f"**{name} diverged**: {rec['message']}"))
    blocks += scenario_section(entry, level=2, key=key)
    key = key or entry["name"]
    blocks.append(_h(2, "Files"))
    blocks.append(_ul([
        "`report.md`, `report.html`: this report (the HTML embeds its figures).",
        "`metrics.json`: `{scenario, label, case, title, settings, controllers: {name: "
        "metrics}, tdcontrol_version}`, one value per joint, in SI units (angles in rad); "
        "`metrics.csv`: the same values, one row per controller x metric (x window) x joint.",
        f"`{key}-overview.png`"
        + (f", `{key}-zoom.png`" if entry["figures"].get("zoom") else "")
        + ": the figures.",
        "`results/<controller>.npz`: each run, `tdcontrol.Result.load(path)` reads it.",
    ]))
    return blocks_to_markdown(blocks), blocks_to_html(blocks, title)
