"""Batches: each run is the serial simulate() run, whatever the threads; metrics computed in the
loop equal metrics.summary; Monte Carlo draws are reproducible; divergence stays per run."""

import numba
import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol import metrics
from tdcontrol.cases import paper
from tdcontrol.simulation.batch import METRICS, SERIES, BatchResult, simulate_batch

DURATION = 1.2  # past 1 s, so rmse_after_1s is defined
WINDOWS = {"early": (0.1, 0.5), "late": (0.9, 1.2)}


def _runs():
    arms = [paper.arm(m2=0.8), paper.arm(m2=1.0, Fc=3.0), paper.arm(m2=1.25, payload=0.2,
                                                                     payload_time=0.4)]
    ctrls = [paper.controller("antsm"), paper.controller("antsm", K_max=6.0, eta=40.0),
             paper.controller("antsm", rho1=3.0, M_bar=0.08)]
    dists = [tc.SineDisturbance(1.0, 0.5, 0.0), tc.SineDisturbance(0.6, 0.5, 1.0),
             tc.SineDisturbance([1.4, 0.2], 0.5, [2.0, 0.5])]
    return arms, ctrls, dists


def _serial(arm, ctrl, dist, seed, noise, duration=DURATION, **kw):
    return tc.simulate(arm, ctrl, paper.trajectory(1), duration=duration, disturbance=dist,
                       noise=noise, seed=seed, **kw)


@pytest.mark.parametrize("variant", ["A", "B"])
def test_batch_equals_serial_simulate(variant):
    arms, ctrls, dists = _runs()
    noise = tc.MeasurementNoise(3e-3, variant)
    seeds = [11, 12, 13]
    batch = simulate_batch(arms, ctrls, paper.trajectory(1), duration=DURATION,
                           disturbance=dists, noise=noise, seed=seeds, windows=WINDOWS,
                           series="all")
    assert batch.n_runs == 3 and batch.ok.all()
    for r in range(3):
        res = _serial(arms[r], ctrls[r], dists[r], seeds[r], noise)
        for name in SERIES:
            np.testing.assert_array_equal(batch.series[name][r], getattr(res, name),
                                          err_msg=name)
        summary = res.metrics(windows=WINDOWS)
        for name in METRICS:
            expect = np.array(summary[name], dtype=float)
            np.testing.assert_allclose(batch[name][r], expect, rtol=1e-12, atol=0.0,
                                       err_msg=name)
        for label in WINDOWS:
            np.testing.assert_allclose(batch.windows[label][r], summary["windows"][label],
                                       rtol=1e-12)
        rebuilt = batch.result(r)
        np.testing.assert_array_equal(rebuilt.tau, res.tau)
        np.testing.assert_array_equal(rebuilt.q_d, res.q_d)


def test_shared_objects_and_common_random_numbers():
    """One controller, plant or seed is shared by every run; the same seed gives every run the
    same noise, so runs that differ only in m2 differ only through m2."""
    arms = [paper.arm(m2=m) for m in (0.9, 1.0, 1.1, 1.0)]
    noise = tc.MeasurementNoise(3e-3)
    batch = simulate_batch(arms, paper.controller("cntsm"), paper.trajectory(1), duration=0.3,
                           disturbance=tc.SineDisturbance(), noise=noise, seed=5,
                           series=("tau", "error"))
    assert set(batch.series) == {"tau", "error"}
    np.testing.assert_array_equal(batch.series["tau"][1], batch.series["tau"][3])
    assert not np.array_equal(batch.series["tau"][0], batch.series["tau"][1])
    serial = _serial(arms[2], paper.controller("cntsm"), tc.SineDisturbance(), 5, noise, 0.3)
    np.testing.assert_array_equal(batch.series["error"][2], serial.error)
    assert np.array_equal(batch["seed"], [5, 5, 5, 5])


def test_thread_count_does_not_change_the_numbers():
    arms = [paper.arm(m2=m) for m in np.linspace(0.8, 1.2, 7)]
    kw = dict(duration=0.4, disturbance=tc.SineDisturbance(), noise=tc.MeasurementNoise(3e-3),
              seed=list(range(7)), series=("tau",), windows=[(0.1, 0.3)])
    results = [simulate_batch(arms, paper.controller("antsm"), paper.trajectory(1), threads=t,
                              **kw) for t in sorted({1, numba.config.NUMBA_NUM_THREADS})]
    results.append(simulate_batch(arms, paper.controller("antsm"), paper.trajectory(1), **kw))
    first = results[0]
    for other in results[1:]:
        for name in METRICS:
            np.testing.assert_array_equal(other[name], first[name])
        np.testing.assert_array_equal(other.series["tau"], first.series["tau"])
    assert numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS  # restored


def test_noise_blocks_match_serial_runs():
    """Noise is drawn per block of runs (memory stays flat); runs in later blocks still get
    their own seed's noise."""
    n_runs = 4 * numba.config.NUMBA_NUM_THREADS + 3  # more than one block
    seeds = [100 + r for r in range(n_runs)]
    noise = tc.MeasurementNoise(3e-3, "B")
    batch = simulate_batch(paper.arm(), paper.controller("ntsm"), paper.trajectory(1),
                           duration=0.1, noise=noise, seed=seeds, series=("tau",))
    for r in (0, n_runs - 1):
        res = _serial(paper.arm(), paper.controller("ntsm"), None, seeds[r], noise, 0.1)
        np.testing.assert_array_equal(batch.series["tau"][r], res.tau)


def test_a_diverging_run_is_reported_and_the_others_complete():
    q0 = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 0.0]])
    bounds = {"q_max": 2.5}
    batch = simulate_batch(paper.arm(), paper.controller("antsm"), paper.trajectory(1),
                           duration=0.2, q0=q0, bounds=bounds, series=("q",))
    assert list(batch.status) == ["ok", "diverged", "ok"]
    assert batch.n_samples.tolist() == [201, 1, 201]
    serial = tc.simulate(paper.arm(), paper.controller("antsm"), paper.trajectory(1),
                         duration=0.2, q0=q0[1], bounds=bounds)
    assert serial.status == "diverged"
    assert batch.message[1] == serial.message and batch.message[0] == ""
    assert np.isnan(batch.series["q"][1, 1:]).all()
    np.testing.assert_allclose(batch.rmse[1], metrics.rmse(serial), rtol=1e-12)
    assert np.isnan(batch.rmse_after_1s).all()  # 0.2 s runs: undefined, not zero


def test_metrics_that_do_not_apply_are_nan():
    tdc, ct = (simulate_batch(paper.arm(), paper.controller(name), paper.trajectory(1),
                              duration=0.1) for name in ("tdc", "computed-torque"))
    for batch in (tdc, ct):
        assert np.isnan(batch.K_hat_mean).all() and np.isnan(batch.K_hat_max).all()
        assert np.isfinite(batch.rmse).all()
    assert np.isfinite(tdc.tde_error_rms).all() and np.isnan(ct.tde_error_rms).all()


def test_monte_carlo_draws_reproduce_and_match_paper_run():
    mc = paper.monte_carlo(2, "antsm", 3, seed=42, duration=0.5, payload_spread=0.2)
    assert isinstance(mc, BatchResult)
    assert mc.rmse.shape == (3, 2) and mc["rmse"] is mc.rmse
    assert np.all((mc["m2"] >= 0.8) & (mc["m2"] <= 1.2))
    assert np.all((mc["disturbance_amplitude"] >= 0.5) & (mc["disturbance_amplitude"] <= 1.5))
    assert np.all((mc["disturbance_phase"] >= 0.0) & (mc["disturbance_phase"] < 2 * np.pi))
    assert len(set(mc["seed"].tolist())) == 3
    for r in range(3):
        res = paper.run(2, "antsm", duration=0.5, m2=float(mc["m2"][r]),
                        disturbance_amplitude=float(mc["disturbance_amplitude"][r]),
                        disturbance_phase=float(mc["disturbance_phase"][r]),
                        seed=int(mc["seed"][r]))
        np.testing.assert_allclose(mc.rmse[r], metrics.rmse(res), rtol=1e-12)
        np.testing.assert_allclose(mc.tau_total_variation[r],
                                   metrics.torque_total_variation(res), rtol=1e-12)
    again = paper.monte_carlo(2, "antsm", 3, seed=42, duration=0.5, threads=1)
    fewer = paper.monte_carlo(2, "antsm", 2, seed=42, duration=0.5)
    other = paper.monte_carlo(2, "antsm", 3, seed=43, duration=0.5)
    for name in METRICS:
        np.testing.assert_array_equal(again[name], mc[name])
        np.testing.assert_array_equal(fewer[name], mc[name][:2])  # run r does not depend on n
    assert not np.array_equal(other.rmse, mc.rmse)
    table = mc.table()
    assert {"rmse_j1", "rmse_j2", "m2", "seed", "status"} <= set(table)
    assert all(len(col) == 3 for col in table.values())


def test_monte_carlo_rejects_drawn_overrides_and_bad_ranges():
    with pytest.raises(tc.ParameterError, match="'disturbance_amplitude' is drawn per run"):
        paper.monte_carlo(1, "antsm", 2, disturbance_amplitude=2.0)
    with pytest.raises(tc.ParameterError, match="'disturbance_phase' is drawn per run"):
        paper.monte_carlo(1, "antsm", 2, disturbance_phase=1.0)
    with pytest.raises(tc.ParameterError, match=r"paper.monte_carlo.amplitude must be"):
        paper.monte_carlo(1, "antsm", 2, amplitude=(2.0, 1.0))
    with pytest.raises(tc.ParameterError, match=r"paper.monte_carlo.payload_spread must be"):
        paper.monte_carlo(1, "antsm", 2, payload_spread=1.0)
    with pytest.raises(tc.ParameterError, match="unknown override 'etaa'"):
        paper.monte_carlo(1, "antsm", 2, etaa=3.0)


def test_simulate_batch_validates_its_runs():
    traj = paper.trajectory(1)
    with pytest.raises(tc.ParameterError, match="same number of runs; plant has 2, "
                                                "controller has 3"):
        simulate_batch([paper.arm()] * 2, [paper.controller("antsm")] * 3, traj, duration=0.1)
    with pytest.raises(tc.ParameterError, match=r"controller\[1\] differs from controller\[0\]"):
        simulate_batch(paper.arm(), [paper.controller("antsm"), paper.controller("cntsm")],
                       traj, duration=0.1)
    with pytest.raises(tc.ParameterError, match=r"disturbance\[1\] has a CallableDisturbance"):
        simulate_batch(paper.arm(), paper.controller("antsm"), traj, duration=0.1,
                       disturbance=[tc.SineDisturbance(), tc.CallableDisturbance(np.sin)])
    with pytest.raises(tc.ParameterError, match=r"disturbance\[1\] has 2 sine"):
        simulate_batch(paper.arm(), paper.controller("antsm"), traj, duration=0.1,
                       disturbance=[tc.SineDisturbance(),
                                    tc.SineDisturbance() + tc.SineDisturbance()])
    with pytest.raises(tc.ParameterError, match="simulate_batch.series must be one of"):
        simulate_batch(paper.arm(), paper.controller("antsm"), traj, duration=0.1, series="x")
    with pytest.raises(tc.ParameterError, match="must select at least one sample"):
        simulate_batch(paper.arm(), paper.controller("antsm"), traj, duration=0.1,
                       windows=[(1.0, 2.0)])
    with pytest.raises(tc.ParameterError, match="plant has 2, seed has 3"):
        simulate_batch([paper.arm()] * 2, paper.controller("antsm"), traj, duration=0.1,
                       seed=[1, 2, 3])
    with pytest.raises(tc.ParameterTypeError, match=r"simulate_batch.plant\[1\] must be a Plant"):
        simulate_batch([paper.arm(), "arm"], paper.controller("antsm"), traj, duration=0.1)
    with pytest.raises(tc.ParameterError, match="BatchResult.result needs every series"):
        simulate_batch(paper.arm(), paper.controller("antsm"), traj, duration=0.1).result(0)


def test_the_batch_calls_the_loop_with_the_types_simulate_compiles():
    """A constant argument (``False``) has a literal type in numba, which would make the batch
    compile its own specialisation of ``simulate_run_fx`` (a minute) instead of linking the
    one ``simulate`` compiled: every argument of the batch's call is a name or an item."""
    import ast
    import inspect
    import textwrap

    from tdcontrol.simulation import _loop, batch

    def loop_calls(fn):
        tree = ast.parse(textwrap.dedent(inspect.getsource(fn.py_func)))
        return [node for node in ast.walk(tree) if isinstance(node, ast.Call)
                and getattr(node.func, "attr", getattr(node.func, "id", "")) == "simulate_run_fx"]

    (call,) = loop_calls(batch._batch_kernel)
    assert len(call.args) == len(inspect.signature(_loop.simulate_run_fx.py_func).parameters)
    constants = [ast.unparse(a) for a in call.args if isinstance(a, ast.Constant)]
    assert constants == []
    # simulate calls the loop itself (no compiled wrapper that would optimise it again).
    assert _loop.run_loop is _loop.simulate_run_fx
