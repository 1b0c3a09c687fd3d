"""Compile the simulator's main kernels into numba's cache before the test workers start.

With ``pytest -n N`` (pytest-xdist) every worker would otherwise compile the same kernels at
the same time at the start of its first simulation, a minute or more each on a 2-core machine,
and write the same cache files. The test session's controller runs this script instead, in
``N`` processes that share the kernels by their compilation times (``python
tests/_warm_kernels.py PART PARTS``, :func:`deal`), and waits for them; the workers and every
process they start then load the kernels from the cache (``NUMBA_CACHE_DIR``, set by
``conftest.py``). Each job calls the public API as the tests do, so that it compiles the same
specialisations the tests use; a job whose extra is missing (MuJoCo) is skipped.
"""

from __future__ import annotations

import sys

import numpy as np


def fused_loop():
    """``simulate`` on the two-link arm (``_loop.run_loop``, which is ``simulate_run_fx``, its
    paper path without metric accumulators), then a batch run by run (``batch._batch_kernel``,
    which calls ``simulate_run_fx`` on the paper path with them)."""
    import tdcontrol as tc

    tc.paper.run(1, "antsm", duration=0.01)
    tc.simulate_batch(tc.paper.arm(), [tc.paper.controller("antsm")] * 2,
                      tc.paper.trajectory(1), duration=0.01, lanes=False)


def other_paths():
    """The fused loop's second specialisation (``_loop.plant_path``: every path but the
    paper's), through the runs that take its paths: the two-link arm under a disturbance other
    than the paper's, plant effects (also in a batch run by run), a NumbaPlant on arrays."""
    from numba import njit

    import tdcontrol as tc

    arm, ctrl, traj = tc.paper.arm(), tc.paper.controller("antsm"), tc.paper.trajectory(1)
    tc.simulate(arm, ctrl, traj, duration=0.01,
                disturbance=tc.SineDisturbance() + tc.StepDisturbance(0.1, 1.0))
    effects = tc.PlantEffects(encoder_counts=4096)
    tc.simulate(arm, ctrl, traj, duration=0.01, effects=effects)
    tc.simulate_batch(arm, [ctrl] * 2, traj, duration=0.01, lanes=False, effects=effects)

    @njit
    def mass_matrix(q, p):
        return np.array([[p[0]]])

    @njit
    def bias(q, dq, p):
        return np.array([p[0] * np.cos(q[0])])

    plant = tc.plants.NumbaPlant(1, mass_matrix, bias, p=[1.0])
    ref = tc.QuinticViaPoints([0.0, 1.0], [[0.0], [0.5]])
    tc.simulate(plant, tc.TDC(1, M_bar=0.5), ref, duration=0.01)


def paper_arm_general():
    """The paper's plant path with the general step (``general`` True: a law outside the
    paper's step, a delay), in ``simulate`` and in a batch run by run."""
    import tdcontrol as tc

    arm, traj = tc.paper.arm(), tc.paper.trajectory(1)
    pid = tc.controllers.build("pid", 2)
    tc.simulate(arm, pid, traj, duration=0.01, disturbance=tc.SineDisturbance())
    tc.simulate_batch(arm, [pid] * 2, traj, duration=0.01, disturbance=tc.SineDisturbance())


def lanes():
    """A batch of the two-link arm in SIMD lanes (``_lanes.lanes_kernel``)."""
    import tdcontrol as tc

    tc.simulate_batch(tc.paper.arm(), [tc.paper.controller("antsm")] * 2,
                      tc.paper.trajectory(1), duration=0.01, lanes="exact")


def controller_step():
    """``Controller.step`` (``kernels.step_packed``)."""
    import tdcontrol as tc

    ctrl = tc.ANTSM(2)
    ctrl.reset(np.zeros(2))
    ctrl.step(0.0, np.zeros(2), ref=np.zeros((3, 2)))


def task_step():
    """The compiled task-space sample (``_task_kernels.task_step``) and the two kinematics it
    calls: the two-link arm's closed form and, with MuJoCo, the Panda's flange."""
    from tdcontrol.controllers import TaskSpaceANTSM
    from tdcontrol.errors import MissingDependency
    from tdcontrol.kinematics import TwoLinkKinematics
    from tdcontrol.plants import robots

    arms = [(TwoLinkKinematics(), np.array([0.3, 1.2]))]
    try:
        plant = robots.load("panda")
        arms.append((plant.kinematics(), np.array(plant.home, dtype=float)))
    except MissingDependency:
        pass
    for kin, q0 in arms:
        ctrl = TaskSpaceANTSM(kin)
        ctrl.reset(q0)
        ref = np.zeros((3, 3))
        ref[0] = kin.position(q0)
        ctrl.step(0.0, q0, None, ref)


def mujoco_loop():
    """A robot scenario on MuJoCo (``mujoco_loop.run_engine_loop``)."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return
    import tdcontrol as tc

    tc.robots.run("panda-payload", "antsm", duration=0.01)


#: The jobs with their compilation times with an empty cache [s], measured one at a time on the
#: 2-core machine (AMD EPYC): the fused loop's paths (the paper's with the batch that links
#: it), the lanes, the rest.
JOBS = ((fused_loop, 29), (other_paths, 43), (paper_arm_general, 40), (lanes, 26),
        (task_step, 23), (mujoco_loop, 25), (controller_step, 8))


def deal(parts: int) -> list[list]:
    """The jobs dealt to ``parts`` processes longest first, each to the least loaded one, so
    that the processes finish together."""
    shares = [[] for _ in range(parts)]
    loads = [0.0] * parts
    for job, seconds in sorted(JOBS, key=lambda js: -js[1]):
        k = loads.index(min(loads))
        shares[k].append(job)
        loads[k] += seconds
    return shares


def main(part: int, parts: int) -> None:
    for job in deal(parts)[part]:
        job()


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]))
