"""``tdcontrol run``: one custom run (a paper case with overrides, a TOML run file, or a robot
scenario)."""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from .. import _validate as v
from ..errors import TdcontrolError
from ..plants.robots import ARMS, TWO_LINK
from ._common import (
    Command,
    UsageError,
    add_formats,
    add_robot,
    deg_pair,
    finish_run,
    joint_labels,
    per_joint_header,
    positive_float,
    progress,
    robot_run_command,
    say,
    text_table,
)
from ._options import (
    add_controller_option,
    add_out_option,
    add_set_option,
    apply_sets,
    load_run_file,
    set_values,
)


def _configure_run(p: argparse.ArgumentParser) -> None:
    p.add_argument("--case", type=int, choices=(1, 2, 3), metavar="N",
                   help="start from the paper's case N (1, 2 or 3); overrides the file's "
                        "'case'")
    p.add_argument("--config", type=Path, metavar="FILE.toml",
                   help="run file (TOML) naming the trajectory, controller, plant, disturbance "
                        "and noise; see the examples/ folder")
    add_controller_option(p, "tdc, ntsm, cntsm, antsm or computed-torque (default: the file's, "
                             "or antsm for a paper case)")
    add_set_option(p, "override one setting, VALUE read as TOML (eta=30, M_bar=[0.05,0.06], "
                      "noise.variant=B, trajectory.points_deg=[...]); repeatable, applied after "
                      "the file and the other flags")
    add_robot(p, "two-link: the paper's arm, the case of --case (default 1); panda, ur5 or "
                 "iiwa: a robot scenario instead (MuJoCo, needs pip install "
                 "'tdcontrol[robots]'), with --scenario, --controller, --set (the "
                 "overrides of tdcontrol.cases.scenarios.run_scenario: eta=300, "
                 "payload_mass=3, payload_time=2.5, noise_sigma=0...) and --duration")
    p.add_argument("--scenario", metavar="NAME",
                   help="the robot scenario: payload, tracking or circle with --robot, or "
                        "the full name (panda-payload, ur5-tracking, iiwa-tracking, "
                        "panda-circle: the flange tracks a circle, task-space controllers); "
                        "default with --robot: its first scenario")
    add_out_option(p, "output directory (default: tdcontrol-run)", default="tdcontrol-run",
                   type=Path)
    p.add_argument("--duration", type=positive_float, metavar="SECONDS",
                   help="simulated time [s] (default: the case's, the file's or the "
                        "scenario's)")
    add_formats(p)


def _run_run(args) -> int:
    from .. import _atomic
    from ..cases import run_files as config
    from ..studies.reproduce import RunSet, write_run_set

    if args.robot == TWO_LINK:
        if args.scenario is not None or args.config is not None:
            raise UsageError("run: --robot two-link is the paper's arm: choose the case with "
                             "--case N, not --scenario or --config")
        args.case = 1 if args.case is None else args.case
    elif args.robot is not None or args.scenario is not None:
        return _run_robot(args)
    if args.case is None and args.config is None:
        raise UsageError(_missing_set_up(args.controller))
    doc = load_run_file(args.config) if args.config is not None else {}
    if args.case is not None:
        doc["case"] = args.case
    for key, value in (("controller", ("name", args.controller)),
                       ("run", ("duration", args.duration))):
        if value[1] is not None:
            table = doc.setdefault(key, {})
            if isinstance(table, dict):
                table[value[0]] = value[1]
    prefix = f"{args.config}: " if args.config is not None else ""
    try:
        config.from_document(doc)
    except TdcontrolError as exc:
        raise TdcontrolError(f"{prefix}{exc}") from exc
    doc, cfg = apply_sets(doc, args.sets, "after --set")
    if isinstance(cfg, config.TaskRunConfig):
        return _run_task_file(args, doc, cfg)
    # A run file's MuJoCo plant steps in Python for seconds: the bar counts its samples (a
    # compiled run reports only its start and its end).
    bar = progress(args, unit="samples")
    try:
        result = cfg.run(progress=lambda done, total: bar("simulate", done, total, cfg.label))
    finally:
        bar.close()
    name = cfg.controller.name
    windows = tuple((a, min(b, cfg.duration)) for a, b in cfg.windows if a < cfg.duration)
    rs = RunSet(key=cfg.label, case=cfg.case, noise_variant=None if cfg.noise is None else
                cfg.noise.variant, duration=cfg.duration, windows=windows,
                results={name: result})
    out = Path(args.out)
    paths = write_run_set(rs, out, formats=args.formats, figure_controllers=None,
                          settings={"config": doc, "label": cfg.label},
                          window_names=None, title=f"{cfg.label} ({name})")
    _atomic.write_text(out / "run.toml", config.dumps(doc))
    rec = paths["document"]["controllers"][name]
    say(args, _run_table(cfg.label, name, rec, result, getattr(cfg.plant, "joint_names", None)))
    say(args, f"wrote {paths['metrics']}, figures and results/{name}.npz in {out}")
    return finish_run(args, result, out, rec, label=cfg.label, controller=name)


def _run_task_file(args, doc: dict, cfg) -> int:
    """A run file of a task-space case (``case = "case1-cartesian"`` or ``"panda-circle"``):
    the case's run, and in ``args.out`` metrics.json (the Cartesian position RMSE [mm] per
    window of the case), the end-effector figure, results/<controller>.npz and run.toml."""
    import json

    import numpy as np

    from .. import _atomic
    from .._version import __version__
    from ..cases import run_files as config
    from ..metrics import position_rmse
    from ..plotting import end_effector_figure, save_figure
    from ._task_space import position_table

    bar = progress(args, unit="samples")
    try:
        result = cfg.run(progress=lambda done, total: bar("simulate", done, total, cfg.label))
    finally:
        bar.close()
    name = cfg.controller
    t_end = float(result.t[-1])
    spans = (result.info.scenario or {}).get("windows") or {"after 1 s": (1.0, t_end)}
    windows = {}
    for label, (t0, t1) in spans.items():
        if t0 < min(t1, t_end):
            val = position_rmse(result, (t0, min(t1, t_end)))
            windows[label] = val if math.isfinite(val) else None
    whole = position_rmse(result)
    rec = {"controller": result.controller, "status": result.status,
           "message": result.message, "position_rmse_mm": windows,
           "position_rmse_mm_whole_run": whole if math.isfinite(whole) else None,
           "max_abs_tau": np.abs(np.nan_to_num(result.tau)).max(axis=0).tolist(),
           "wall_time": result.wall_time}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    metrics = out / "metrics.json"
    _atomic.write_text(metrics, json.dumps(
        {"format": "tdcontrol.task_run_metrics", "tdcontrol_version": __version__,
         "case": cfg.case, "label": cfg.label, "settings": {"config": doc, "label": cfg.label},
         "controllers": {name: rec}}, indent=2, allow_nan=False))
    save_figure(end_effector_figure({name: result}, title=f"{cfg.label} ({name})"),
                out / f"{cfg.label}-end-effector", args.formats)
    result.save(out / "results" / f"{name}.npz")
    _atomic.write_text(out / "run.toml", config.dumps(doc))
    say(args, f"{cfg.label}, {name}, {float(result.t[-1]):g} s, {result.status}")
    say(args, position_table(rec))
    say(args, f"wrote {metrics}, the end-effector figure, results/{name}.npz and run.toml in "
              f"{out}")
    return finish_run(args, result, out, rec, label=cfg.label, controller=name)


def _missing_set_up(controller: str | None) -> str:
    """The error of a ``run`` without anything to run on: what it needs (a paper case, a run
    file or a robot), and for a misspelt ``--controller`` the closest name and the valid
    ones."""
    from ..controllers.registry import names

    needs = ("--case N (the paper's case 1, 2 or 3 on the two-link arm), --config FILE.toml "
             "(a run file: plant, trajectory, controller) or --robot NAME (a robot scenario on "
             f"{', '.join(a for a in ARMS if a != TWO_LINK)}; {TWO_LINK}: the paper's case 1)")
    valid = names(space="joint")
    if controller is None:
        return f"run: give what to run on: {needs}"
    if controller in valid:
        return f"run: give what to run --controller {controller} on: {needs}"
    hint = v.closest(controller, valid)
    return (f"run: unknown controller {controller!r} ("
            + (f"did you mean {hint!r}? " if hint else "")
            + f"valid: {', '.join(valid)}); then give what to run it on: {needs}")


def _run_table(label: str, name: str, rec: dict, result, names=None) -> str:
    """The summary of a run: one row (RMSE and peak torque per joint, ``j1 / j2``) for the
    paper's two joints; a row per joint, by the plant's joint names (else ``j1`` ... ``jn``),
    for more."""
    peak = [f"{abs(result.tau[:, j]).max():.1f}" for j in range(result.n)]
    if result.n <= 2:
        return text_table(
            [[label, name, deg_pair(rec["rmse"]), deg_pair(rec["rmse_after_1s"]),
              " / ".join(peak), result.status]],
            ["run", "controller", per_joint_header("RMSE", "deg", result.n, names),
             "RMSE t>=1s [deg]", per_joint_header("max|tau|", "N m", result.n, names),
             "status"])
    rows = [[joint, deg_pair([rec["rmse"][j]]), deg_pair([rec["rmse_after_1s"][j]]), peak[j]]
            for j, joint in enumerate(joint_labels(result.n, names))]
    return (f"{label}, {name}, {result.n} joints, {result.status}\n"
            + text_table(rows, ["joint", "RMSE [deg]", "RMSE t>=1s [deg]", "max|tau| [N m]"]))


def _scenario_of(robot: str | None, scenario: str | None) -> str:
    """The full scenario name from ``--robot`` (an arm of the catalogue, each has a
    scenario) and ``--scenario`` (usage error otherwise)."""
    from ..cases import scenarios

    specs = {name: scenarios.info(name) for name in scenarios.available()}
    if robot is None:
        if scenario in specs:
            return scenario
        kinds = {spec.kind for spec in specs.values()}
        hint = v.closest(scenario, specs)
        extra = (f"; the short name {scenario!r} needs --robot" if scenario in kinds else
                 (f" (did you mean {hint!r}?)" if hint else ""))
        raise UsageError(f"run: unknown scenario {scenario!r}; valid: {', '.join(specs)}"
                          + extra)
    own = {spec.kind: name for name, spec in specs.items() if spec.robot == robot}
    if scenario is None:
        # The robot's first scenario: its joint-space one (panda: payload, not circle).
        return next(iter(own.values()))
    if scenario in own:
        return own[scenario]
    if scenario in own.values():
        return scenario
    valid = ", ".join(f"{kind} ({name})" for kind, name in own.items())
    raise UsageError(f"run: robot {robot!r} has no scenario {scenario!r}; valid: {valid}")


def _robot_overrides(args, allowed) -> dict:
    """``--duration`` and the ``--set KEY=VALUE`` overrides of a robot run, in that order;
    ``allowed``: the scenario's override names."""
    overrides = {}
    if args.duration is not None:
        overrides["duration"] = args.duration
    overrides.update(set_values(args.sets, allowed))
    return overrides


def _run_robot(args) -> int:
    from .. import _atomic
    from .._version import __version__
    from ..cases import scenarios
    from ..studies import report
    from ..studies.reproduce import ScenarioSet, report_entry, write_scenario_set

    if args.case is not None or args.config is not None:
        raise UsageError("run: a robot scenario (--robot/--scenario) cannot be combined with "
                         "--case or --config")
    name = _scenario_of(args.robot, args.scenario)
    controller = args.controller or "antsm"
    spec = scenarios.info(name)
    if isinstance(spec, scenarios.TaskScenarioSpec):
        from ._task_space import run_task_robot

        return run_task_robot(args, spec, controller, _robot_overrides(args, spec.overrides))
    overrides = _robot_overrides(args, scenarios.OVERRIDES)
    bar = progress(args, unit="samples")
    start = time.perf_counter()
    try:
        result = scenarios.run_scenario(
            name, controller, progress=lambda done, total: bar(
                "simulate", done, total, f"{name} {controller}"), **overrides)
    finally:
        bar.close()
    wall = time.perf_counter() - start
    ss = ScenarioSet(name=name, results={controller: result}, duration=float(result.t[-1]),
                     full_duration=spec.duration, wall_time=wall)
    command = robot_run_command(args, spec.robot, spec.kind, controller)
    out = Path(args.out)
    key = f"{name}-{controller}"
    paths = write_scenario_set(ss, out, formats=args.formats, figure_controllers=None,
                               settings={"overrides": overrides, "command": command}, key=key)
    md, html = report.render_scenario_run(report_entry(ss, paths, out), out, command=command,
                                          version=__version__, key=key)
    _atomic.write_text(out / "report.md", md)
    _atomic.write_text(out / "report.html", html)
    doc = paths["document"]
    rec = doc["controllers"][controller]
    rows = []
    for w in report.scenario_winners(doc):
        per_joint = rec["windows"].get(w["window"]) if w["span"] else rec[
            "rmse" if w["window"] == "whole run" else "rmse_after_1s"]
        rows.append([w["window"], deg_pair(per_joint),
                     f"{math.degrees(w['ranking'][0][1]):.4f}"])
    say(args, f"{name} ({spec.title}), {controller}, {ss.duration:g} s, {result.status}; "
          f"saturated {max(rec['saturation_fraction'] or [0.0]):.1%} of the samples")
    say(args, text_table(rows, ["window", "RMSE per joint [deg]", "all joints [deg]"]))
    say(args, f"wrote {paths['metrics']}, report.html, figures and results/{controller}.npz "
              f"in {out}")
    return finish_run(args, result, out, rec, scenario=name, controller=controller)


COMMAND = Command(
    "run", "simulate one custom run (a paper case with overrides, a TOML run file, "
    "or a robot scenario)",
    "Simulate one controller on a paper case (--case, with --set overrides) or on the "
    "set-up of a TOML run file (--config); flags override the file. Writes, in DIR: "
    "metrics.json and metrics.csv (the schema of reproduce, one controller), "
    "<label>-overview.png, <label>-zoom.png (when the run has zoom windows), "
    "results/<controller>.npz and run.toml (the run file that repeats the run). "
    "With --robot/--scenario, one controller on a robot scenario (MuJoCo): "
    "metrics.json (tdcontrol.studies.documents.scenario_document, windows 'before payload' and "
    "'after payload'), metrics.csv, <scenario>-<controller>-overview.png (a row per "
    "joint), <scenario>-<controller>-zoom.png (with a payload in the run), "
    "results/<controller>.npz, and report.md / report.html with the RMSE tables and "
    "the settings (the overrides are in metrics.json).",
    _configure_run, _run_run)
