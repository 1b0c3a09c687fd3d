"""The fast paths give the numbers of the plain ones: compiled vs uncompiled, the scalar
two-link integrator vs the generic array one, the real-time step vs the kernel it wraps."""

import ast
import copy
import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol import cli
from tdcontrol.cases import paper
from tdcontrol.controllers import kernels as CK
from tdcontrol.controllers import registry
from tdcontrol.plants import kernels as PK
from tdcontrol.simulation import _loop
from tdcontrol.simulation import effects as FX
from tdcontrol.simulation.batch import simulate_batch

SERIES = ("q", "dq", "tau", "h", "h_hat", "K_hat", "s")

_UNCOMPILED = """
import json, sys
import numpy as np
import tdcontrol as tc
from tdcontrol import paper
from tdcontrol.simulation import simulate_batch
out = {}
for key, case, name, kw in json.loads(sys.argv[1]):
    r = paper.run(case, name, **kw)
    for s in sys.argv[3].split(","):
        out[key + "_" + s] = getattr(r, s)
b = simulate_batch([paper.arm(m2=0.9), paper.arm(m2=1.2)], paper.controller("antsm"),
                      paper.trajectory(1), duration=0.03, noise=tc.MeasurementNoise(3e-3, "B"),
                      seed=[4, 5], disturbance=tc.SineDisturbance(1.0, 0.5), series="all")
out["batch_rmse"] = b.rmse
out["batch_tau"] = b.series["tau"]
np.savez(sys.argv[2], **out)
print(__import__("numba").config.DISABLE_JIT)
"""

_RUNS = [["c1", 1, "antsm", {"duration": 0.04}],
         ["c2b", 2, "cntsm", {"duration": 0.04, "noise_variant": "B", "seed": 3}],
         ["c3", 3, "ntsm", {"duration": 0.04, "velocity": "measured"}],
         ["tdc", 1, "tdc", {"duration": 0.04, "payload": 0.3, "payload_time": 0.02}],
         ["ct", 1, "computed-torque", {"duration": 0.04}]]


@pytest.mark.slow
def test_compiled_equals_uncompiled(tmp_path):
    """The same kernels run as plain Python (NUMBA_DISABLE_JIT=1, in a subprocess) agree with
    the compiled ones, for every law, both noise variants, the batch kernel included."""
    out = tmp_path / "uncompiled.npz"
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    proc = subprocess.run([sys.executable, "-c", _UNCOMPILED, json.dumps(_RUNS), str(out),
                           ",".join(SERIES)],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().endswith("1")  # really uncompiled
    slow = np.load(out)
    for key, case, name, kw in _RUNS:
        r = paper.run(case, name, **kw)
        for s in SERIES:
            np.testing.assert_allclose(getattr(r, s), slow[f"{key}_{s}"], rtol=1e-12,
                                       atol=1e-12, err_msg=f"{key}.{s}")
    b = simulate_batch([paper.arm(m2=0.9), paper.arm(m2=1.2)], paper.controller("antsm"),
                          paper.trajectory(1), duration=0.03,
                          noise=tc.MeasurementNoise(3e-3, "B"), seed=[4, 5],
                          disturbance=tc.SineDisturbance(1.0, 0.5), series="all")
    np.testing.assert_allclose(b.rmse, slow["batch_rmse"], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(b.series["tau"], slow["batch_tau"], rtol=1e-12, atol=1e-12)


def _loop_inputs(plant, ctrl, traj, duration, disturbance, noise_sigma=0.0, vel_mode=0):
    """The arguments simulate() hands the loop, built by hand."""
    dt = ctrl.dt
    steps = round(duration / dt)
    t = np.arange(steps + 1) * dt
    ref = np.ascontiguousarray(np.stack(traj.sample(t), axis=1))
    stage_times = np.arange(2 * steps * 10 + 1) * (dt / 20.0)
    spec = disturbance.kernel_spec(ctrl.n, stage_times)
    noise = (np.random.default_rng(1).standard_normal((steps + 1, ctrl.n)) * noise_sigma
             if noise_sigma else np.zeros((0, ctrl.n)))
    kind, p = plant.kernel()
    q0, dq0, model_p = ref[0, 0].copy(), np.zeros(ctrl.n), np.zeros(1)
    for a in (q0, dq0, model_p, ref):  # read-only, as simulate() hands them over
        a.setflags(write=False)
    return (kind, p, q0, dq0, ctrl.icfg, ctrl.fcfg, ctrl.gains,
            ctrl.M_bar, np.zeros_like(ctrl.state), 0, model_p, ref, dt, 10, spec.amp,
            spec.omega, spec.phase, spec.step_time, spec.step_value, spec.table, noise, vel_mode,
            np.array([100.0, 1e4, 1e9]))


def _run(args, generic):
    """The fused loop on ``args`` by its ``generic`` (array) or its fast path, through
    ``run_loop``, the entry ``simulate`` compiles (so the test loads that kernel rather than
    compile the loop a second time), with the metric accumulators of a batch run."""
    n_samples, n = args[11].shape[0], args[2].shape[0]
    log = np.full((_loop.N_LOG, n_samples, n), np.nan)
    status, value = np.zeros(3, dtype=np.int64), np.zeros(1)
    macc, wacc = np.zeros((_loop.N_ACC, n)), np.zeros((1, 2, n))
    path = _loop.plant_path(args[0], n, 0, args[14], args[15], args[16], args[17], args[19],
                            paper_step=True, delays=(0, 0), generic=generic)
    assert (path[2] is True) == generic  # the array path, or one of the two-link arm's
    done = _loop.run_loop(*args, log, status, value, np.array([[0.1, 0.2]]), macc, wacc,
                          *path, 0, 0, 0, np.zeros((FX.N_EFF, n)))
    return done, log, status, macc, wacc


@pytest.mark.parametrize("disturbance", [
    tc.SineDisturbance(1.0, 0.5),
    tc.SineDisturbance([1.0, 0.4], [0.5, 2.0], [0.0, 1.0]) + tc.StepDisturbance(0.1, [0.5, -1.0]),
    tc.CallableDisturbance(lambda t: [np.cos(7 * t), t]) + tc.SineDisturbance(0.5, 1.0, 0.3),
], ids=["paper", "mixed", "callable"])
@pytest.mark.slow
def test_two_link_fast_path_equals_generic_path(disturbance):
    """The scalar two-link integrator performs the generic array path's operations in the
    same order: identical bits, including the metric accumulators."""
    args = _loop_inputs(paper.arm(payload=0.2, payload_time=0.1), paper.controller("antsm"),
                        paper.trajectory(3), 0.3, disturbance, noise_sigma=1e-3, vel_mode=2)
    fast, generic = _run(args, False), _run(args, True)
    assert fast[0] == generic[0] == args[11].shape[0]
    for a, b in zip(fast[1:], generic[1:], strict=True):
        np.testing.assert_array_equal(a, b)
    assert np.isfinite(fast[1]).all()


@pytest.mark.parametrize("name, params", [(name, {}) for name in registry.names()]
                         + [("antsm", {"switching": "sign"})])
def test_the_paper_step_gives_the_general_steps_bits_in_the_loop(name, params):
    """The loop's paper path compiles the paper's step (``controller_step(..., general=None)``:
    those laws alone) and its general path the general step, every law: for each law the paper
    path takes, the same bits (the two-link paths agree on their own: above)."""
    arm = paper.arm()
    model_based = registry.is_model_based(name)
    ctrl = registry.build(name, 2, **params, **({"model": arm} if model_based else {}))
    args = list(_loop_inputs(arm, ctrl, paper.trajectory(1), 0.2, tc.SineDisturbance(),
                             noise_sigma=1e-4))
    if model_based:
        args[9], args[10] = arm.kernel()  # the model: the arm itself
    assert CK.paper_step(ctrl.icfg, ctrl.gains)
    _assert_same_bits(args, (True, None, None, None, None), (None, True, False, False, True))


def test_simulate_on_the_paper_path_compiles_no_metric_accumulators():
    """``simulate`` keeps the log and passes ``macc = wacc = None`` on the paper's path, so
    that specialisation compiles no accumulator; a batch passes arrays (its own
    specialisation), the other paths empty arrays (one specialisation with the batches)."""
    import inspect

    from numba import types

    names = list(inspect.signature(_loop.simulate_run_fx.py_func).parameters)
    at = {name: names.index(name) for name in ("macc", "wacc", "sine_path")}
    paper.run(1, "antsm", duration=0.01)
    paper_sigs = [sig for sig in _loop.run_loop.signatures
                  if sig[at["sine_path"]] != types.none]
    assert any(sig[at["macc"]] == types.none and sig[at["wacc"]] == types.none
               for sig in paper_sigs)
    kw = {"duration": 0.05, "disturbance": tc.SineDisturbance(1.0, 0.5)}
    batch = simulate_batch(paper.arm(), [paper.controller("antsm")] * 2, paper.trajectory(1),
                           lanes=False, **kw)
    run = tc.simulate(paper.arm(), paper.controller("antsm"), paper.trajectory(1), **kw)
    np.testing.assert_array_equal(batch.rmse[0], tc.metrics.rmse(run))
    assert run.status == "ok" and np.all(batch.rmse > 0.0)


def _assert_same_bits(args, path_a, path_b, delays=(0, 0)):
    """The loop on two paths: every sample kept, the same log and status bit for bit, and a
    finite torque throughout."""
    runs = [_run_path(args, path, delays) for path in (path_a, path_b)]
    assert runs[0][0] == runs[1][0] == args[11].shape[0]
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, b)
    assert np.isfinite(runs[0][1][_loop.LOG_TAU]).all()


def _run_path(args, path, delays=(0, 0)):
    """The fused loop on ``args`` by the given path (``plant_path``'s five values), with the
    measurement and actuation ``delays`` [samples]."""
    n_samples, n = args[11].shape[0], args[2].shape[0]
    log = np.full((_loop.N_LOG, n_samples, n), np.nan)
    status, value = np.zeros(3, dtype=np.int64), np.zeros(1)
    done = _loop.run_loop(*args, log, status, value, np.zeros((0, 2)), np.zeros((0, n)),
                          np.zeros((0, 2, n)), *path, *delays, 0, np.zeros((FX.N_EFF, n)))
    return done, log, status


def test_singular_mass_is_reported_the_same_on_both_paths():
    arm = paper.arm()
    args = list(_loop_inputs(arm, paper.controller("antsm"), paper.trajectory(1), 0.05,
                             tc.SineDisturbance()))
    p = np.array(arm.kernel()[1])
    p[PK.P_L2] = 0.0  # M22 = 0: the mass matrix is singular at once
    p.setflags(write=False)  # as a plant's own vector: the loop's cached signature
    args[1] = p
    fast, generic = _run(tuple(args), False), _run(tuple(args), True)
    assert fast[2][0] == generic[2][0] == _loop.SINGULAR_MASS
    assert fast[0] == generic[0]
    np.testing.assert_array_equal(fast[1], generic[1])


def test_disturbance2_equals_disturbance_at():
    rng = np.random.default_rng(0)
    same = np.array([[1.0, 2.0], [0.5, 0.5]])
    amp = rng.normal(size=(2, 2))
    phase = np.array([[0.3, 0.3], [0.0, 1.0]])
    step_t, step_v = np.array([0.5, 2.0]), rng.normal(size=(2, 2))
    table = rng.normal(size=(11, 2))
    out = np.empty(2)
    for stage, t in enumerate(np.linspace(0.0, 3.0, 11)):
        for tab in (table, np.zeros((0, 2))):
            _loop.disturbance_at(t, stage, amp, same, phase, step_t, step_v, tab, out)
            got = _loop.disturbance2(t, stage, amp, same, phase, step_t, step_v, tab)
            np.testing.assert_array_equal(got, out)
    # The shared sine of equal frequency and phase is the sine each joint would compute.
    _loop.disturbance_at(1.3, 0, amp, same, phase, step_t[:0], step_v[:0], table[:0], out)
    expect = [amp[0, 0] * np.sin(1.3 + 0.3) + amp[1, 0] * np.sin(0.65),
              amp[0, 1] * np.sin(2.6 + 0.3) + amp[1, 1] * np.sin(0.65 + 1.0)]
    np.testing.assert_allclose(out, expect, rtol=1e-15)


def test_scalar_two_link_accel_equals_plant_accel():
    arm = paper.arm(payload=0.4, payload_time=1.0)
    kind, p = arm.kernel()
    rng = np.random.default_rng(3)
    M, b, out = np.empty((2, 2)), np.empty(2), np.empty(2)
    for t in (0.5, 1.5):
        for _ in range(50):
            q, dq, tau, td = (rng.normal(size=2) for _ in range(4))
            ok = PK.plant_accel(kind, p, t, q, dq, tau, td, M, b, out)
            got = PK.two_link_accel(p, t, *q, *dq, *tau, *td)
            assert got[0] == ok
            np.testing.assert_array_equal(got[1:], out)


def test_folded_two_link_accel_equals_the_scalar_one():
    """The constants hoisted once per run give the bits of the per-stage arithmetic, before
    and after the payload time, and report a singular mass matrix the same way."""
    arm = paper.arm(payload=0.4, payload_time=1.0)
    _, p = arm.kernel()
    rng = np.random.default_rng(4)
    for t, on in ((0.5, False), (1.0, True), (1.5, True)):
        c = PK.two_link_constants(p, on)
        for _ in range(50):
            q, dq, tau, td = (rng.normal(size=2) * 3.0 for _ in range(4))
            got = PK.two_link_accel_folded(c, *q, *dq, *tau, *td)
            assert got == PK.two_link_accel(p, t, *q, *dq, *tau, *td)
    # Before the payload time the products are those of the bare arm, not of the payload.
    assert PK.two_link_constants(p, False)[0] == 0.8 * 0.8 * 1.0
    assert PK.two_link_constants(p, True)[0] == 0.8 * 0.8 * 1.4
    singular = np.array(p)
    singular[PK.P_L2] = 0.0
    c = PK.two_link_constants(singular, False)
    got = PK.two_link_accel_folded(c, 0.1, 0.2, 0.3, 0.4, 1.0, 2.0, 0.0, 0.0)
    assert got == PK.two_link_accel(singular, 0.0, 0.1, 0.2, 0.3, 0.4, 1.0, 2.0, 0.0, 0.0)
    assert got[0] is False


@pytest.mark.slow
def test_scalar_sine_path_without_disturbance_equals_generic_path():
    """No disturbance at all (zero sinusoid rows) also takes the scalar path: same bits as the
    array path."""
    args = list(_loop_inputs(paper.arm(payload=0.2, payload_time=0.1),
                             paper.controller("antsm"), paper.trajectory(1), 0.2,
                             tc.SineDisturbance()))
    for i in (14, 15, 16):  # amp, omega, phase: no rows
        args[i] = np.zeros((0, 2))
    fast, generic = _run(tuple(args), False), _run(tuple(args), True)
    assert fast[0] == generic[0] == args[11].shape[0]
    for a, b in zip(fast[1:], generic[1:], strict=True):
        np.testing.assert_array_equal(a, b)


def test_step_equals_the_kernel_and_reuses_its_output():
    """Controller.step (packed buffers, direct entry point) is controller_step: same bits for
    every law, contiguous or strided inputs, with or without a velocity."""
    rng = np.random.default_rng(7)
    for make in (lambda: tc.ANTSM(7, switching="sign"), lambda: tc.CNTSM(7), lambda: tc.NTSM(7),
                 lambda: tc.TDC(7, L=2e-3, accel_cutoff=50.0), lambda: tc.ANTSM(7)):
        fast, ref_ctrl = make(), make()
        qs = rng.normal(scale=1e-2, size=(30, 7)).cumsum(axis=0)
        refs = rng.normal(scale=1e-2, size=(30, 3, 7))
        fast.reset(qs[0])
        ref_ctrl.reset(qs[0])
        out, work = np.empty((4, 7)), np.empty((4, 7))
        tau_first = None
        for k in range(30):
            use_dq = k % 3 == 0
            dq = rng.normal(size=7) if use_dq else None
            strided = np.repeat(qs[k], 2)[::2]  # not contiguous
            tau = fast.step(k * 1e-3, strided if k % 2 else qs[k], dq, refs[k])
            tau_first = tau if tau_first is None else tau_first
            assert tau is tau_first and np.shares_memory(tau, fast._fbuf)
            CK.controller_step(ref_ctrl.icfg, ref_ctrl.fcfg, ref_ctrl.gains, ref_ctrl.M_bar,
                               ref_ctrl.state, qs[k], np.zeros(7) if dq is None else dq,
                               use_dq, refs[k], np.zeros((7, 7)), np.zeros(7), out, work,
                               True)
            np.testing.assert_array_equal(tau, out[0])
            np.testing.assert_array_equal(fast.K_hat, out[3])
        np.testing.assert_array_equal(fast.state, ref_ctrl.state)


def test_step_slow_inputs_and_shape_errors():
    ctrl, twin = tc.ANTSM(3), tc.ANTSM(3)
    ctrl.reset([0.0, 0.0, 0.0])
    twin.reset([0.0, 0.0, 0.0])
    ref = np.full((3, 3), 0.1)
    a = ctrl.step(0.0, [0, 0, 0], None, ref.tolist()).copy()  # lists, ints
    b = twin.step(0.0, np.zeros(3), None, ref).copy()
    np.testing.assert_array_equal(a, b)
    before = ctrl.state.copy()
    with pytest.raises(tc.ShapeError, match=r"ANTSM.q_meas: expected shape \(3,\)"):
        ctrl.step(0.0, np.zeros(2), None, ref)
    with pytest.raises(tc.ShapeError, match=r"ANTSM.dq_meas: expected shape \(3,\)"):
        ctrl.step(0.0, np.zeros(3), np.zeros(4), ref)
    with pytest.raises(tc.ShapeError):
        ctrl.step(0.0, np.zeros(3), None, np.zeros((3, 2)))
    np.testing.assert_array_equal(ctrl.state, before)


def test_controller_pickles_and_copies_mid_run():
    """The kernel arrays are views of two buffers; a copy must rebuild them, not detach them."""
    ctrl = tc.ANTSM(2)
    ctrl.reset([0.0, 0.0])
    ref = np.full((3, 2), 0.05)
    for k in range(5):
        ctrl.step(k * 1e-3, np.full(2, 1e-3 * k), None, ref)
    copies = [pickle.loads(pickle.dumps(ctrl)), copy.deepcopy(ctrl)]
    expect = ctrl.step(5e-3, np.full(2, 6e-3), None, ref).copy()
    for other in copies:
        np.testing.assert_array_equal(other.step(5e-3, np.full(2, 6e-3), None, ref), expect)
        np.testing.assert_array_equal(other.state, ctrl.state)
        assert np.shares_memory(other.state, other._fbuf)
        assert not other.gains.flags.writeable


@pytest.mark.slow
def test_every_kernel_is_cached_on_disk():
    """cache=True on every compiled function, so a second process pays no compilation."""
    root = Path(tc.__file__).parent
    files = [root / "simulation" / "_loop.py", root / "simulation" / "batch.py",
             root / "controllers" / "kernels.py", root / "plants" / "kernels.py"]
    seen = 0
    for path in files:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef):
                for dec in node.decorator_list:
                    if isinstance(dec, ast.Call) and getattr(dec.func, "id", "") == "njit":
                        seen += 1
                        kw = {k.arg: k.value for k in dec.keywords}
                        assert "cache" in kw and kw["cache"].value is True, (path.name, node.name)
                        assert "fastmath" not in kw, (path.name, node.name)
    assert seen >= 15


def test_numpy_reference_law_of_the_benchmark_agrees_with_the_kernel():
    from tdcontrol.studies.bench import NumpyANTSM

    rng = np.random.default_rng(11)
    qs = rng.normal(scale=1e-3, size=(200, 7)).cumsum(axis=0)
    refs = rng.normal(scale=1e-2, size=(200, 3, 7))
    ours, theirs = tc.ANTSM(7), NumpyANTSM(7)
    ours.reset(qs[0])
    theirs.reset(qs[0])
    for k in range(200):
        np.testing.assert_allclose(ours.step(k * 1e-3, qs[k], None, refs[k]),
                                   theirs.step(k * 1e-3, qs[k], None, refs[k]),
                                   rtol=1e-12, atol=1e-12)


def test_c_reference_is_the_same_algorithm(tmp_path):
    """The benchmark's C implementation, given the library's reference samples, logs the same
    numbers as paper.run (a short run)."""
    from tdcontrol.studies import bench

    source = Path(__file__).resolve().parents[2] / "benchmarks" / "c_reference" / "tdc_case1.c"
    lib, why = bench._build_c(source, str(tmp_path))
    if lib is None:
        pytest.skip(why)
    res = paper.run(1, "antsm", duration=0.3)
    n_samples = res.t.shape[0]
    ref = np.ascontiguousarray(np.stack([res.q_d, res.dq_d, paper.trajectory(1).sample(res.t)[2]],
                                        axis=1))
    buf = np.empty((_loop.N_LOG + 1) * n_samples * 2)
    params = bench._c_params()
    done = lib.tdc_case1_run(bench.ctypes.byref(params), n_samples, 10, ref.ctypes.data,
                             buf.ctypes.data)
    assert done == n_samples
    log = buf[:_loop.N_LOG * n_samples * 2].reshape(_loop.N_LOG, n_samples, 2)
    rows = {"q": _loop.LOG_Q, "dq": _loop.LOG_DQ, "tau": _loop.LOG_TAU, "h": _loop.LOG_H,
            "h_hat": _loop.LOG_H_HAT, "K_hat": _loop.LOG_K_HAT, "s": _loop.LOG_S}
    for name, row in rows.items():
        np.testing.assert_allclose(log[row], getattr(res, name), rtol=1e-12, atol=1e-12,
                                   err_msg=name)
    error = buf[_loop.N_LOG * n_samples * 2:].reshape(n_samples, 2)
    np.testing.assert_allclose(error, res.error, rtol=1e-12, atol=1e-15)


def test_c_program_with_compiled_in_constants_equals_the_c_reference(tmp_path):
    """The bench's yardstick (the paper's constants folded in at compile time) is the same
    program: bit for bit the C reference's log and error on a short run."""
    from tdcontrol.studies import bench

    here = Path(__file__).resolve().parents[2] / "benchmarks" / "c_reference"
    lib, why = bench._build_c(here / "tdc_case1.c", str(tmp_path))
    lib_const, why_const = bench._build_c(here / "tdc_case1_const.c", str(tmp_path))
    if lib is None or lib_const is None:
        pytest.skip(why or why_const)
    n_samples = 400
    out_ref = np.full((_loop.N_LOG + 1) * n_samples * 2, -1.0)
    out_const = np.full_like(out_ref, -2.0)
    assert lib.tdc_case1_run(bench.ctypes.byref(bench._c_params()), n_samples, 10, None,
                             out_ref.ctypes.data) == n_samples
    assert lib_const.tdc_case1_const_run(n_samples, None, out_const.ctypes.data) == n_samples
    assert np.array_equal(out_ref, out_const, equal_nan=True)
    assert np.isfinite(out_ref[:n_samples * 2]).all()


@pytest.mark.slow
def test_bench_entry_point_reports_json(capsys):
    assert cli.main(["bench", "--quick", "--only", "step", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["machine"]["nproc"] == os.cpu_count()
    step = report["step"]
    assert step["n"] == 7 and step["max_rel_diff_vs_numpy"] < 1e-12
    assert set(step["step_us"]) == {"median", "p99"}


def _spec(disturbance, n=2):
    """The disturbance arrays of ``disturbance`` on ``n`` joints, as simulate hands them."""
    spec = disturbance.kernel_spec(n, np.linspace(0.0, 1.0, 5))
    return spec.amp, spec.omega, spec.phase, spec.step_time, spec.table


@pytest.mark.parametrize(("disturbance", "n", "kind", "eflags", "generic", "taken"), [
    (tc.SineDisturbance(), 2, PK.KIND_TWO_LINK, 0, False, 0),  # the paper's: sine on scalars
    (tc.SineDisturbance(1.0, 0.5), 2, PK.KIND_TWO_LINK, 0, False, 0),
    (tc.SineDisturbance([1.0, 0.4], [0.5, 2.0]), 2, PK.KIND_TWO_LINK, 0, False, 1),
    (tc.SineDisturbance() + tc.StepDisturbance(0.1, 1.0), 2, PK.KIND_TWO_LINK, 0, False, 1),
    (tc.CallableDisturbance(lambda t: [t, t]), 2, PK.KIND_TWO_LINK, 0, False, 1),
    (tc.SineDisturbance(), 2, PK.KIND_TWO_LINK, 0, True, 2),  # the tests' array path
    (tc.SineDisturbance(), 2, -1, 0, False, 2),  # a NumbaPlant of two joints
    (tc.SineDisturbance(), 3, -1, 0, False, 2),
    (tc.SineDisturbance(), 2, PK.KIND_TWO_LINK, FX.FX_ENCODER, False, 3),  # effects
], ids=["paper", "shared-sine", "two-sines", "steps", "table", "generic", "user", "user3",
        "effects"])
def test_plant_path_takes_one_path(disturbance, n, kind, eflags, generic, taken):
    """The paper's path alone, or every other path compiled and one of them taken."""
    amp, omega, phase, step_t, table = _spec(disturbance, n)
    path = _loop.plant_path(kind, n, eflags, amp, omega, phase, step_t, table, paper_step=True,
                            delays=(0, 0), generic=generic)
    if taken == 0:
        assert path == (True, None, None, None, None)
    else:
        assert path == (None, *(i == taken for i in (1, 2, 3)), True)


@pytest.mark.parametrize("paper_step, delays", [(False, (0, 0)), (True, (1, 0)),
                                                (True, (0, 2))])
def test_the_paper_path_needs_the_paper_step_and_no_delay(paper_step, delays):
    """A law, an option or a delay the paper's step does not compile keeps the paper's plant
    path (the fast one) with the general step (``general`` True)."""
    amp, omega, phase, step_t, table = _spec(tc.SineDisturbance())
    path = _loop.plant_path(PK.KIND_TWO_LINK, 2, 0, amp, omega, phase, step_t, table,
                            paper_step=paper_step, delays=delays)
    assert path == (True, None, None, None, True)


@pytest.mark.parametrize("name, delays", [("pid", (0, 0)), ("tde-sta", (0, 0)),
                                          ("antsm", (1, 2))])
def test_the_general_step_on_the_paper_plant_path_gives_the_other_paths_bits(name, delays):
    """The paper's plant path with the general step (another law, delays) and the two-link
    arm's general scalar path: the same bits."""
    ctrl = registry.build(name, 2)
    args = _loop_inputs(paper.arm(), ctrl, paper.trajectory(1), 0.2, tc.SineDisturbance(),
                        noise_sigma=1e-4)
    _assert_same_bits(args, (True, None, None, None, True), (None, True, False, False, True),
                      delays)


def test_plant_path_of_a_batch_needs_the_shared_sine_in_every_run():
    amp, omega, phase, step_t, table = _spec(tc.SineDisturbance(1.0, 0.5))
    stack = lambda a, b: np.stack([a, b])  # noqa: E731
    same = _loop.plant_path(PK.KIND_TWO_LINK, 2, 0, stack(amp, 2 * amp), stack(omega, omega),
                            stack(phase, phase), stack(step_t, step_t), table,
                            paper_step=True, delays=(0, 0))
    assert same == (True, None, None, None, None)
    other = np.array(phase)
    other[0, 1] += 0.1  # the second run's joints have different phases
    mixed = _loop.plant_path(PK.KIND_TWO_LINK, 2, 0, stack(amp, amp), stack(omega, omega),
                             stack(phase, other), stack(step_t, step_t), table,
                             paper_step=True, delays=(0, 0))
    assert mixed == (None, True, False, False, True)


def test_numba_drops_the_branch_of_a_path_that_is_none():
    """What the loop's specialisation by path rests on, checked on the numba installed: a
    branch ``if x is not None`` on an argument that is None is dropped before typing, also
    inside an inlined helper, so what only that branch calls is never compiled."""
    from numba import njit

    @njit
    def only_in_the_branch(x):
        return x + 1.0

    @njit(inline="always")
    def helper(path, x):
        if path is not None:
            return only_in_the_branch(x)
        return x

    @njit
    def loop(path, x):
        return helper(path, x)

    assert loop(None, 1.0) == 1.0
    assert only_in_the_branch.signatures == []
    assert loop(True, 1.0) == 2.0
    assert len(only_in_the_branch.signatures) == 1


def test_each_path_is_tested_on_its_own_argument():
    """numba prunes ``if x is not None`` only when ``x`` is None, so every path of the loop's
    start and advance is such a test and then one of its value, and the helpers of the paths
    other than the paper's are compiled on their own (inlined, their front end would run for
    every path before the pruning)."""
    import inspect
    import textwrap

    for fn in (_loop._advance, _loop._start_accel):
        tree = ast.parse(textwrap.dedent(inspect.getsource(fn.py_func)))
        ifs = sorted((node for node in ast.walk(tree) if isinstance(node, ast.If)),
                     key=lambda node: node.lineno)
        tests = [ast.unparse(node.test) for node in ifs]
        paths = ("sine_path", "pair_path", "array_path", "fx_path")
        assert tests == [test for p in paths for test in (f"{p} is not None", p)]
    for helper in (_loop._rk4_sample_generic, _loop._start_accel_pair, _loop._fx_start,
                   _loop._fx_sample, _loop.rk4_sample_two_link):
        assert helper.targetoptions.get("inline", "never") == "never", helper.__name__


def test_the_small_kernels_are_inlined_by_llvm_and_the_step_is_called():
    """The compile-time split of the loop (``_loop``'s docstring): the sine and cosine, the arm's
    acceleration and the laws' functions are compiled once and inlined by LLVM
    (``forceinline``), so a caller compiled afresh holds no call to any of them; the
    controller's step, every law in it, is a compiled function of its own, not numba-inlined
    into each loop."""
    import re

    import numba

    from tdcontrol import _trig as TR
    from tdcontrol.controllers import laws as LW

    @numba.njit(cache=False)
    def caller(c, x):
        s, co = TR.sincos(x)
        ok, a1, a2 = PK.two_link_accel_folded(c, x, 0.5 * x, x, x, 1.0, 1.0, 0.0, 0.0)
        gain = LW.adapt(1.0, x, 0.1, 0.2, 0.0, 5.0)
        return s + co + TR.sin(x) + LW.sgn(x) + LW.sat(x) + gain + a1

    c = (0.25, 0.5, 1.5, 0.25, 9.81, 19.6, 0.1, 0.2, 0.1, 0.2)
    assert np.isfinite(caller(c, 0.3))
    llvm = caller.inspect_llvm(caller.signatures[0])
    called = re.findall(r"call [^\n]*?@\"?([\w.$]+)", llvm)
    for name in ("sincos", "two_link_accel_folded", "arm_trig", "sgn", "sat", "adapt"):
        assert not [f for f in called if name in f], (name, [f for f in called if name in f])
    assert CK.controller_step.targetoptions.get("inline", "never") == "never"
    assert _loop.run_loop is _loop.simulate_run_fx
