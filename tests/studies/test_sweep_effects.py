"""Plant effects in sweeps: the [effects] table, effect parameters as sweep axes, the rows'
columns, the runs against direct simulations with the same effects, the spec's checks and
hash, the Parquet store, and a robot scenario (MuJoCo)."""

from __future__ import annotations

import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol.cases import catalogue, paper
from tdcontrol.errors import ParameterError
from tdcontrol.studies import runner, sweep

pytestmark = pytest.mark.scale

DURATION = 0.1
STRIBECK = {"Fs": 8.0, "Fc": 3.0, "vs": 0.05}


def _spec(**sections):
    doc = {"sweep": {"name": "fx", "chunk_size": 4}, "fixed": {"duration": DURATION}}
    doc.update(sections)
    return sweep.SweepSpec.from_dict(doc)


def _direct(run: dict):
    """The run's metrics from paper.build_run and simulate(effects=...), without the runner."""
    case = paper.build_run(run["case"], run["controller"], **run["overrides"],
                           seed=run["seed"])
    s = case.settings
    res = tc.simulate(case.plant, case.controller, case.trajectory, duration=s.duration,
                      dt=s.dt, substeps=s.substeps, disturbance=case.disturbance,
                      noise=case.noise, seed=s.seed, velocity=s.velocity,
                      effects=tc.PlantEffects(**run["effects"]), **case.delays)
    return res.metrics()


def _assert_row_is(row, metrics):
    for key in ("rmse", "tau_total_variation", "K_hat_max"):
        for j, x in enumerate(metrics[key]):
            got = row[f"{key}_j{j + 1}"]
            if x is None:  # a law without an adaptive gain
                assert np.isnan(got), key
            else:
                assert got == pytest.approx(x, rel=1e-12, abs=1e-15), key


def test_a_fixed_effects_table_reaches_every_run():
    spec = _spec(effects={"encoder_counts": 4096, "stribeck": STRIBECK},
                 grid={"eta": [5.0, 20.0]}, monte_carlo={"runs": 2, "seed": 1})
    assert spec.effects == {"encoder_counts": 4096.0, "stribeck.Fs": 8.0, "stribeck.Fc": 3.0,
                            "stribeck.vs": 0.05}
    runs = spec.runs()
    assert len(runs) == 4
    for run in runs:
        assert run["effects"] == {"encoder_counts": 4096.0, "stribeck": STRIBECK}
        assert not any(k.startswith("effects") for k in run["overrides"])
    rows = runner.run_chunk(runs)
    plain = runner.run_chunk([{k: x for k, x in run.items() if k != "effects"}
                              for run in runs])
    for run, row, without in zip(runs, rows, plain, strict=True):
        assert row["status"] == "ok", row["message"]
        assert row["effects.encoder_counts"] == 4096.0 and row["effects.stribeck.Fs"] == 8.0
        _assert_row_is(row, _direct(run))
        assert row["rmse_j1"] != without["rmse_j1"]
        assert not any(k.startswith("effects") for k in without)
    # The batch of a chunk groups runs of the same effects only.
    assert rows[0]["eta"] == rows[1]["eta"] == 5.0


def test_effect_parameters_are_sweep_axes():
    # Quoted flat names and nested tables, in the grid and among the random parameters; the
    # swept value replaces the [effects] table's.
    spec = _spec(effects={"stribeck": STRIBECK, "actuator_bandwidth": 800.0},
                 grid={"effects.actuator_bandwidth": [300.0, 3000.0],
                       "effects": {"stribeck": {"Fs": [4.0, 12.0]}}},
                 random={"samples": 2, "seed": 5,
                         "params": {"effects.torque_ripple.amplitude": {"low": 0.0,
                                                                         "high": 0.2},
                                    "effects.torque_ripple.periods": {"choices": [20.0]}}})
    assert set(spec.swept) == {"effects.actuator_bandwidth", "effects.stribeck.Fs",
                               "effects.torque_ripple.amplitude",
                               "effects.torque_ripple.periods"}
    runs = spec.runs()
    assert len(runs) == 2 * 2 * 2
    bandwidths = sorted({r["effects"]["actuator_bandwidth"] for r in runs})
    assert bandwidths == [300.0, 3000.0]
    assert sorted({r["effects"]["stribeck"]["Fs"] for r in runs}) == [4.0, 12.0]
    assert all(r["effects"]["stribeck"]["Fc"] == 3.0 for r in runs)
    rows = runner.run_chunk(runs)
    for run, row in zip(runs, rows, strict=True):
        assert row["status"] == "ok", row["message"]
        assert row["effects.actuator_bandwidth"] == run["effects"]["actuator_bandwidth"]
        assert row["effects.torque_ripple.amplitude"] == \
            run["effects"]["torque_ripple"]["amplitude"]
        _assert_row_is(row, _direct(run))
    assert len({row["rmse_j1"] for row in rows}) == len(rows)


def test_a_spec_without_effects_keeps_its_hash_and_runs():
    doc = {"sweep": {"name": "fx"}, "fixed": {"duration": DURATION},
           "grid": {"eta": [5.0, 20.0]}}
    plain = sweep.SweepSpec.from_dict(doc, check=False)
    assert "effects" not in plain.normalised() and plain.effects is None
    assert all("effects" not in r for r in plain.runs())
    with_fx = sweep.SweepSpec.from_dict({**doc, "effects": {"encoder_counts": 4096}},
                                        check=False)
    assert with_fx.hash != plain.hash
    swept = sweep.SweepSpec.from_dict(
        {**doc, "grid": {**doc["grid"], "effects.encoder_counts": [1024, 4096]}}, check=False)
    assert swept.effects is None and swept.hash != plain.hash
    assert swept.runs()[0]["effects"] == {"encoder_counts": 1024.0}


@pytest.mark.parametrize("sections, match", [
    ({"effects": {"encoder_count": 4096}}, "encoder_counts"),
    ({"effects": {"stribeck": {"Fs": 1.0, "Fc": 1.0, "vs": 0.1, "fv": 1.0}}}, "Fv"),
    ({"effects": {"stribeck": 3.0}}, "must be a table"),
    ({"effects": {"encoder_counts": "many"}}, "must be a number"),
    ({"grid": {"effects.stribeck.fs": [1.0]}}, "effects.stribeck.Fs"),
    ({"grid": {"effects": {"lugre": {"sigma9": [1.0]}}}}, "effect parameter"),
    ({"grid": {"effects.stribeck.Fs": [1.0, 2.0]}}, "missing: Fc, vs"),
    ({"effects": {"actuator_bandwidth": -5.0}}, "first run is rejected.*actuator_bandwidth"),
    ({"effects": {"actuator_bandwidth": [1.0, 2.0, 3.0]}}, "first run is rejected.*2 values"),
])
def test_the_checks_name_what_is_wrong(sections, match):
    with pytest.raises(ParameterError, match=match):
        _spec(**sections)


def test_an_invalid_swept_value_is_an_invalid_row():
    # The first point is fine; the second's ripple amplitude is out of range.
    spec = _spec(effects={"torque_ripple": {"periods": 10.0}},
                 grid={"effects.torque_ripple.amplitude": [0.1, 1.5]})
    rows = runner.run_chunk(spec.runs())
    assert [r["status"] for r in rows] == ["ok", "invalid"]
    assert "amplitude" in rows[1]["message"] and np.isnan(rows[1]["rmse_j1"])
    assert rows[1]["effects.torque_ripple.amplitude"] == 1.5


def test_a_sweep_stores_the_effect_columns(tmp_path):
    pytest.importorskip("pyarrow")
    spec = _spec(effects={"lugre": {"sigma0": 2000.0, "sigma1": 20.0, "sigma2": 0.4,
                                    "Fc": 2.0, "Fs": 3.0, "vs": 0.01}},
                 grid={"effects.actuator_bandwidth": [500.0, 2000.0], "eta": [5.0, 20.0]})
    report = sweep.run_sweep(spec, tmp_path / "out")
    assert report.runs_run == 4
    table = sweep.read_results(tmp_path / "out")
    cols = sweep.table_columns(table)
    assert cols["effects.lugre.sigma0"].tolist() == [2000.0] * 4
    assert sorted(set(cols["effects.actuator_bandwidth"].tolist())) == [500.0, 2000.0]
    direct = runner.run_chunk(spec.runs())
    assert cols["rmse_j2"].tolist() == [r["rmse_j2"] for r in direct]
    # Rerun: resumed, nothing to do.
    assert sweep.run_sweep(spec, tmp_path / "out").runs_run == 0


@pytest.mark.robots
def test_a_robot_scenario_sweep_takes_the_effects():
    pytest.importorskip("mujoco")
    effects = {"actuator_bandwidth": 3000.0, "lugre": {"sigma0": 5000.0, "sigma1": 50.0,
                                                       "sigma2": 0.1, "Fc": 0.5, "Fs": 0.8,
                                                       "vs": 0.01}}
    spec = _spec(sweep={"name": "robot-fx", "case": "ur5-tracking", "controller": "tdc"},
                 fixed={"duration": 0.02}, effects=effects,
                 grid={"effects.encoder_counts": [4096.0, 65536.0]})
    runs = spec.runs()
    rows = runner.run_chunk(runs)
    for run, row in zip(runs, rows, strict=True):
        assert row["status"] == "ok", row["message"]
        res = catalogue.load("ur5-tracking", "tdc", **run["overrides"], seed=run["seed"]).run(
            effects=tc.PlantEffects(**run["effects"]))
        assert res.settings["effects"]["lugre"]["sigma0"] == 5000.0
        _assert_row_is(row, res.metrics())
    assert rows[0]["rmse_j1"] != rows[1]["rmse_j1"]
