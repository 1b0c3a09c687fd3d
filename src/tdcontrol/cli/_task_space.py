"""``tdcontrol run --robot panda --scenario circle``: one controller on a task-space scenario."""

from __future__ import annotations

from pathlib import Path

from ._common import (
    finish_run,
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
    say(args, f"{spec.name} ({spec.title}), {controller}, {float(result.t[-1]):g} s, "
              f"{result.status}")
    say(args, position_table(rec))
    say(args, f"wrote {paths['metrics']}, the end-effector figure and "
              f"results/{controller}.npz in {out}")
    return finish_run(args, result, out, rec, scenario=spec.name, controller=controller)


def position_table(rec: dict) -> str:
    """The table of a task-space run's Cartesian position RMSE [mm] per window and over the
    whole run, from its record (``position_rmse_mm``, ``position_rmse_mm_whole_run``; ``-``
    where a window holds no sample)."""
    rows = [[label, "-" if val is None else f"{val:.4f}"]
            for label, val in rec["position_rmse_mm"].items()]
    whole = rec["position_rmse_mm_whole_run"]
    rows.append(["whole run", "-" if whole is None else f"{whole:.4f}"])
    return text_table(rows, ["window", "position RMSE [mm]"])
