"""``tdcontrol run --robot panda --scenario circle``: one controller on a task-space scenario."""

from __future__ import annotations

import sys
from pathlib import Path

from ._common import (
    EXIT_DIVERGED,
    EXIT_OK,
    PROG,
    emit,
    progress,
    robot_run_command,
    say,
    text_table,
)


def run_task_robot(args, spec, controller: str, overrides: dict) -> int:
    """Run ``controller`` on the task-space scenario ``spec`` and write its set into
    ``args.out`` (:func:`tdcontrol.studies.task_space.write_task_scenario_set`)."""
    from ..studies.task_space import TaskScenarioSet, write_task_scenario_set

    bar = progress(args, unit="samples")
    try:
        result = spec.run(controller, progress=lambda done, total: bar(
            "simulate", done, total, f"{spec.name} {controller}"), **overrides)
    finally:
        bar.close()
    task_set = TaskScenarioSet(spec.name, {controller: result}, result.wall_time)
    command = robot_run_command(args, spec.robot, spec.kind, controller)
    out = Path(args.out)
    paths = write_task_scenario_set(task_set, out, formats=args.formats,
                                    key=f"{spec.name}-{controller}",
                                    settings={"overrides": overrides, "command": command})
    rec = paths["document"]["controllers"][controller]
    rows = [[label, f"{val:.4f}"] for label, val in rec["position_rmse_mm"].items()]
    rows.append(["whole run", f"{rec['position_rmse_mm_whole_run']:.4f}"])
    say(args, f"{spec.name} ({spec.title}), {controller}, {float(result.t[-1]):g} s, "
              f"{result.status}")
    say(args, text_table(rows, ["window", "position RMSE [mm]"]))
    say(args, f"wrote {paths['metrics']}, the end-effector figure and "
              f"results/{controller}.npz in {out}")
    emit(args, {"command": "run", "out": out, "scenario": spec.name, "controller": controller,
                "status": result.status, "message": result.message, "metrics": rec})
    if not result.ok:
        print(f"{PROG}: warning: diverged: {result.message}", file=sys.stderr)
        return EXIT_DIVERGED
    return EXIT_OK
