"""``tdcontrol export-c``: portable C99 of a model-free controller, the TDC family and the
baselines ``pid`` and ``tde-sta`` (:func:`tdcontrol.deploy.export_c`)."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from ..plants.robots import TWO_LINK
from . import _options
from ._common import (
    EXIT_OK,
    PROG,
    Command,
    UsageError,
    add_robot,
    default_out,
    emit,
    exportable,
    exportable_controllers,
    positive_float,
    positive_int,
    robot_joints,
    robot_plant,
    say,
)


def _configure(p: argparse.ArgumentParser) -> None:
    _options.add_controller_option(
        p, f"{', '.join(exportable_controllers())}: the model-free controllers, whose gains "
           "--set takes by their paper names (default: the run file's with --config)",
        type=exportable, choices=exportable_controllers())
    add_robot(p, "the plant the controller is for: two-link (the paper's arm) or a robot of "
                 "the catalogue (panda, ur5, iiwa; needs pip install 'tdcontrol[robots]'): "
                 "its joints are the default of --joints and its torque limits that of "
                 "tau_max")
    p.add_argument("--joints", type=positive_int, metavar="N",
                   help="number of joints (default: 2, the robot's with --robot, or the run "
                        "file's plant)")
    p.add_argument("--dt", type=positive_float, metavar="SECONDS",
                   help="sample period [s]; the TDE delay L defaults to one sample of it "
                        "(default: 0.001)")
    _options.add_set_option(
        p, "a gain by its paper name, VALUE read as TOML (eta=30, M_bar=[0.05,0.06], "
           "switching=sign, pid's Kp=[300,200], tau_max=[50,30], on_bad_measurement=hold); "
           "repeatable")
    p.add_argument("--config", type=Path, metavar="RUN.toml",
                   help="take the controller of a run file or of a design file written by "
                        "'tdcontrol design' (its [controller] table, or the paper case's "
                        "gains); --set and --controller override it. Without a tau_max, the "
                        "limit of its plant's model is taken when it has one")
    p.add_argument("--unlimited", action="store_true",
                   help="export without a torque limit; by default one is required (--set "
                        "tau_max=..., the run or design file, or its plant's model)")
    p.add_argument("--max-held", type=positive_int, metavar="SAMPLES", default=None,
                   help="with on_bad_measurement=hold, consecutive samples the last torque "
                        "is repeated before step returns TDC_NAME_HOLD_EXPIRED (default: 10)")
    p.add_argument("--mujoco-plugin", action="store_true",
                   help="also write tdc_NAME_mujoco.c, a MuJoCo actuator plugin around the "
                        "controller (sampled every dt, the torque held across the model's "
                        "timesteps), and build_mujoco_plugin.sh, which builds it against the "
                        "installed mujoco package")
    p.add_argument("--plugin-name", metavar="NAME", default=None,
                   help="with --mujoco-plugin, the plugin's registered name (default: "
                        "tdcontrol.tdc_NAME); two plugins loaded into one process need two names")
    _options.add_out_option(
        p, "folder for tdc_NAME.h, tdc_NAME.c, replay.c and README.md (default: "
           "tdcontrol-export-c-<controller>)", type=Path)


def _from_config(args):
    doc = _options.load_run_file(args.config)
    if args.controller is not None:
        table = doc.setdefault("controller", {})
        if isinstance(table, dict):
            table["name"] = args.controller
    if args.dt is not None:
        doc.setdefault("run", {})["dt"] = args.dt
    _doc, cfg = _options.apply_sets(doc, args.sets, str(args.config))
    if args.joints is not None and args.joints != cfg.controller.n:
        raise UsageError(f"export-c: --joints {args.joints} does not match the run file's "
                         f"{cfg.controller.n} joints")
    ctrl = cfg.controller
    try:
        exportable(ctrl.name)  # a model-based controller of the file: said why, by name
    except argparse.ArgumentTypeError as exc:
        raise UsageError(f"export-c: {args.config}: the [controller] {exc}") from None
    limit = getattr(cfg.plant, "torque_limit", None)
    if ctrl.tau_max is None and limit is not None and not args.unlimited:
        # The model's actuator limit [N m], as the robot scenarios give their controllers.
        from ..controllers import registry

        params = {k: val for k, val in ctrl.params().items() if k != "n"}
        params["tau_max"] = [float(x) for x in limit]
        ctrl = registry.build(ctrl.name, ctrl.n, **params)
    return ctrl


def _robot_defaults(args, params: dict) -> int:
    """The joints of ``--robot`` (checked against ``--joints``) and, into ``params`` unless
    ``--set tau_max=...`` or ``--unlimited`` says otherwise, its model's torque limits [N m]."""
    joints = robot_joints(args.robot)
    if args.joints is not None and args.joints != joints:
        raise UsageError(f"export-c: --joints {args.joints} does not match --robot "
                         f"{args.robot}, which has {joints} joints (leave --joints out)")
    if "tau_max" not in params and not args.unlimited and args.robot != TWO_LINK:
        limit = getattr(robot_plant(args.robot), "torque_limit", None)
        if limit is not None:
            params["tau_max"] = [float(x) for x in limit]
    return joints


def _warn_robot_defaults(args, params: dict) -> None:
    """On a robot of the catalogue, say which defaults are the paper arm's: ``M_bar`` of a law
    with a TDE, or the torque gains of a law without one (``pid``: per unit inertia)."""
    from ..controllers import registry

    if registry.has_tde(args.controller):
        if "M_bar" not in params:
            say(args, f"{PROG}: warning: export-c --robot {args.robot}: M_bar is the "
                      "controller's default, made for the paper's small arm; choose one "
                      f"for the robot with 'tdcontrol design --robot {args.robot} --dt "
                      f"{args.dt or 0.001:g}' and export its design file (--config "
                      "DIR/design.toml), or give --set M_bar=[...]", file=sys.stderr)
        return
    torque = [g for g in registry.tunable_gains(args.controller) if g not in params]
    if torque:
        say(args, f"{PROG}: warning: export-c --robot {args.robot}: {', '.join(torque)} of "
                  f"{args.controller} are its defaults for a joint of unit inertia (1 kg m^2, "
                  "docs/baselines.md); multiply them by each joint's inertia (the robot "
                  f"scenarios do: 'tdcontrol tune --procedure optuna --robot {args.robot} "
                  f"--controller {args.controller}' reports the gains per joint), or give "
                  f"--set {torque[0]}=[...]", file=sys.stderr)


def _build_command(out) -> str:
    """The command that builds ``replay`` in the folder written, safe to paste into a POSIX
    shell: every path quoted, none read as an option."""
    def path(p) -> str:
        text = str(p)
        return shlex.quote(text if not text.startswith("-") else f"./{text}")

    return (f"cc -std=c99 -O2 -Wall -Wextra -Werror -ffp-contract=off {path(out.source)} "
            f"{path(out.replay)} -lm -o {path(out.replay.with_name('replay'))}")


def _run(args) -> int:
    from ..deploy import export_c, export_mujoco_plugin

    options = {"unlimited": args.unlimited}
    if args.max_held is not None:
        options["max_held"] = args.max_held
    if args.plugin_name is not None and not args.mujoco_plugin:
        raise UsageError("export-c: --plugin-name names the plugin of --mujoco-plugin: give "
                         "both, or neither")
    write = export_c
    if args.mujoco_plugin:
        options["plugin_name"] = args.plugin_name
        write = export_mujoco_plugin  # the same files, and the plugin beside them
    if args.config is not None:
        if args.robot is not None:
            raise UsageError("export-c: --robot and --config both choose the plant: give one "
                             "(the run file's [plant] table names its robot)")
        controller = _from_config(args)
        folder = args.out or default_out("export-c", controller.name)
        out = write(controller, folder, **options)
    else:
        if args.controller is None:
            raise UsageError("export-c: give --controller NAME or --config RUN.toml (see "
                             "'tdcontrol export-c --help')")
        params = _options.set_values(args.sets)
        n = args.joints
        if args.robot is not None:
            n = _robot_defaults(args, params)
            if args.robot != TWO_LINK:
                _warn_robot_defaults(args, params)
        folder = args.out or default_out("export-c", args.controller)
        out = write(args.controller, folder, n=n, dt=args.dt, params=params, **options)
    plugin = out if args.mujoco_plugin else None
    if plugin is not None:
        out = plugin.c
    build = _build_command(out)
    say(args, f"wrote {out.header}, {out.source}, {out.replay}, {out.readme}")
    say(args, f"{out.prefix}: {out.lines} lines, {out.bytes} bytes; a step: {out.flops} "
              f"floating-point operations and {out.pow_calls} calls of pow; state: "
              f"{out.state_doubles} doubles")
    say(args, f"build and check: {build}")
    doc = {"command": "export-c", "out": folder, "prefix": out.prefix,
           "files": {"header": out.header, "source": out.source, "replay": out.replay,
                     "readme": out.readme},
           "lines": out.lines, "bytes": out.bytes, "flops": out.flops,
           "pow_calls": out.pow_calls, "state_doubles": out.state_doubles,
           "build": build}
    if plugin is not None:
        doc["mujoco_plugin"] = _report_plugin(args, plugin)
    emit(args, doc)
    return EXIT_OK


def _report_plugin(args, plugin) -> dict:
    """Say how to build and load the MuJoCo plugin written; its entry of the JSON report."""
    build = plugin.build_command()
    joints = " ".join(f"j{i + 1}" for i in range(plugin.n))
    say(args, f"wrote {plugin.source}, {plugin.script}: the MuJoCo actuator plugin "
              f"{plugin.name!r}")
    say(args, f"build the plugin: {build}  (writes {plugin.library})")
    say(args, f"load it: mujoco.mj_loadPluginLibrary({str(plugin.library)!r}), then in the "
              f"MJCF <extension><plugin plugin=\"{plugin.name}\"><instance name=\"tdc\"><config "
              f"key=\"q_d\" value=\"...\"/></instance></plugin></extension> and one <actuator>"
              f"<plugin joint=\"...\" instance=\"tdc\"/> per joint ({joints}, in this order); "
              f"tdcontrol.deploy.attach_plugin writes both; the model's timestep must divide "
              f"dt = {plugin.dt:g} s (README.md)")
    return {"name": plugin.name, "source": plugin.source, "script": plugin.script,
            "library": plugin.library, "build": build}


COMMAND = Command(
    "export-c", "write portable C99 of a controller (state struct, init/reset/step, replay)",
    "Write DIR/tdc_NAME.h and DIR/tdc_NAME.c (C99, no allocation, no mutable global, only "
    "<math.h>) for a model-free controller (the TDC family, pid, tde-sta) with the given "
    "gains, DIR/replay.c (reads "
    "logged samples 't q dq q_d dq_d ddq_d' on standard input and prints the torques) and "
    "DIR/README.md (calling it from a 1 kHz loop and from ros2_control, memory, operation "
    "count). Built without contraction of multiply-adds (-ffp-contract=off, the default of "
    "-std=c99 with GCC), its torques are those of Controller.step bit for bit, on bad "
    "samples too. With --robot NAME, the robot's joints and its model's torque limits are the "
    "defaults of --joints and tau_max. With --mujoco-plugin, also DIR/tdc_NAME_mujoco.c, a "
    "MuJoCo actuator plugin that runs the controller inside mj_step, and "
    "DIR/build_mujoco_plugin.sh, which builds it against the installed mujoco package. A "
    "torque limit is required unless --unlimited; nothing is written unless everything is "
    "valid.",
    _configure, _run)
