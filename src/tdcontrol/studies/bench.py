"""Benchmarks of tdcontrol's speed, measured side by side in one run: ``python -m tdcontrol.bench``.

Every figure is a ratio of two things timed in the same process, alternately, on the same
machine, so the load of the machine cancels out as far as it can:

* ``single``: the paper's case-1 run (15 s, 1 kHz, RK4 at 10 substeps, ANTSM, every signal
  logged) through ``paper.run(1, "antsm")`` against a plain C implementation of the same
  algorithm (``benchmarks/c_reference/tdc_case1.c``, built with ``gcc -O2`` into a temporary
  directory), whose numbers are checked to agree with the library's;
* ``uncompiled``: the same kernels with ``NUMBA_DISABLE_JIT=1`` (in a subprocess, on a
  shortened run) against the compiled ones;
* ``step``: ``Controller.step`` of a 7-joint ANTSM from Python against a plain numpy
  implementation of the same law, and the memory a step allocates; ``TaskSpaceANTSM.step``
  compiled against its Python path on the two-link arm and the Panda's flange (MuJoCo)
  (:func:`~tdcontrol.studies.bench_task.bench_task_step`);
* ``batch``: ``paper.monte_carlo`` by default (in SIMD lanes) and run by run, on one thread and
  on all, each timed right after a C single run (the ratio to that many C runs spread over the
  cores), the two modes' numbers compared (bit for bit), and the peak memory for few and many
  runs;
* ``reproduce``: the whole ``tdcontrol reproduce`` (20 runs, 8 figures, the files and the
  report), warm, in a fresh process as a user runs it, with the sets written by forked worker
  processes against written serially (``workers=1``), alternately; each with its split into
  simulation, figures, files and report (:attr:`tdcontrol.studies.reproduce.Study.timings`),
  its CPU time and the load average of the machine;
* ``compile``: the first call in a fresh process with an empty numba cache against one with a
  warm cache; without ``--quick``, also a whole ``reproduce`` cold against warm (the seconds a
  newcomer's first ``tdcontrol reproduce`` spends compiling).

``--quick`` shortens everything (fewer repetitions and runs); ``--json`` prints one JSON
document instead of the report. :func:`main` is the command line of
``python -m tdcontrol.studies.bench`` (and of ``python -m tdcontrol.bench``), without the rest
of the CLI. No test asserts on these timings; ``benchmarks/RESULTS.md`` records them.
"""

from __future__ import annotations

import ctypes
import datetime
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from . import bench_task

__all__ = ["run_benchmarks", "NumpyANTSM", "machine_info", "SECTIONS", "add_arguments",
           "main"]

_C_SOURCE = Path("benchmarks") / "c_reference" / "tdc_case1.c"
#: The same program with the paper's constants compiled in, next to it.
_C_CONST_SOURCE = _C_SOURCE.with_name("tdc_case1_const.c")
#: The sections of the suite, in the order they run.
SECTIONS = ("single", "uncompiled", "step", "batch", "mujoco", "reproduce", "compile")


def machine_info() -> dict:
    """Cores, CPU model, versions and date (nothing that identifies this machine's files)."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import numba

    return {"nproc": os.cpu_count(), "cpu": model, "python": platform.python_version(),
            "numpy": np.__version__, "numba": numba.__version__,
            "numba_threads": numba.config.NUMBA_NUM_THREADS,
            "date": datetime.date.today().isoformat()}


def _timeit(fn, repeat: int) -> np.ndarray:
    out = np.empty(repeat)
    for i in range(repeat):
        start = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - start
    return out


def _stats(seconds: np.ndarray, scale: float = 1e3) -> dict:
    return {"min": float(seconds.min() * scale), "median": float(np.median(seconds) * scale)}


# -- the C reference ----------------------------------------------------------------------------

class _CParams(ctypes.Structure):
    """``struct params`` of the C reference (same field order)."""

    _fields_ = ([(name, ctypes.c_double) for name in ("l1", "l2", "m1", "m2", "g")]
                + [("fv", ctypes.c_double * 2), ("fc", ctypes.c_double * 2),
                   ("payload", ctypes.c_double), ("payload_time", ctypes.c_double)]
                + [(name, ctypes.c_double) for name in ("k", "a", "rho1", "rho2", "beta", "eta",
                                                        "delta", "kmin", "kmax", "phi")]
                + [("m_bar", (ctypes.c_double * 2) * 2), ("d_amp", ctypes.c_double * 2),
                   ("d_omega", ctypes.c_double * 2), ("d_phase", ctypes.c_double * 2)])


def _c_params():
    from ..cases import paper

    a, g = paper.ARM_PARAMS, paper.PAPER_GAINS
    d2 = ctypes.c_double * 2
    omega = 2.0 * math.pi * 0.5
    return _CParams(
        l1=a["l1"], l2=a["l2"], m1=a["m1"], m2=a["m2"], g=a["g"], fv=d2(a["Fv"], a["Fv"]),
        fc=d2(a["Fc"], a["Fc"]), payload=0.0, payload_time=0.0, k=g["k"], a=g["a"],
        rho1=g["rho1"], rho2=g["rho2"], beta=g["beta"], eta=g["eta"], delta=g["Delta"],
        kmin=g["K_min"], kmax=g["K_max"], phi=g["phi"],
        m_bar=(d2 * 2)(d2(g["M_bar"], 0.0), d2(0.0, g["M_bar"])), d_amp=d2(1.0, 1.0),
        d_omega=d2(omega, omega), d_phase=d2(0.0, 0.0))


def _find_c_source(given: str | None) -> Path | None:
    if given:
        return Path(given)
    here = Path(__file__).resolve()
    for root in (Path.cwd(), *here.parents):
        if (root / _C_SOURCE).is_file():
            return root / _C_SOURCE
    return None


def _build_c(source: Path, workdir: str):
    """Compile a C program of ``benchmarks/c_reference`` with ``gcc -O2`` into ``workdir``;
    (library, None) or (None, reason). The library's entry points get their argument types."""
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        return None, "no C compiler (gcc) found"
    lib = os.path.join(workdir, f"lib{source.stem}.so")
    cmd = [cc, "-O2", "-shared", "-fPIC", str(source), "-o", lib, "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        return None, f"gcc failed: {proc.stderr.strip()[:200]}"
    handle = ctypes.CDLL(lib)
    if hasattr(handle, "tdc_case1_const_run"):  # the constants compiled in
        handle.tdc_case1_const_run.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p]
        handle.tdc_case1_const_run.restype = ctypes.c_int
    else:
        handle.tdc_case1_run.argtypes = [ctypes.POINTER(_CParams), ctypes.c_int, ctypes.c_int,
                                         ctypes.c_void_p, ctypes.c_void_p]
        handle.tdc_case1_run.restype = ctypes.c_int
    return handle, None


def bench_single(repeat: int, c_source: str | None, log) -> dict:
    """paper.run(1, "antsm") against the two C programs, alternately: the C reference with its
    parameters read at run time (``c``) and the same program with the paper's constants
    compiled in (``c_const``, the yardstick)."""
    from ..cases import paper

    paper.run(1, "antsm")  # compile or load from the cache
    out = {"repeat": repeat}
    source = _find_c_source(c_source)
    with tempfile.TemporaryDirectory(prefix="tdc-bench-") as tmp:
        lib, why = (None, "C reference source not found (run from a source checkout or pass "
                    "--c-source)") if source is None else _build_c(source, tmp)
        const_source = None if source is None else source.with_name(_C_CONST_SOURCE.name)
        lib_const = None
        if lib is not None and const_source.is_file():
            lib_const, _ = _build_c(const_source, tmp)
        params = _c_params()
        n_samples = 15001

        def run_c():
            lib.tdc_case1_run(ctypes.byref(params), n_samples, 10, None, None)

        def run_c_const():
            lib_const.tdc_case1_const_run(n_samples, None, None)

        py, loop_only, c_times, c_const_times = [], [], [], []
        for _ in range(repeat):  # alternate, so the machine's load hits all three alike
            if lib is not None:
                c_times.append(_timeit(run_c, 1)[0])
            if lib_const is not None:
                c_const_times.append(_timeit(run_c_const, 1)[0])
            start = time.perf_counter()
            result = paper.run(1, "antsm")
            py.append(time.perf_counter() - start)
            loop_only.append(result.wall_time)
        py, loop_only = np.array(py), np.array(loop_only)
        out["paper_run_ms"] = _stats(py)
        out["loop_ms"] = _stats(loop_only)
        out["python_overhead_ms"] = float(np.median(py - loop_only) * 1e3)
        if lib is None:
            out["c"] = None
            out["c_skipped"] = why
            log(f"single run: paper.run {out['paper_run_ms']['min']:.1f} ms (C skipped: {why})")
            return out
        c_times = np.array(c_times)
        out["c_ms"] = _stats(c_times)
        out["ratio_min"] = float(py.min() / c_times.min())
        out["ratio_median"] = float(np.median(py / c_times))
        out["c_us_per_step"] = float(c_times.min() / (n_samples - 1) * 1e6)
        out["us_per_step"] = float(py.min() / (n_samples - 1) * 1e6)
        out["c_identical"] = _c_log_is_identical(
            result, lambda ref, buf: lib.tdc_case1_run(ctypes.byref(params), n_samples, 10,
                                                       ref, buf))
        if lib_const is not None:
            c_const_times = np.array(c_const_times)
            out["c_const_ms"] = _stats(c_const_times)
            out["ratio_const_min"] = float(py.min() / c_const_times.min())
            out["ratio_const_median"] = float(np.median(py / c_const_times))
            out["loop_ratio_const_median"] = float(np.median(loop_only / c_const_times))
            out["c_const_identical"] = _c_log_is_identical(
                result, lambda ref, buf: lib_const.tdc_case1_const_run(n_samples, ref, buf))
    text = (f"single run (case 1, ANTSM, 15 s): paper.run {out['paper_run_ms']['min']:.1f} ms "
            f"(loop {out['loop_ms']['min']:.1f} ms), C {out['c_ms']['min']:.1f} ms -> "
            f"ratio {out['ratio_min']:.2f} (min/min), {out['ratio_median']:.2f} (median of "
            f"pairs); {out['us_per_step']:.2f} vs {out['c_us_per_step']:.2f} us per step; "
            f"Python around the loop {out['python_overhead_ms']:.1f} ms (median); "
            f"C numbers {'identical' if out['c_identical'] else 'differ'}")
    if "c_const_ms" in out:
        text += (f"\nsingle run vs C with the constants compiled in: C "
                 f"{out['c_const_ms']['min']:.1f} ms -> ratio {out['ratio_const_min']:.2f} "
                 f"(min/min), "
                 f"{out['ratio_const_median']:.2f} (median of pairs), loop only "
                 f"{out['loop_ratio_const_median']:.2f}; C numbers "
                 f"{'identical' if out['c_const_identical'] else 'differ'}")
    log(text)
    return out


def _c_log_is_identical(result, run) -> bool:
    """Whether a C program, given the library's reference samples, logs ``result``'s numbers
    bit for bit. ``run(ref_pointer, log_pointer)`` runs the program."""
    from ..cases import paper
    from ..simulation import sampled as SP

    n_samples = result.t.shape[0]
    t = np.arange(n_samples) * 1e-3
    ref = np.ascontiguousarray(np.stack(paper.trajectory(1).sample(t), axis=1))
    buf = np.empty((SP.N_LOG + 1) * n_samples * 2)
    run(ref.ctypes.data, buf.ctypes.data)
    log_c = buf[:SP.N_LOG * n_samples * 2].reshape(SP.N_LOG, n_samples, 2)
    rows = {"q": SP.LOG_Q, "dq": SP.LOG_DQ, "tau": SP.LOG_TAU, "h": SP.LOG_H,
            "h_hat": SP.LOG_H_HAT, "K_hat": SP.LOG_K_HAT, "s": SP.LOG_S}
    return all(np.array_equal(log_c[row], getattr(result, name), equal_nan=True)
               for name, row in rows.items())


_UNCOMPILED_SCRIPT = """
import json, sys, time
import numpy as np
from tdcontrol import paper
d = float(sys.argv[1])
paper.run(1, "antsm", duration=0.01)
start = time.perf_counter()
r = paper.run(1, "antsm", duration=d)
wall = time.perf_counter() - start
np.save(sys.argv[2], np.stack([r.q, r.tau, r.s, r.h_hat]))
print(json.dumps({"seconds": wall, "loop_seconds": r.wall_time}))
"""


def _python(script: str, args: list, env: dict) -> dict:
    proc = subprocess.run([sys.executable, "-c", script, *map(str, args)], capture_output=True,
                          text=True, env={**os.environ, **env})
    if proc.returncode != 0:
        raise RuntimeError(f"benchmark subprocess failed: {proc.stderr.strip()[-500:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def bench_uncompiled(duration: float, log) -> dict:
    """The uncompiled (NUMBA_DISABLE_JIT=1) kernels against the compiled ones, on a short run."""
    with tempfile.TemporaryDirectory(prefix="tdc-bench-") as tmp:
        slow = _python(_UNCOMPILED_SCRIPT, [duration, os.path.join(tmp, "py.npy")],
                       {"NUMBA_DISABLE_JIT": "1"})
        fast = _python(_UNCOMPILED_SCRIPT, [duration, os.path.join(tmp, "jit.npy")], {})
        a = np.load(os.path.join(tmp, "py.npy"))
        b = np.load(os.path.join(tmp, "jit.npy"))
    diff = float(np.nanmax(np.abs(a - b)))
    out = {"duration_s": duration, "uncompiled_s": slow["seconds"],
           "compiled_s": fast["seconds"], "ratio": slow["seconds"] / fast["seconds"],
           "uncompiled_loop_s": slow["loop_seconds"], "compiled_loop_s": fast["loop_seconds"],
           "ratio_loop": slow["loop_seconds"] / fast["loop_seconds"], "max_abs_diff": diff}
    log(f"uncompiled vs compiled ({duration:g} s run): loop {slow['loop_seconds']:.2f} s vs "
        f"{fast['loop_seconds'] * 1e3:.2f} ms -> compiled is {out['ratio_loop']:.0f}x faster "
        f"({out['ratio']:.0f}x through paper.run, whose fixed cost weighs on a short run); "
        f"max |difference| {diff:.1e}")
    return out


class NumpyANTSM:
    """A straightforward numpy implementation of the ANTSM law (eqs. (4), (7), (10), (39)),
    ``L = 1`` sample, no filter: the baseline of the step benchmark.

    Args:
        n: joints. dt: sample period [s]. M_bar: scalar. Gains: the paper's defaults.
    """

    def __init__(self, n, dt=1e-3, M_bar=0.05, k=1.0, a=1.2, rho1=2.0, rho2=2.0, beta=0.5,
                 eta=20.0, Delta=0.002, K_min=2.0, K_max=10.0, phi=0.05):
        self.n, self.dt = n, dt
        self.M_bar = M_bar * np.eye(n)
        self.k, self.a, self.rho1, self.rho2, self.beta = k, a, rho1, rho2, beta
        self.eta, self.Delta, self.K_min, self.K_max, self.phi = eta, Delta, K_min, K_max, phi

    def reset(self, q0):
        self.q_prev = np.array(q0, dtype=float)
        self.dq_prev = None
        self.ddq = np.zeros(self.n)
        self.tau_prev = np.zeros(self.n)
        self.K_hat = np.full(self.n, self.K_min)

    @staticmethod
    def _sig(x, p):
        return np.abs(x) ** p * np.sign(x)

    def step(self, t, q, dq, ref):
        dq_est = (q - self.q_prev) / self.dt
        dq_prev = dq_est if self.dq_prev is None else self.dq_prev
        self.ddq = self.ddq + 1.0 * ((dq_est - dq_prev) / self.dt - self.ddq)
        h_hat = self.tau_prev - self.M_bar @ self.ddq
        e = ref[0] - q
        de = ref[1] - dq_est
        s = e + self.k * self._sig(de, self.a)
        N = self._sig(de, 2.0 - self.a) / (self.a * self.k)
        v = (ref[2] + N + self.rho1 * s
             + self.rho2 * np.clip(self._sig(s, self.beta) / self.phi ** self.beta, -1, 1)
             + self.K_hat * np.clip(s / self.phi, -1.0, 1.0))
        self.K_hat = np.clip(self.K_hat + self.dt * self.eta * np.sign(np.abs(s) - self.Delta),
                             self.K_min, self.K_max)
        tau = self.M_bar @ v + h_hat
        self.tau_prev, self.q_prev, self.dq_prev = tau, q, dq_est
        return tau


def bench_step(calls: int, log) -> dict:
    """Controller.step of a 7-joint ANTSM against the numpy law; allocation per call."""
    from ..controllers import ANTSM

    n = 7
    rng = np.random.default_rng(0)
    qs = rng.normal(scale=1e-3, size=(calls, n)).cumsum(axis=0)
    refs = np.ascontiguousarray(rng.normal(scale=1e-2, size=(calls, 3, n)))
    ctrl, ref_np = ANTSM(n), NumpyANTSM(n)
    ctrl.reset(qs[0])
    ref_np.reset(qs[0])
    taus = np.empty((2, calls, n))
    for k in range(calls):  # agreement, and warm-up
        taus[0, k] = ctrl.step(k * 1e-3, qs[k], None, refs[k])
        taus[1, k] = ref_np.step(k * 1e-3, qs[k], None, refs[k])
    rel = float(np.max(np.abs(taus[0] - taus[1]) / np.maximum(1.0, np.abs(taus[1]))))

    def per_call(obj):
        times = np.empty(calls)
        step = obj.step
        for k in range(calls):
            q, r = qs[k], refs[k]
            start = time.perf_counter()
            step(0.0, q, None, r)
            times[k] = time.perf_counter() - start
        return times

    ctrl.reset(qs[0])
    ref_np.reset(qs[0])
    ours, theirs = [], []
    for _ in range(3):  # alternate, so the machine's load hits both alike
        ours.append(per_call(ctrl))
        theirs.append(per_call(ref_np))
    ours, theirs = np.concatenate(ours), np.concatenate(theirs)
    # Memory: what stays allocated and the peak over many calls (the torque is a view).
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    q, r = qs[1], refs[1]
    for _ in range(calls):
        ctrl.step(0.0, q, None, r)
    current, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    out = {"n": n, "calls": calls,
           "step_us": {"median": float(np.median(ours) * 1e6), "p99": float(
               np.percentile(ours, 99) * 1e6)},
           "numpy_us": {"median": float(np.median(theirs) * 1e6), "p99": float(
               np.percentile(theirs, 99) * 1e6)},
           "ratio_numpy_over_step": float(np.median(theirs) / np.median(ours)),
           "max_rel_diff_vs_numpy": rel,
           "retained_bytes": int(current - before), "peak_bytes": int(peak - before)}
    log(f"controller step (7 joints): {out['step_us']['median']:.2f} us median "
        f"(p99 {out['step_us']['p99']:.1f}), numpy law {out['numpy_us']['median']:.1f} us -> "
        f"{out['ratio_numpy_over_step']:.1f}x faster; agree to {rel:.1e}; "
        f"{out['retained_bytes']} B retained, {out['peak_bytes']} B peak over {calls} calls")
    return out


#: The batch modes the bench times, as ``paper.monte_carlo(lanes=...)``: the default (SIMD
#: lanes for a batch of sixteen or more runs that qualifies, bit for bit the serial runs) and run
#: by run through the serial loop.
_BATCH_MODES = (("lanes (default)", None), ("run by run", False))


def _metric_difference(a, b) -> float:
    """Largest relative difference of two batches over every metric, run and joint (0.0 when
    they agree bit for bit; NaN where both are NaN counts as agreement)."""
    from ..simulation.batch import METRICS

    worst = 0.0
    for name in METRICS:
        x, y = getattr(a, name), getattr(b, name)
        both_nan = np.isnan(x) & np.isnan(y)
        diff = np.where(both_nan, 0.0, np.abs(x - y) / np.maximum(np.abs(y), 1e-300))
        worst = max(worst, float(np.max(diff)))
    return worst


def bench_batch(n_runs: int, duration: float, c_source: str | None, log,
                rounds: int = 1) -> dict:
    """``paper.monte_carlo`` of case 1 by default (in SIMD lanes) and run by run, on 1 thread
    and on all, each timed right after the C reference's single run (the pair gives the ratio
    to ``n_runs`` C runs spread over the threads); the numbers of the two modes compared;
    memory for few and many runs."""
    import numba

    from ..cases import paper

    for _, mode in _BATCH_MODES:  # compile or load from the cache
        paper.monte_carlo(1, "antsm", 8, duration=0.01, lanes=mode)
    all_threads = numba.config.NUMBA_NUM_THREADS
    counts = sorted({1, all_threads})
    out = {"n_runs": n_runs, "duration_s": duration, "rounds": rounds, "modes": {}}
    source = _find_c_source(c_source)
    scale = duration / 15.0  # the C program runs the paper's 15 s
    with tempfile.TemporaryDirectory(prefix="tdc-bench-") as tmp:
        lib, why = (None, "C reference source not found") if source is None else _build_c(
            source, tmp)
        params = _c_params()

        def run_c():
            lib.tdc_case1_run(ctypes.byref(params), 15001, 10, None, None)

        pairs = {(mode, threads): [] for _, mode in _BATCH_MODES for threads in counts}
        last = {}
        for _ in range(rounds):  # interleaved: C, batch, C, batch, ...
            for threads in counts:
                for _, mode in _BATCH_MODES:
                    cpu = time.process_time()
                    c_s = float(_timeit(run_c, 2).min()) if lib is not None else math.nan
                    c_cpu = (time.process_time() - cpu) / 2
                    cpu = time.process_time()
                    start = time.perf_counter()
                    last[mode] = paper.monte_carlo(1, "antsm", n_runs, seed=0,
                                                   duration=duration, threads=threads,
                                                   lanes=mode)
                    pairs[(mode, threads)].append((time.perf_counter() - start, c_s,
                                                   time.process_time() - cpu, c_cpu))
    if lib is None:
        out["c_skipped"] = why
    lines = []
    for label, mode in _BATCH_MODES:
        rows = {}
        for threads in counts:
            walls, c_s, cpus, c_cpus = np.array(pairs[(mode, threads)]).T
            # n_runs C runs on ``threads`` cores, perfectly parallel.
            ideal = n_runs * c_s * scale / threads
            row = {"seconds_min": float(walls.min()), "seconds_median": float(np.median(walls)),
                   "runs_per_s": float(n_runs / walls.min()),
                   "c_single_ms_min": float(c_s.min() * 1e3),
                   "ratio_median_of_pairs": float(np.median(walls / ideal)),
                   "ratio_min_min": float(walls.min() / ideal.min()),
                   # Processor time, all threads' together, over that of n_runs C runs: what
                   # the runs cost whatever else the machine runs.
                   "cpu_ratio_median_of_pairs": float(np.median(cpus / (n_runs * c_cpus
                                                                        * scale))),
                   "all_rounds_s": walls.tolist()}
            rows[threads] = row
            lines.append(f"  {label:12s} {threads} thr: {row['seconds_min']:.2f} s min "
                         f"({row['runs_per_s']:.1f} runs/s); vs {n_runs} x C "
                         f"({row['c_single_ms_min']:.1f} ms) / {threads} cores: ratio "
                         f"{row['ratio_median_of_pairs']:.2f} median of pairs, "
                         f"{row['ratio_min_min']:.2f} min/min; processor time "
                         f"{row['cpu_ratio_median_of_pairs']:.2f}x C's")
        out["modes"][label] = rows
    base = last[False]
    out["lanes_identical"] = _metric_difference(last[None], base) == 0.0
    out["thread_speedup"] = {label: rows[1]["seconds_min"] / rows[all_threads]["seconds_min"]
                             for label, rows in out["modes"].items()}
    per_run = out["modes"]["run by run"][all_threads]["seconds_min"]
    gains = ", ".join(f"{label} x{per_run / rows[all_threads]['seconds_min']:.2f}"
                      for label, rows in out["modes"].items() if label != "run by run")
    # Memory flat in the number of runs: peak traced allocation for few and many runs.
    peaks = {}
    for runs in (max(8, n_runs // 10), n_runs):
        tracemalloc.start()
        paper.monte_carlo(1, "antsm", runs, seed=0, duration=duration)
        peaks[runs] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    out["peak_traced_bytes"] = peaks
    few, many = sorted(peaks)
    log(f"batch ({n_runs} runs of case 1, {duration:g} s, {all_threads} threads max, best of "
        f"{rounds} rounds, each after a C single run):\n" + "\n".join(lines)
        + f"\n  over run by run on {all_threads} threads: {gains}; the lanes "
        f"{'identical to' if out['lanes_identical'] else 'DIFFER from'} run by run (every "
        f"metric, bit for bit); peak traced memory "
        f"{peaks[few] / 2**20:.1f} MiB for {few} runs, {peaks[many] / 2**20:.1f} MiB for {many}")
    return out


def bench_mujoco(duration: float, repeat: int, log) -> dict:
    """tdcontrol's MuJoCo closed loop against bare engine stepping, alternately.

    For Panda and UR5 (the robots of the scenarios) with the Euler and RK4 integrators at 10
    substeps of 0.1 ms: ``simulate`` of the scenario's ANTSM with its sinusoidal disturbance
    (every signal logged, ``h`` from the engine's acceleration; the compiled engine loop)
    against ``mujoco.mj_step(m, d, nstep=10)`` once per sample on the same model, from the
    state the closed loop logged at the sample, with the torque it applied minus the
    disturbance at the sample (the same path, no controller). Two more sides in the same
    rotation: the same engine calls from compiled code (no Python at all: the engine's own
    time) and the stepping loop in Python (the plant's engine handles withheld; what ran before
    the compiled loop).

    Reports each one's real-time factor (simulated over wall time, loop only) and the overheads
    ``tdcontrol / bare - 1`` and ``tdcontrol / engine - 1`` (median of pairs, and min/min).
    """
    from ..plants.mujoco import import_mujoco

    try:
        mujoco = import_mujoco()
    except Exception as exc:  # MissingDependency: the robots extra is not installed
        log(f"mujoco: skipped ({exc})")
        return {"skipped": str(exc)}
    out = {"duration_s": duration, "repeat": repeat, "substeps": 10, "cases": {}}
    lines = []
    for name in ("panda-payload", "ur5-tracking"):
        for integrator in ("Euler", "RK4"):
            row = _mujoco_pair(mujoco, name, integrator, duration, repeat)
            out["cases"][f"{row['robot']}-{integrator}"] = row
            lines.append(
                f"{row['robot']} {integrator}: {row['rtf']:.1f}x real time ({row['loop']} loop)"
                f" vs bare {row['bare_rtf']:.1f}x -> overhead "
                f"{100 * row['overhead_median']:.0f} % (median of pairs; "
                f"{100 * row['overhead_min']:.0f} % min/min); vs the engine alone "
                f"{row['engine_rtf']:.1f}x: {100 * row['engine_overhead_median']:.0f} %; "
                f"Python stepping loop {row['python_rtf']:.1f}x")
    log(f"mujoco closed loop ({duration:g} s, 10 substeps of 0.1 ms, ANTSM, disturbance, all "
        f"signals logged) vs bare mj_step(nstep=10): " + "; ".join(lines))
    return out


def _mujoco_pair(mujoco, name: str, integrator: str, duration: float, repeat: int) -> dict:
    """One row of :func:`bench_mujoco`: scenario ``name``'s robot with ``integrator``."""
    from ..cases import scenarios
    from ..controllers import registry
    from ..plants import robots
    from ..plants.mujoco_engine import engine_library
    from ..signals import SineDisturbance
    from ..simulation import mujoco_loop, simulate

    dt, substeps = 1e-3, 10
    n_samples = int(round(duration / dt)) + 1
    spec = scenarios.info(name)
    st = scenarios.scenario_settings(name)
    gains = scenarios.scenario_gains(name, "antsm")
    M_bar = np.asarray(scenarios.scenario_M_bar(name)["M_bar"])
    traj = scenarios.trajectory(name)
    dist = SineDisturbance(st["disturbance_amplitude"], st["disturbance_frequency"],
                           st["disturbance_phase"])
    plant = robots.load(spec.robot, integrator=integrator, damping=st["Fv"],
                        frictionloss=st["Fc"])
    # The same plant stepped by the Python loop: its engine handles withheld.
    stepping = plant.copy()
    stepping.engine_handles = lambda dt, substeps: None
    m = plant.model
    bare = mujoco.MjData(m)
    applied = np.zeros((n_samples - 1, plant.n))
    path = np.zeros((2, n_samples - 1, plant.n))
    lib = engine_library(mujoco)

    def run_bare():
        # The engine alone on the closed loop's path: each sample starts from the state the
        # loop logged there and holds the torque it applied minus the disturbance at the
        # sample, nstep engine steps. (Replaying the torques open loop drifts to another path,
        # whose friction constraint costs the solver a different number of iterations.)
        m.opt.timestep = dt / substeps
        mujoco.mj_resetData(m, bare)
        start = time.perf_counter()
        for k in range(n_samples - 1):
            bare.qpos[:] = path[0, k]
            bare.qvel[:] = path[1, k]
            bare.qfrc_applied[:] = applied[k]
            mujoco.mj_step(m, bare, nstep=substeps)
        return time.perf_counter() - start

    def run_engine():
        # The same engine calls as run_bare, from compiled code.
        m.opt.timestep = dt / substeps
        mujoco.mj_resetData(m, bare)
        start = time.perf_counter()
        mujoco_loop.replay_engine(lib.step, m._address, bare._address, bare.qpos, bare.qvel,
                                   bare.qfrc_applied, path, applied, substeps)
        return time.perf_counter() - start

    def run_ours(on=plant, record=True):
        ctrl = registry.build("antsm", on.n, dt=dt, L=dt, M_bar=M_bar,
                              tau_max=on.torque_limit, **gains)
        res = simulate(on, ctrl, traj, duration=duration, dt=dt, substeps=substeps,
                       disturbance=dist)
        if res.status != "ok":
            raise RuntimeError(f"bench run {name} ({integrator}) diverged: {res.message}")
        if record:
            applied[:] = res.tau[:-1] - np.array([dist.evaluate(t, on.n) for t in res.t[:-1]])
            path[0], path[1] = res.q[:-1], res.dq[:-1]
        return res.wall_time, res.settings["loop"]

    # Warm up (kernels, engine caches) and record the applied torques.
    _, loop = run_ours()
    run_ours(stepping, record=False)
    if lib is not None:
        run_engine()
    ours, theirs, engine, python = [], [], [], []
    for _ in range(repeat):  # rotate, so the machine's load hits all alike
        theirs.append(run_bare())
        ours.append(run_ours()[0])
        engine.append(run_engine() if lib is not None else np.nan)
        python.append(run_ours(stepping, record=False)[0])
    ours, theirs = np.array(ours), np.array(theirs)
    engine, python = np.array(engine), np.array(python)
    return {"robot": spec.robot, "integrator": integrator, "n": plant.n, "loop": loop,
            "tdcontrol_s": _stats(ours, 1.0), "bare_s": _stats(theirs, 1.0),
            "engine_s": _stats(engine, 1.0), "python_loop_s": _stats(python, 1.0),
            "overhead_median": float(np.median(ours / theirs) - 1.0),
            "overhead_min": float(ours.min() / theirs.min() - 1.0),
            "engine_overhead_median": float(np.median(ours / engine) - 1.0),
            "engine_overhead_min": float(ours.min() / engine.min() - 1.0),
            "rtf": duration / float(ours.min()), "bare_rtf": duration / float(theirs.min()),
            "engine_rtf": duration / float(engine.min()),
            "python_rtf": duration / float(python.min())}


_REPRODUCE_SCRIPT = """
import json, resource, sys, time
start = time.perf_counter()
from tdcontrol.studies import reproduce as study
workers = None if sys.argv[2] == "auto" else int(sys.argv[2])
st = study.reproduce(sys.argv[1], workers=workers)
usage = [resource.getrusage(who) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
print(json.dumps({"wall_s": time.perf_counter() - start, "timings": st.timings,
                  "cpu_s": sum(u.ru_utime + u.ru_stime for u in usage)}))
"""


def bench_reproduce(rounds: int, log) -> dict:
    """``study.reproduce`` warm in a fresh process (import included), parallel and serial
    writing alternately, ``rounds`` times each; the best round of each with its split."""
    with tempfile.TemporaryDirectory(prefix="tdc-bench-reproduce-") as tmp:
        _python(_REPRODUCE_SCRIPT, [Path(tmp) / "warm", "1"], {})  # numba cache, fonts
        runs = {"parallel": [], "serial": []}
        loads = []
        for k in range(rounds):
            for mode, workers in (("parallel", "auto"), ("serial", "1")):
                loads.append(os.getloadavg()[0])
                runs[mode].append(_python(_REPRODUCE_SCRIPT, [Path(tmp) / f"{mode}{k}",
                                                              workers], {}))
    out = {"load_average": [min(loads), max(loads)]}
    for mode, results in runs.items():
        best = min(results, key=lambda r: r["wall_s"])
        out[mode] = {"wall_s": best["wall_s"], "cpu_s": best["cpu_s"],
                     "timings": best["timings"],
                     "wall_s_all": [r["wall_s"] for r in results]}
    out["speedup"] = out["serial"]["wall_s"] / out["parallel"]["wall_s"]
    for mode in ("parallel", "serial"):
        r = out[mode]
        t = r["timings"]
        log(f"reproduce warm, {mode} ({t['processes']} process(es)): {r['wall_s']:.1f} s wall "
            f"(best of {rounds}), {r['cpu_s']:.1f} s CPU; simulation {t['simulate']:.1f} s, "
            f"sets written in {t['sets']:.1f} s (figures {t['figures']:.1f} s, files "
            f"{t['files']:.1f} s, summed), report {t['report']:.2f} s, the rest "
            f"{r['wall_s'] - t['total']:.1f} s (start-up, imports)")
    log(f"reproduce: parallel writing {out['speedup']:.2f}x faster than serial; load average "
        f"{out['load_average'][0]:.1f}-{out['load_average'][1]:.1f}")
    return out


_COMPILE_SCRIPT = """
import json, time
start = time.perf_counter()
import tdcontrol
from tdcontrol import paper
imported = time.perf_counter()
paper.run(1, "antsm", duration=0.01)
first = time.perf_counter()
out = {"import_s": imported - start, "first_run_s": first - imported}
if __import__("sys").argv[1] == "1":
    paper.monte_carlo(1, "antsm", 2, duration=0.01)
    out["first_batch_s"] = time.perf_counter() - first
print(json.dumps(out))
"""


def bench_compile(with_batch: bool, log) -> dict:
    """First call with an empty numba cache (a temporary NUMBA_CACHE_DIR) against a warm one;
    with ``with_batch``, also a whole ``tdcontrol reproduce`` (``study.reproduce``, its sets
    written in parallel) in a fresh process with an empty cache against one with a warm cache:
    the difference is what a newcomer's first ``reproduce`` spends compiling."""
    with tempfile.TemporaryDirectory(prefix="tdc-bench-cache-") as cache:
        env = {"NUMBA_CACHE_DIR": cache}
        flag = "1" if with_batch else "0"
        cold = _python(_COMPILE_SCRIPT, [flag], env)
        warm = _python(_COMPILE_SCRIPT, [flag], env)
    out = {"cold": cold, "warm": warm,
           "ratio_first_run": cold["first_run_s"] / warm["first_run_s"]}
    text = (f"compilation: first paper.run {cold['first_run_s']:.1f} s with an empty cache, "
            f"{warm['first_run_s']:.2f} s with a warm one (x{out['ratio_first_run']:.0f})")
    if with_batch:
        out["ratio_first_batch"] = cold["first_batch_s"] / warm["first_batch_s"]
        text += (f"; first batch {cold['first_batch_s']:.1f} s vs {warm['first_batch_s']:.2f} s"
                 f" (x{out['ratio_first_batch']:.0f})")
    log(text + f"; import {warm['import_s']:.2f} s")
    if with_batch:
        out["reproduce"] = _cold_reproduce()
        r = out["reproduce"]
        log(f"compilation: tdcontrol reproduce {r['cold_s']:.1f} s with an empty cache, "
            f"{r['warm_s']:.1f} s with a warm one: {r['compile_s']:.1f} s compiling")
    return out


def _cold_reproduce() -> dict:
    """``study.reproduce`` with an empty numba cache, then again with the cache it filled."""
    with tempfile.TemporaryDirectory(prefix="tdc-bench-cold-") as tmp:
        env = {"NUMBA_CACHE_DIR": os.path.join(tmp, "numba")}
        cold = _python(_REPRODUCE_SCRIPT, [Path(tmp) / "cold", "auto"], env)
        warm = _python(_REPRODUCE_SCRIPT, [Path(tmp) / "warm", "auto"], env)
    return {"cold_s": cold["wall_s"], "warm_s": warm["wall_s"],
            "compile_s": cold["wall_s"] - warm["wall_s"]}


def run_benchmarks(*, quick: bool = False, sections=SECTIONS, c_source: str | None = None,
                   log=print, progress=None) -> dict:
    """Run the benchmark sections side by side in this process; return the report.

    Args:
        quick: fewer repetitions, fewer and shorter batch runs.
        sections: any of :data:`SECTIONS`.
        c_source: path of ``benchmarks/c_reference/tdc_case1.c`` (default: looked up).
        log: called with each line of text as the sections finish.
        progress: ``progress("bench", done, total, section)`` before and after each section
            (the CLI's progress display), or None.
    """
    report = {"machine": machine_info(), "quick": quick,
              "command": "tdcontrol bench" + (" --quick" if quick else "")}
    m = report["machine"]
    log(f"tdcontrol benchmarks ({m['date']}; {m['nproc']} cores, {m['cpu']}; numba "
        f"{m['numba']}, numpy {m['numpy']}, Python {m['python']})")
    chosen = [name for name in SECTIONS if name in sections]
    for i, name in enumerate(chosen):
        if progress is not None:
            progress("bench", i, len(chosen), name)
        if name == "single":
            report["single"] = bench_single(4 if quick else 12, c_source, log)
        elif name == "uncompiled":
            report["uncompiled"] = bench_uncompiled(0.1 if quick else 0.5, log)
        elif name == "step":
            report["step"] = bench_step(5000 if quick else 20000, log)
            # The task-space sample (compiled against its Python path), the Panda with MuJoCo.
            report["step"]["task_space"] = bench_task.bench_task_step(
                1000 if quick else 3000, log)
        elif name == "batch":
            report["batch"] = bench_batch(24 if quick else 200, 15.0, c_source, log,
                                          rounds=2 if quick else 3)
        elif name == "mujoco":
            report["mujoco"] = bench_mujoco(1.0 if quick else 3.0, 2 if quick else 9, log)
        elif name == "reproduce":
            report["reproduce"] = bench_reproduce(1 if quick else 3, log)
        elif name == "compile":
            report["compile"] = bench_compile(not quick, log)
        if progress is not None:
            progress("bench", i + 1, len(chosen), name)
    return report


# -- the command line -----------------------------------------------------------------------------

def add_arguments(parser) -> None:
    """The options of the suite (``--quick``, ``--only``, ``--c-source``) on an
    :class:`argparse.ArgumentParser`."""
    parser.add_argument("--quick", action="store_true",
                        help="fewer repetitions, fewer and shorter batch runs")
    parser.add_argument("--only", nargs="+", choices=SECTIONS, metavar="SECTION",
                        help=f"run only these sections ({', '.join(SECTIONS)})")
    parser.add_argument("--c-source", metavar="FILE.c",
                        help="path of benchmarks/c_reference/tdc_case1.c (default: looked up)")


def _strict(value):
    """``value`` as strict JSON takes it: NaN and infinities as null, numpy values and paths
    as plain Python ones."""
    if isinstance(value, dict):
        return {str(k): _strict(x) for k, x in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [_strict(x) for x in value]
    value = value.item() if isinstance(value, np.generic) else value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    return str(value) if isinstance(value, Path) else value


def main(argv=None) -> int:
    """``python -m tdcontrol.studies.bench [--quick] [--only SECTION ...] [--c-source FILE.c]
    [--json] [--quiet]``: run the suite; the lines of the report as the sections finish, or
    with ``--json`` one JSON document (the same as ``tdcontrol bench --json``). Returns the
    exit status."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m tdcontrol.bench",
        description="tdcontrol bench: measure tdcontrol's speed in one run, side by side: a "
                    "single simulation against the C reference, the uncompiled kernels, "
                    "Controller.step, batches and compilation.")
    add_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON document")
    parser.add_argument("--quiet", "-q", action="store_true", help="no report lines")
    args = parser.parse_args(argv)
    quiet = args.quiet or args.json  # standard output holds only the JSON document
    report = run_benchmarks(quick=args.quick, sections=args.only or SECTIONS,
                            c_source=args.c_source,
                            log=(lambda text: None) if quiet else print)
    if args.json:
        print(json.dumps(_strict(report), indent=2, allow_nan=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
