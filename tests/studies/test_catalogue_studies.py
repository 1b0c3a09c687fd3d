"""The runner, the sweeps and the Optuna tuning take any case of the catalogue by name
(``tdcontrol.cases.available()``), the robot scenarios included, as well as the paper's case
numbers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tdcontrol import cases, cli
from tdcontrol.cases import paper, scenarios
from tdcontrol.errors import ParameterError
from tdcontrol.studies import runner, sweep

SHORT = {"duration": 0.05}


def metric_row(result) -> dict:
    """The runner's columns of one result's metrics (NaN where a metric does not apply)."""
    summary = result.metrics()
    return {f"{key}_j{j + 1}": math.nan if summary[key][j] is None else summary[key][j]
            for key in runner.COMBINED_METRICS for j in range(result.n)}


def same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


# -- the runner -------------------------------------------------------------------------------

def test_a_paper_case_by_name_gives_the_rows_of_its_number():
    by_name, by_number = runner.run_chunk([
        {"case": "case2-noiseB", "controller": "antsm", "seed": 4, "overrides": {"duration": 0.1}},
        {"case": 2, "controller": "antsm", "seed": 4,
         "overrides": {"duration": 0.1, "noise_variant": "B"}}])
    assert by_name["case"] == "case2-noiseB" and by_number["case"] == 2
    assert by_name["status"] == "ok"
    for col in runner.metric_columns():
        assert same(by_name[col], by_number[col]), col


def test_an_invalid_catalogue_run_is_a_row_not_an_error():
    (row,) = runner.run_chunk([{"case": "case1", "controller": "antsm", "seed": 0,
                                "overrides": {"durations": 0.1}}])
    assert row["status"] == "invalid" and "unknown override 'durations'" in row["message"]
    assert math.isnan(row["rmse_j2"])


@pytest.mark.robots
def test_a_robot_scenario_runs_through_the_runner_as_its_own_run():
    rows = runner.run_chunk([
        {"case": "panda-payload", "controller": "tdc", "seed": 2, "overrides": dict(SHORT)},
        {"case": "ur5-tracking", "controller": "tdc", "seed": 0,
         "overrides": {**SHORT, "eta": 1.0}}])
    ref = metric_row(cases.load("panda-payload", "tdc", seed=2, **SHORT).run())
    assert rows[0]["status"] == "ok" and rows[0]["case"] == "panda-payload"
    assert set(runner.metric_columns(7)) <= set(rows[0])
    for col, val in ref.items():
        assert same(rows[0][col], val), col
    assert rows[1]["status"] == "invalid" and "does not apply to 'tdc'" in rows[1]["message"]
    assert set(runner.metric_columns(6)) <= set(rows[1])


# -- sweeps -----------------------------------------------------------------------------------

@pytest.mark.scale
def test_a_sweep_over_a_paper_case_by_name(tmp_path):
    spec = sweep.SweepSpec.from_dict({
        "sweep": {"name": "noiseB", "case": "case2-noiseB", "controller": "tdc"},
        "fixed": {"duration": 0.1}, "grid": {"kp": [50.0, 100.0]},
        "monte_carlo": {"runs": 2, "seed": 1}})
    assert spec.case == "case2-noiseB" and spec.joints == 2
    assert spec.monte_carlo["draws"] == list(sweep.DRAWS)   # the paper's arm: m2 is drawn
    sweep.run_sweep(spec, tmp_path / "s")
    rows = sweep.read_results(tmp_path / "s").to_pylist()
    assert [r["case"] for r in rows] == ["case2-noiseB"] * 4
    for r in rows:
        over = {k: r[k] for k in ("duration", "kp", "disturbance_amplitude",
                                  "disturbance_phase", "m2")}
        ref = paper.run(2, "tdc", noise_variant="B", seed=r["seed"], **over).metrics()
        assert r["rmse_j1"] == ref["rmse"][0] and r["rmse_j2"] == ref["rmse"][1]
    # A paper case's number and name are different sweeps (the rows say which).
    number = sweep.SweepSpec.from_dict({"sweep": {"case": 2, "controller": "tdc"},
                                        "fixed": {"duration": 0.1, "noise_variant": "B"},
                                        "grid": {"kp": [50.0, 100.0]},
                                        "monte_carlo": {"runs": 2, "seed": 1}})
    assert number.hash != spec.hash


def test_sweep_spec_errors_for_catalogue_cases():
    with pytest.raises(ParameterError, match="SweepSpec.sweep.case must be one of 'case1', "):
        sweep.SweepSpec.from_dict({"sweep": {"case": "case9"}}, check=False)
    with pytest.raises(ParameterError, match=r"SweepSpec.sweep.case must be one of 1, 2, 3, "
                                             r"got 4 \(or a case name of the catalogue: case1, "):
        sweep.SweepSpec.from_dict({"sweep": {"case": 4}}, check=False)
    with pytest.raises(ParameterError, match="SweepSpec.sweep.controller must be one of"):
        sweep.SweepSpec.from_dict({"sweep": {"case": "case1-cartesian",
                                             "controller": "computed-torque"}}, check=False)
    with pytest.raises(ParameterError, match="unknown parameter 'm2'"):
        sweep.SweepSpec.from_dict({"sweep": {"case": "panda-payload", "controller": "tdc"},
                                   "grid": {"m2": [1.0]}}, check=False)
    with pytest.raises(ParameterError, match=r"draws must be among disturbance, noise for "
                                             r"case 'ur5-tracking'"):
        sweep.SweepSpec.from_dict({"sweep": {"case": "ur5-tracking", "controller": "tdc"},
                                   "grid": {"kp": [1.0]},
                                   "monte_carlo": {"draws": ["payload"]}}, check=False)


@pytest.mark.robots
@pytest.mark.scale
def test_a_tiny_sweep_over_a_robot_scenario(tmp_path):
    spec = sweep.SweepSpec.from_dict({
        "sweep": {"name": "panda", "case": "panda-payload", "controller": "tdc"},
        "fixed": dict(SHORT), "grid": {"kp": [300.0, 400.0]},
        "monte_carlo": {"runs": 2, "seed": 0},
        "plot": {"metric": "rmse_j7"}})
    assert spec.monte_carlo["draws"] == ["disturbance", "noise"] and spec.joints == 7
    report = sweep.run_sweep(spec, tmp_path / "s")
    assert report.n_runs == 4
    table = sweep.read_results(tmp_path / "s")
    rows = table.to_pylist()
    assert [r["status"] for r in rows] == ["ok"] * 4
    assert [r["case"] for r in rows] == ["panda-payload"] * 4
    first = rows[0]
    ref = metric_row(cases.load("panda-payload", "tdc", kp=first["kp"], seed=first["seed"],
                                disturbance_amplitude=first["disturbance_amplitude"],
                                disturbance_phase=first["disturbance_phase"], **SHORT).run())
    assert all(same(first[c], v) for c, v in ref.items())
    assert sweep.plot_sweep(tmp_path / "s")


@pytest.mark.robots
@pytest.mark.scale
def test_cli_sweeps_a_robot_scenario(tmp_path, capsys):
    spec_file = tmp_path / "r.toml"
    spec_file.write_text('[sweep]\nname = "ur5"\ncase = "ur5-tracking"\ncontroller = "tdc"\n'
                         '[fixed]\nduration = 0.05\n[grid]\nkd = [30.0, 40.0]\n')
    assert cli.main(["sweep", str(spec_file), "--out", str(tmp_path / "o"), "--no-progress",
                     "--no-plots", "--metric", "rmse_j6"]) == 0
    assert "sweep ur5: 2 runs in 1 chunks" in capsys.readouterr().out
    assert sweep.read_results(tmp_path / "o").column("case").to_pylist() == ["ur5-tracking"] * 2


# -- tuning -----------------------------------------------------------------------------------

@pytest.mark.robots
@pytest.mark.scale
def test_optuna_tunes_a_robot_scenario_from_its_own_gains(tmp_path):
    pytest.importorskip("optuna")
    from tdcontrol.studies import tuning

    res = tuning.optimize("panda-payload", controller="tdc", trials=2, mc_runs=2,
                          duration=0.05, out=tmp_path / "t")
    assert res.study_name == "panda-payload-tdc" and res.n_trials == 2
    # The first trial is the scenario's own gains; M_bar stays the scenario's.
    gains = scenarios.scenario_gains("panda-payload", "tdc")
    assert tuning._start_point("tdc", "panda-payload") == {"kp": gains["kp"], "kd": gains["kd"]}
    best = json.loads((tmp_path / "t" / "best.json").read_text())
    assert best["case"] == "panda-payload" and set(best["params"]) == {"kp", "kd"}
    start = runner.run_chunk([{"case": "panda-payload", "controller": "tdc", "seed": d["seed"],
                               "overrides": {"duration": 0.05, **{k: v for k, v in d.items()
                                                                  if k != "seed"}}}
                              for d in sweep.draw_scenarios(2, 0, draws=("disturbance",
                                                                         "noise"))])
    assert res.start[0] == tuning.robust_objective(start)["J"]


def test_tune_cli_takes_a_case_name_for_optuna_only(capsys):
    assert cli.main(["tune", "--procedure", "remark1", "--case", "panda-payload"]) == 2
    assert "--procedure remark1 runs on the paper's cases 1, 2, 3" in capsys.readouterr().err
    assert cli.main(["tune", "--procedure", "optuna", "--case", "case9"]) == 2
    assert "unknown case 'case9'" in capsys.readouterr().err


def test_catalogue_paper_case_numbers_match(tmp_path):
    assert [cases.catalogue.paper_case(n) for n in cases.available(tag="paper")] == [1, 2, 2, 3]
    assert np.isfinite(runner.run_chunk([{"case": "case3", "controller": "ntsm", "seed": 0,
                                          "overrides": {"duration": 0.05}}])[0]["rmse_j1"])
