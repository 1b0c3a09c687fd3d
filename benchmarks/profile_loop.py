"""Where the time of one simulation goes: the pieces of the fused loop timed one by one.

    python benchmarks/profile_loop.py

Prints the cost of each piece per call and per run of the paper's case 1 (15 000 samples,
10 RK4 substeps: 40 plant evaluations, 31 disturbance stages and one controller step per
sample), so that the profile in RESULTS.md can be reproduced. The "array API" rows are the
kernels as the original loop called them (arrays in, arrays out, not inlined); the "scalar"
rows are the forms the loop uses now.
"""

from __future__ import annotations

import cProfile
import io
import math
import pstats
import time

import numpy as np
from numba import njit

from tdcontrol.cases import paper
from tdcontrol.controllers import kernels as CK
from tdcontrol.plants import kernels as PK
from tdcontrol.simulation import _loop

SAMPLES = 15000
PER_SAMPLE = {"plant": 40, "disturbance": 31, "controller": 1}
REPS = 300_000


@njit(cache=True)
def _plant_array_api(p, reps):
    q = np.array([0.1, 0.2])
    dq = np.array([0.3, -0.1])
    tau = np.array([1.0, 2.0])
    td = np.array([0.1, 0.1])
    M, b, out = np.empty((2, 2)), np.empty(2), np.empty(2)
    acc = 0.0
    for r in range(reps):
        q[0] = r * 1e-6
        PK.plant_accel(0, p, 0.0, q, dq, tau, td, M, b, out)
        acc += out[0]
    return acc


@njit(cache=True)
def _plant_scalar(p, reps):
    acc = 0.0
    for r in range(reps):
        ok, a1, a2 = PK.two_link_accel(p, 0.0, r * 1e-6, 0.2, 0.3, -0.1, 1.0, 2.0, 0.1, 0.1)
        acc += a1
    return acc


@njit(cache=True)
def _disturbance_array_api(amp, omega, phase, st, sv, table, reps):
    out = np.empty(2)
    acc = 0.0
    for r in range(reps):
        _loop.disturbance_at(r * 1e-4, 0, amp, omega, phase, st, sv, table, out)
        acc += out[0]
    return acc


@njit(cache=True)
def _disturbance_scalar(amp, omega, phase, st, sv, table, reps):
    acc = 0.0
    for r in range(reps):
        d1, d2 = _loop.disturbance2(r * 1e-4, 0, amp, omega, phase, st, sv, table)
        acc += d1
    return acc


@njit(cache=True)
def _controller(icfg, fcfg, gains, M_bar, state, reps):
    q = np.zeros(2)
    dq = np.zeros(2)
    ref = np.full((3, 2), 0.01)
    M_model, b_model = np.zeros((2, 2)), np.zeros(2)
    out, work = np.empty((4, 2)), np.empty((4, 2))
    acc = 0.0
    for r in range(reps):
        q[0] = r * 1e-7
        CK.controller_step(icfg, fcfg, gains, M_bar, state, q, dq, False, ref, M_model, b_model,
                           out, work, True)
        acc += out[0, 0]
    return acc


@njit(cache=True)
def _sin(reps):
    acc = 0.0
    for r in range(reps):
        acc += math.sin(math.pi * (r * 1e-4))
    return acc


@njit(cache=True)
def _pow(reps):
    acc = 0.0
    for r in range(reps):
        acc += abs(r * 1e-6 - 0.3) ** 1.2
    return acc


def _per_call_ns(fn, *args):
    fn(*args[:-1], 10)
    best = math.inf
    for _ in range(3):
        start = time.perf_counter()
        fn(*args)
        best = min(best, time.perf_counter() - start)
    return best / args[-1] * 1e9


def main():
    p = paper.arm().kernel()[1]
    ctrl = paper.controller("antsm")
    zeros = np.zeros((0, 2))
    amp, omega, phase = np.ones((1, 2)), np.full((1, 2), math.pi), np.zeros((1, 2))
    dist = (amp, omega, phase, np.zeros(0), zeros, zeros)
    rows = [
        ("plant, array API (plant_accel)", "plant", _per_call_ns(_plant_array_api, p, REPS)),
        ("plant, scalar (two_link_accel)", "plant", _per_call_ns(_plant_scalar, p, REPS)),
        ("disturbance, array API", "disturbance", _per_call_ns(_disturbance_array_api, *dist,
                                                                REPS)),
        ("disturbance, scalar (shared sine)", "disturbance",
         _per_call_ns(_disturbance_scalar, *dist, REPS)),
        ("controller_step (2 joints)", "controller",
         _per_call_ns(_controller, ctrl.icfg, ctrl.fcfg, ctrl.gains, ctrl.M_bar,
                      np.zeros_like(ctrl.state), REPS)),
        ("math.sin", None, _per_call_ns(_sin, REPS)),
        ("x ** 1.2 (libm pow)", None, _per_call_ns(_pow, REPS)),
    ]
    print(f"{'piece':38s} {'ns/call':>8s} {'ms per case-1 run':>18s}")
    for name, kind, ns in rows:
        per_run = "" if kind is None else f"{ns * PER_SAMPLE[kind] * SAMPLES / 1e6:18.1f}"
        print(f"{name:38s} {ns:8.1f} {per_run}")

    paper.run(1, "antsm")
    walls, loops = [], []
    for _ in range(5):
        start = time.perf_counter()
        result = paper.run(1, "antsm")
        walls.append(time.perf_counter() - start)
        loops.append(result.wall_time)
    print(f"\npaper.run(1, 'antsm'): {min(walls) * 1e3:.1f} ms, of which the compiled loop "
          f"{min(loops) * 1e3:.1f} ms and Python {np.median(np.subtract(walls, loops)) * 1e3:.1f}"
          " ms")
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(5):
        paper.run(1, "antsm")
    prof.disable()
    text = io.StringIO()
    pstats.Stats(prof, stream=text).sort_stats("tottime").print_stats(12)
    print("Python side, 5 runs (tottime):")
    print("\n".join(text.getvalue().splitlines()[6:22]))


if __name__ == "__main__":
    main()
