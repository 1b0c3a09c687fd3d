"""The C99 export against ``Controller.step``: agreement, code size and step time, side by side.

    python benchmarks/export_c.py            # n = 2 and 7, every controller
    python benchmarks/export_c.py --json     # the same as one JSON document

For each controller of the TDC family it

1. simulates a closed-loop log (two-link arm for n = 2, a seven-link MuJoCo chain for n = 7,
   with position noise) and replays it through the generated ``replay`` program: the largest
   difference to ``Controller.step`` fed the same inputs (0 means bit-identical);
2. reports the generated code's size (lines and bytes of ``.h`` plus ``.c``) and its cost
   (floating-point operations and ``pow`` calls per step, as counted by the generator);
3. times one step in C (the generated ``step`` over the same samples, repeated, from a small
   timing program compiled with ``-O2 -ffp-contract=off``) and ``Controller.step`` from
   Python over the same samples, one after the other in the same run: the median of
   ``ROUNDS`` rounds each.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import tdcontrol as tc
from tdcontrol.deploy import export_c
from tdcontrol.deploy.export_c import replay_input

ROUNDS = 7
SAMPLES = 1000
C_REPEAT = 50
FLAGS = ["-std=c99", "-O2", "-ffp-contract=off"]

CONTROLLERS = {
    "tdc": lambda n: tc.TDC(n),
    "ntsm": lambda n: tc.NTSM(n),
    "cntsm": lambda n: tc.CNTSM(n),
    "antsm (sat)": lambda n: tc.ANTSM(n),
    "antsm (sign)": lambda n: tc.ANTSM(n, switching="sign"),
    "antsm (fixed gain)": lambda n: tc.ANTSM(n, adaptive=False, K0=5.0),
}

TIMER = r"""
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "PREFIX.h"
#define N PUPPER_N
#define MAXS 4000
static double in[MAXS][1 + 5 * N];

int main(int argc, char **argv)
{
    PREFIX_state st;
    double tau[N], sink = 0.0;
    long k, m = 0, rep, reps = argc > 1 ? atol(argv[1]) : 10;
    int i, round;
    struct timespec a, b;
    while (m < MAXS) {
        for (i = 0; i < 1 + 5 * N; ++i)
            if (scanf("%lf", &in[m][i]) != 1) goto done;
        ++m;
    }
done:
    for (round = 0; round < ROUNDS; ++round) {
        clock_gettime(CLOCK_MONOTONIC, &a);
        for (rep = 0; rep < reps; ++rep) {
            PREFIX_init(&st);
            for (k = 0; k < m; ++k) {
                PREFIX_step(&st, &in[k][1], 0, &in[k][1 + 2 * N], &in[k][1 + 3 * N],
                            &in[k][1 + 4 * N], tau);
                sink += tau[0];
            }
        }
        clock_gettime(CLOCK_MONOTONIC, &b);
        {
            double ns = ((b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec)) / (reps * m);
            printf("%.3f\n", ns);
        }
    }
    fprintf(stderr, "%g\n", sink); /* keeps the torques live */
    return 0;
}
"""


def chain_mjcf(n):
    body = ""
    for i in reversed(range(n)):
        body = (f'<body name="l{i}" pos="{0 if i == 0 else 0.3} 0 0">'
                f'<joint name="j{i}" type="hinge" axis="0 1 0" damping="0.1"/>'
                f'<inertial pos="0.15 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>{body}</body>')
    return f"<mujoco><worldbody>{body}</worldbody></mujoco>"


def log_of(ctrl, n):
    traj = tc.Sinusoid(0.4, 0.5, offset=0.2, n=n)
    if n == 2:
        plant = tc.TwoLinkArm()
    else:
        from tdcontrol.plants.mujoco import MujocoPlant

        plant = MujocoPlant(chain_mjcf(n), torque_limit=None)
    res = tc.simulate(plant, ctrl, traj, duration=(SAMPLES - 1) * ctrl.dt, substeps=2)
    q = res.q + 1e-4 * np.random.default_rng(0).standard_normal(res.q.shape)
    q_d, dq_d, ddq_d = traj.sample(res.t)
    return res.t, q, np.stack([q_d, dq_d, ddq_d], axis=1)


def python_step(make, t, q, ref):
    ctrl = make()
    ctrl.reset(q[0])
    out = np.empty_like(q)
    times = []
    for _ in range(ROUNDS):
        ctrl.reset(q[0])
        start = time.perf_counter_ns()
        for k in range(len(t)):
            ctrl.step(t[k], q[k], None, ref[k])
        times.append((time.perf_counter_ns() - start) / len(t))
    ctrl.reset(q[0])
    for k in range(len(t)):
        out[k] = ctrl.step(t[k], q[k], None, ref[k])
    return out, float(np.median(times))


def one(label, make, n, cc, work):
    ctrl = make(n)
    t, q, ref = log_of(ctrl, n)
    folder = work / f"{label.replace(' ', '_').replace('(', '').replace(')', '')}_{n}"
    ex = export_c(make(n), folder)
    text = replay_input(t, q, None, ref[:, 0], ref[:, 1], ref[:, 2])
    replay = folder / "replay"
    subprocess.run([cc, *FLAGS, str(ex.source), str(ex.replay), "-lm", "-o", str(replay)],
                   check=True)
    done = subprocess.run([str(replay)], input=text, capture_output=True, text=True, check=True)
    c_tau = np.array([[float(x) for x in line.split()] for line in done.stdout.splitlines()])
    py_tau, py_ns = python_step(lambda: make(n), t, q, ref)
    diff = float(np.max(np.abs(c_tau - py_tau)))
    timer = folder / "timer.c"
    timer.write_text(TIMER.replace("PREFIX", ex.prefix).replace("PUPPER", ex.prefix.upper())
                     .replace("ROUNDS", str(ROUNDS)))
    exe = folder / "timer"
    subprocess.run([cc, *FLAGS, f"-I{folder}", str(timer), str(ex.source), "-lm", "-o",
                    str(exe)], check=True)
    timed = subprocess.run([str(exe), str(C_REPEAT)], input=text, capture_output=True,
                           text=True, check=True)
    c_ns = float(np.median([float(x) for x in timed.stdout.split()]))
    return {"controller": label, "n": n, "max_abs_diff": diff,
            "bit_identical": bool(np.array_equal(c_tau, py_tau)), "lines": ex.lines,
            "bytes": ex.bytes, "flops": ex.flops, "pow_calls": ex.pow_calls,
            "c_ns_per_step": c_ns, "python_ns_per_step": py_ns, "ratio": py_ns / c_ns}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--joints", type=int, nargs="+", default=[2, 7])
    args = parser.parse_args(argv)
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        sys.exit("export_c benchmark: no C compiler")
    version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.joints:
            for label, make in CONTROLLERS.items():
                rows.append(one(label, make, n, cc, Path(tmp)))
    doc = {"machine": {"cpu": platform.processor() or platform.machine(),
                       "cores": os.cpu_count(), "load": os.getloadavg(),
                       "compiler": version.splitlines()[0], "flags": FLAGS},
           "samples": SAMPLES, "rounds": ROUNDS, "rows": rows}
    if args.json:
        print(json.dumps(doc, indent=2))
        return
    print(f"{doc['machine']['compiler']}, {' '.join(FLAGS)}; load {doc['machine']['load']}")
    print(f"{'controller':20} {'n':>2} {'max|diff|':>10} {'lines':>6} {'bytes':>6} "
          f"{'flops':>6} {'pow':>4} {'C ns':>8} {'Python ns':>10} {'ratio':>6}")
    for r in rows:
        print(f"{r['controller']:20} {r['n']:>2} {r['max_abs_diff']:>10.3g} {r['lines']:>6} "
              f"{r['bytes']:>6} {r['flops']:>6} {r['pow_calls']:>4} {r['c_ns_per_step']:>8.1f} "
              f"{r['python_ns_per_step']:>10.1f} {r['ratio']:>6.1f}")


if __name__ == "__main__":
    main()
