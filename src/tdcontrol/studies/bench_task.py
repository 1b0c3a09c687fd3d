"""Benchmarks of the task-space controllers' sample: ``python -m tdcontrol.studies.bench_task``.

:func:`bench_task_step` times ``TaskSpaceANTSM.step`` from Python on the two-link arm
(:class:`~tdcontrol.kinematics.TwoLinkKinematics`) and on the Panda's flange (MuJoCo
kinematics, 7 joints), the Python path (``_prefer_python``, the task-space part in numpy around
the compiled joint kernel) against the compiled sample (``controllers/_task_kernels.py``),
side by side in one process: blocks of calls of the two alternate, so the load of the machine
hits both alike. Each row gives the median and the 99th percentile [us]
per call, their ratio, and how far the torques of the two paths are apart on the same samples
(relative to the largest torque of the sample).

:func:`bench_task_simulate` times whole ``simulate`` runs of the same controllers (the
stepping loop calls ``controller.step``), Python path against compiled, alternately.

No test asserts on these timings. :func:`main` is the command line.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

__all__ = ["bench_task_step", "bench_task_simulate", "main"]


def _robots(panda: bool):
    """``(name, kinematics, q0)`` of the arms to time: the two-link arm, and the Panda's
    flange at its home pose when MuJoCo and its description are installed."""
    from ..errors import MissingDependency
    from ..kinematics import TwoLinkKinematics

    rows = [("two-link", TwoLinkKinematics(), np.array([0.3, 1.2]))]
    if panda:
        try:
            from ..plants import robots

            plant = robots.load("panda")
        except MissingDependency:
            return rows
        rows.append(("panda", plant.kinematics(), np.array(plant.home, dtype=float)))
    return rows


def _pair(kin, q0):
    """The compiled and the Python-path ``TaskSpaceANTSM`` on ``kin``, reset at ``q0``."""
    from ..controllers.task_space import TaskSpaceANTSM

    fast, slow = TaskSpaceANTSM(kin), TaskSpaceANTSM(kin)
    slow._prefer_python = True
    fast.reset(q0)
    slow.reset(q0)
    return fast, slow


def _per_call(ctrl, qs, refs) -> np.ndarray:
    """Seconds of each ``ctrl.step`` along the samples ``qs``, ``refs``."""
    times = np.empty(len(qs))
    step = ctrl.step
    for k in range(len(qs)):
        q, r = qs[k], refs[k]
        start = time.perf_counter()
        step(0.0, q, None, r)
        times[k] = time.perf_counter() - start
    return times


def bench_task_step(calls: int = 2000, log=print, panda: bool = True, blocks: int = 3) -> dict:
    """Median time per ``TaskSpaceANTSM.step`` [us], Python path against compiled.

    Args:
        calls: calls per block (each path runs ``blocks`` blocks, alternately).
        log: where the one-line summary of each arm goes (None: nowhere).
        panda: also the Panda (skipped without MuJoCo or example-robot-data).

    Returns:
        ``{arm: {"n", "compiled", "python_us", "compiled_us" ({"median", "p99"}),
        "speedup", "max_rel_diff"}}``; ``compiled`` says whether the compiled sample ran.
    """
    out = {}
    rng = np.random.default_rng(0)
    for name, kin, q0 in _robots(panda):
        n = q0.shape[0]
        qs = q0 + rng.normal(scale=1e-3, size=(calls, n)).cumsum(axis=0)
        x0 = kin.position(q0)
        refs = np.zeros((calls, 3, 3))
        refs[:, 0] = x0 + rng.normal(scale=1e-3, size=(calls, 3)).cumsum(axis=0)
        fast, slow = _pair(kin, q0)
        worst = 0.0
        for k in range(calls):  # agreement on the same samples, and warm-up
            a = fast.step(k * 1e-3, qs[k], None, refs[k])
            b = slow.step(k * 1e-3, qs[k], None, refs[k])
            worst = max(worst, float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)))

        fast.reset(q0)
        slow.reset(q0)
        t_fast, t_slow = [], []
        for _ in range(blocks):
            t_slow.append(_per_call(slow, qs, refs))
            t_fast.append(_per_call(fast, qs, refs))
        t_fast, t_slow = np.concatenate(t_fast) * 1e6, np.concatenate(t_slow) * 1e6
        row = {"n": n, "compiled": fast.compiled_step,
               "python_us": {"median": float(np.median(t_slow)),
                             "p99": float(np.percentile(t_slow, 99))},
               "compiled_us": {"median": float(np.median(t_fast)),
                               "p99": float(np.percentile(t_fast, 99))},
               "speedup": float(np.median(t_slow) / np.median(t_fast)),
               "max_rel_diff": worst}
        out[name] = row
        if log is not None:
            log(f"TaskSpaceANTSM.step, {name} ({n} joints): Python path "
                f"{row['python_us']['median']:.1f} us, compiled "
                f"{row['compiled_us']['median']:.2f} us median (p99 "
                f"{row['compiled_us']['p99']:.1f}) -> {row['speedup']:.0f}x; torques agree to "
                f"{worst:.1e}")
    return out


def bench_task_simulate(duration: float = 1.0, repeat: int = 3, log=print,
                        panda: bool = True) -> dict:
    """Wall time of ``simulate`` with ``TaskSpaceANTSM`` [s], Python path against compiled
    (the minimum over ``repeat`` alternate runs of each), on the two-link arm's Cartesian case
    1 and the Panda's circle of ``panda-circle`` (no payload), ``duration`` seconds each.

    Returns:
        ``{arm: {"python_s", "compiled_s", "speedup", "max_rel_diff"}}``; ``max_rel_diff``
        compares the torques of the two closed-loop runs (relative to the largest torque).
    """
    from ..cartesian import JointImage
    from ..cases import paper
    from ..controllers.task_space import TaskSpaceANTSM
    from ..simulation import simulate

    runs = [("two-link", paper.arm, lambda arm: (arm.kinematics(),
                                                  JointImage(paper.trajectory(1),
                                                             arm.kinematics()),
                                                  np.zeros(2), {}))]
    if panda and len(_robots(True)) > 1:
        from ..cases import scenarios, task_space
        from ..plants import robots

        def panda_setup(plant):
            kin = plant.kinematics()
            home = np.array(scenarios.info("panda-payload").points[0])
            gains = {"M_bar": scenarios.scenario_M_bar("panda-payload")["M_bar"], "k": 0.435,
                     "rho1": 8.0, "rho2": 8.0, "K_min": 8.0, "K_max": 40.0, "eta": 160.0,
                     "tau_max": plant.torque_limit}
            return kin, task_space.panda_circle_trajectory(kin, duration=duration), home, gains

        runs.append(("panda", lambda: robots.load("panda"), panda_setup))
    out = {}
    for name, make_plant, setup in runs:
        plant = make_plant()
        kin, traj, q0, gains = setup(plant)
        walls = {True: [], False: []}
        taus = {}
        for _ in range(repeat):
            for python in (True, False):
                ctrl = TaskSpaceANTSM(kin, **gains)
                ctrl._prefer_python = python
                start = time.perf_counter()
                res = simulate(plant, ctrl, traj, duration=duration, q0=q0)
                walls[python].append(time.perf_counter() - start)
                taus[python] = res.tau
        diff = float(np.abs(taus[True] - taus[False]).max() / np.abs(taus[True]).max())
        row = {"python_s": min(walls[True]), "compiled_s": min(walls[False]),
               "speedup": min(walls[True]) / min(walls[False]), "max_rel_diff": diff}
        out[name] = row
        if log is not None:
            log(f"simulate {duration:g} s, {name}, TaskSpaceANTSM: Python path "
                f"{row['python_s']:.3f} s, compiled {row['compiled_s']:.3f} s -> "
                f"{row['speedup']:.1f}x; closed-loop torques agree to {diff:.1e}")
    return out


def main(argv=None) -> int:
    """``python -m tdcontrol.studies.bench_task [--calls N] [--simulate S] [--no-panda]
    [--json]``."""
    parser = argparse.ArgumentParser(prog="python -m tdcontrol.studies.bench_task",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=2000, help="calls per block (2000)")
    parser.add_argument("--simulate", type=float, default=0.0, metavar="S",
                        help="also time simulate runs of S seconds (default: not)")
    parser.add_argument("--no-panda", action="store_true", help="the two-link arm only")
    parser.add_argument("--json", action="store_true", help="print one JSON document")
    args = parser.parse_args(argv)
    log = None if args.json else print
    doc = {"step": bench_task_step(args.calls, log, panda=not args.no_panda)}
    if args.simulate > 0:
        doc["simulate"] = bench_task_simulate(args.simulate, log=log, panda=not args.no_panda)
    if args.json:
        print(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
