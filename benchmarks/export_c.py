"""The C99 export against ``Controller.step``: agreement, code size and step time, side by side.

    python benchmarks/export_c.py            # n = 2 and 7, every controller
    python benchmarks/export_c.py --json     # the same as one JSON document

For each controller of the TDC family it

1. simulates a closed-loop log (the two-link arm for n = 2, the Panda for n = 7, with
   position noise) and replays it through the generated ``replay`` program: the largest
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

#: (label, class, keyword arguments) of the controllers measured.
CONTROLLERS = [
    ("tdc", tc.TDC, {}),
    ("ntsm", tc.NTSM, {}),
    ("cntsm", tc.CNTSM, {}),
    ("antsm (sat)", tc.ANTSM, {}),
    ("antsm (sign)", tc.ANTSM, {"switching": "sign"}),
    ("antsm (fixed gain)", tc.ANTSM, {"adaptive": False, "K0": 5.0}),
]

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


def problem(n):
    """The plant, its reference and the M_bar to use: the two-link arm (n = 2) or the Panda
    (n = 7, M_bar suggested near its home pose)."""
    if n == 2:
        return tc.TwoLinkArm(), tc.Sinusoid(0.4, 0.5, offset=0.2, n=2), 0.05
    from tdcontrol import analysis, robots

    panda = robots.load("panda")
    home = np.asarray(panda.home)
    m_bar = analysis.suggest_M_bar(panda, n_samples=100,
                                   bounds=np.stack([home - 0.3, home + 0.3], axis=1)).M_bar
    return panda, tc.Sinusoid(0.2, 0.5, offset=home), m_bar


def log_of(make, n):
    """A closed-loop log of ``make(M_bar)`` with 1e-4 rad of position noise added."""
    plant, traj, m_bar = problem(n)
    ctrl = make(m_bar)
    res = tc.simulate(plant, ctrl, traj, duration=(SAMPLES - 1) * ctrl.dt, substeps=2)
    q = res.q + 1e-4 * np.random.default_rng(0).standard_normal(res.q.shape)
    q_d, dq_d, ddq_d = traj.sample(res.t)
    return res.t, q, np.stack([q_d, dq_d, ddq_d], axis=1), m_bar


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


def one(label, cls, kwargs, n, cc, work):
    def make(m_bar):
        return cls(n, M_bar=m_bar, **kwargs)

    t, q, ref, m_bar = log_of(make, n)
    folder = work / f"{label.replace(' ', '_').replace('(', '').replace(')', '')}_{n}"
    ex = export_c(make(m_bar), folder, unlimited=True)  # the torques as simulated
    text = replay_input(t, q, None, ref[:, 0], ref[:, 1], ref[:, 2])
    replay = folder / "replay"
    subprocess.run([cc, *FLAGS, str(ex.source), str(ex.replay), "-lm", "-o", str(replay)],
                   check=True)
    done = subprocess.run([str(replay)], input=text, capture_output=True, text=True, check=True)
    c_tau = np.array([[float(x) for x in line.split()] for line in done.stdout.splitlines()])
    py_tau, py_ns = python_step(lambda: make(m_bar), t, q, ref)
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
            for label, cls, kwargs in CONTROLLERS:
                rows.append(one(label, cls, kwargs, n, cc, Path(tmp)))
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
