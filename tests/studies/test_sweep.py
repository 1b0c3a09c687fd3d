"""Sweeps: the spec, the runner's rows, the Parquet store, resumption and the command line."""

from __future__ import annotations

import io
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from tdcontrol import cli, metrics
from tdcontrol.cases import paper
from tdcontrol.errors import MissingDependency, ParameterError
from tdcontrol.studies import runner, sweep

pytestmark = pytest.mark.scale

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "sweep.toml"


def small_spec(**sections):
    doc = {"sweep": {"name": "small", "chunk_size": 5}, "fixed": {"duration": 0.1},
           "grid": {"eta": [5.0, 20.0], "K_max": [5.0, 10.0, 20.0]},
           "monte_carlo": {"runs": 2, "seed": 3}}
    doc.update(sections)
    return sweep.SweepSpec.from_dict(doc)


def bits(table):
    """Every column of a results table, floats as their IEEE bit patterns."""
    out = {}
    for name in table.column_names:
        values = table.column(name).to_pylist()
        if values and isinstance(values[0], float):
            out[name] = np.array(values, dtype=np.float64).view(np.uint64).tolist()
        else:
            out[name] = values
    return out


# -- the spec -------------------------------------------------------------------------------

def test_grid_points_times_draws_in_order():
    spec = small_spec()
    assert spec.n_runs == 2 * 3 * 2
    points = spec.points()
    # Parameters in sorted order ("K_max" < "eta"), the first slowest.
    assert points[:4] == [{"K_max": 5.0, "eta": 5.0}, {"K_max": 5.0, "eta": 20.0},
                          {"K_max": 10.0, "eta": 5.0}, {"K_max": 10.0, "eta": 20.0}]
    runs = spec.runs()
    assert [r["run"] for r in runs] == list(range(12))
    draws = spec.scenarios()
    for r in runs:
        p, i = divmod(r["run"], 2)
        assert (r["point"], r["mc"]) == (p, i)
        assert r["seed"] == draws[i]["seed"]
        expected = {"duration": 0.1, **points[p],
                    **{k: val for k, val in draws[i].items() if k != "seed"}}
        assert r["overrides"] == expected
    # Common random numbers: every point sees the same scenario for a given draw index.
    assert runs[0]["overrides"]["m2"] == runs[4]["overrides"]["m2"]
    assert runs[0]["overrides"]["m2"] != runs[1]["overrides"]["m2"]


def test_random_points_are_reproducible_and_within_bounds():
    params = {"rho1": {"low": 0.5, "high": 20.0, "log": True},
              "substeps": {"low": 2, "high": 6, "int": True},
              "noise_variant": {"choices": ["A", "B"]}}
    a = small_spec(grid={}, random={"samples": 40, "seed": 1, "params": params})
    b = small_spec(grid={}, random={"samples": 40, "seed": 1, "params": params})
    c = small_spec(grid={}, random={"samples": 40, "seed": 2, "params": params})
    assert a.points() == b.points()
    assert a.points() != c.points()
    rho1 = np.array([p["rho1"] for p in a.points()])
    assert np.all((rho1 >= 0.5) & (rho1 <= 20.0))
    # Log-uniform: about half the draws below the geometric mean sqrt(0.5 * 20) = 3.16.
    assert 10 <= np.sum(rho1 < math.sqrt(10.0)) <= 30
    subs = {p["substeps"] for p in a.points()}
    assert subs <= {2, 3, 4, 5, 6} and all(isinstance(s, int) for s in subs)
    assert {p["noise_variant"] for p in a.points()} == {"A", "B"}


def test_grid_crossed_with_random_samples():
    spec = small_spec(grid={"eta": [5.0, 20.0]},
                      random={"samples": 3, "seed": 0,
                              "params": {"rho1": {"low": 1.0, "high": 2.0}}})
    points = spec.points()
    assert len(points) == 6 and spec.n_runs == 12
    assert [p["eta"] for p in points] == [5.0] * 3 + [20.0] * 3
    assert [p["rho1"] for p in points[:3]] == [p["rho1"] for p in points[3:]]


def test_hash_follows_the_runs_not_the_labels():
    base = small_spec()
    assert base.hash == small_spec().hash
    renamed = small_spec(sweep={"name": "other", "chunk_size": 7}, plot={"metric": "iae"})
    assert renamed.hash == base.hash
    assert small_spec(grid={"eta": [5.0, 21.0], "K_max": [5.0]}).hash != base.hash
    assert small_spec(monte_carlo={"runs": 2, "seed": 4}).hash != base.hash
    # Integers and floats of the same value are one spec (numbers are stored as floats).
    assert small_spec(grid={"eta": [5, 20], "K_max": [5, 10, 20]}).hash == base.hash


@pytest.mark.parametrize("doc, message", [
    ({"sweeps": {}}, "SweepSpec.document: unknown key 'sweeps'"),
    ({"grid": {"etta": [1.0]}}, "SweepSpec.grid: unknown parameter 'etta'"),
    ({"grid": {"eta": []}}, "SweepSpec.grid.eta must be a non-empty list of values, got []"),
    ({"grid": {"seed": [1, 2]}}, "SweepSpec.grid: 'seed' is not a parameter"),
    ({"fixed": {"eta": 3.0}, "grid": {"eta": [1.0]}},
     "SweepSpec: parameter 'eta' is given in both [fixed] and [grid]"),
    ({"grid": {"m2": [1.0, 1.1]}, "monte_carlo": {"runs": 2}},
     "SweepSpec: parameter 'm2' is given in [grid] and drawn by monte_carlo.draws = "
     "'payload'; remove one of them"),
    ({"sweep": {"case": 4}}, "SweepSpec.sweep.case must be one of 1, 2, 3, got 4"),
    ({"sweep": {"controller": "antm"}}, "did you mean 'antsm'?"),
    ({"random": {"samples": 2, "params": {"rho1": {"low": 2.0, "high": 1.0}}}},
     "SweepSpec.random.params.rho1 must have low <= high, got low = 2, high = 1"),
    ({"monte_carlo": {"draws": ["wind"]}}, "SweepSpec.monte_carlo.draws must be one of"),
    ({"fixed": {"a": 2.5}},
     "SweepSpec: the first run is rejected: ANTSM.a must be in (1, 2), got 2.5"),
])
def test_spec_errors_name_the_fault(doc, message):
    with pytest.raises(ParameterError) as info:
        sweep.SweepSpec.from_dict(doc)
    assert message in str(info.value)


def test_load_spec_reports_missing_and_broken_files(tmp_path):
    with pytest.raises(ParameterError, match="load_spec: no such file: "):
        sweep.load_spec(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[grid\neta = 1")
    with pytest.raises(ParameterError, match="is not valid TOML"):
        sweep.load_spec(bad)


def test_example_spec_loads():
    spec = sweep.load_spec(EXAMPLE)
    assert spec.name == "eta-K_max"
    assert spec.swept == ("eta", "K_max", "rho1")
    assert spec.n_runs == 6 * 5 * 4 * 10


# -- scenario draws -------------------------------------------------------------------------

def test_draws_are_reproducible_within_their_ranges():
    a = sweep.draw_scenarios(200, 7)
    assert a == sweep.draw_scenarios(200, 7)
    assert sweep.draw_scenarios(50, 7) == a[:50]  # draw i does not depend on how many
    assert len({d["seed"] for d in a}) == 200
    amp = np.array([d["disturbance_amplitude"] for d in a])
    phase = np.array([d["disturbance_phase"] for d in a])
    m2 = np.array([d["m2"] for d in a])
    assert amp.min() >= 0.5 and amp.max() <= 1.5 and amp.std() > 0.2
    assert phase.min() >= 0.0 and phase.max() < 2 * math.pi
    assert m2.min() >= 0.8 and m2.max() <= 1.2 and m2.max() - m2.min() > 0.3
    # Dropping a kind of draw leaves the other kinds' values as they were.
    only = sweep.draw_scenarios(200, 7, draws=("payload",))
    assert [d["m2"] for d in only] == m2.tolist()
    assert all(d["seed"] == 7 and set(d) == {"seed", "m2"} for d in only)


# -- the runner -----------------------------------------------------------------------------

def test_draws_are_those_of_paper_monte_carlo():
    mc = paper.monte_carlo(1, "antsm", 6, seed=4, duration=0.2, eta=30.0)
    draws = sweep.draw_scenarios(6, 4)
    for key in ("disturbance_amplitude", "disturbance_phase", "m2", "seed"):
        assert [d[key] for d in draws] == np.asarray(mc[key]).tolist()
    specs = []
    for i, d in enumerate(draws):
        d = dict(d)
        seed = d.pop("seed")
        specs.append({"run": i, "case": 1, "controller": "antsm", "seed": seed,
                      "overrides": {"duration": 0.2, "eta": 30.0, **d}})
    rows = runner.run_chunk(specs)
    for key in runner._summary_keys():
        got = np.array([[r[f"{key}_j1"], r[f"{key}_j2"]] for r in rows])
        assert got.view(np.uint64).tolist() == np.asarray(mc[key]).view(np.uint64).tolist()


def test_runner_row_holds_the_runs_metrics_flattened_per_joint():
    spec = {"run": 4, "point": 2, "mc": 0, "case": 1, "controller": "cntsm", "seed": 5,
            "overrides": {"duration": 0.3, "rho1": 3.0, "m2": 1.1}}
    (row,) = runner.run_chunk([spec])
    summary = paper.run(1, "cntsm", duration=0.3, rho1=3.0, m2=1.1, seed=5).metrics()
    assert row["status"] == "ok" and row["message"] == ""
    assert (row["run"], row["point"], row["mc"], row["seed"]) == (4, 2, 0, 5)
    assert (row["rho1"], row["m2"], row["duration"]) == (3.0, 1.1, 0.3)
    assert set(sweep.metric_columns()) <= set(row)
    for key in ("rmse", "iae", "tau_total_variation", "tde_error_rms"):
        assert [row[f"{key}_j1"], row[f"{key}_j2"]] == summary[key]
    # The run is shorter than 1 s: that metric is undefined, stored as NaN.
    assert math.isnan(row["rmse_after_1s_j1"])
    assert math.isnan(row["K_hat_mean_j1"])  # CNTSM has no adaptive gain


MIXED = [
    (1, "antsm", {"measurement_delay": 2}), (1, "tdc", {"actuation_delay": 3}),
    (1, "antsm", {}), (1, "antsm", {"eta": 50.0, "m2": 1.2, "disturbance_phase": 1.0}),
    (1, "cntsm", {"rho1": 3.0}), (1, "ntsm", {"rho2": 4.0}), (1, "tdc", {"kp": 50.0}),
    (1, "computed-torque", {"kd": 10.0}), (2, "antsm", {}), (2, "antsm", {"noise_variant": "B"}),
    (2, "cntsm", {"noise_sigma": 1e-3}), (3, "antsm", {"K_max": 20.0}),
    (1, "antsm", {"payload": 0.5, "payload_time": 0.1}), (1, "antsm", {"velocity": "measured"}),
    (1, "antsm", {"L": 2e-3}), (1, "antsm", {"switching": "sign"}),
    (1, "antsm", {"adaptive": False, "K0": 5.0}), (1, "cntsm", {"M_bar": 2.0}),
    (1, "antsm", {"substeps": 4, "M_bar": [0.05, 0.04]}),
]


def test_runner_rows_equal_paper_run_bit_for_bit():
    specs = [{"run": i, "case": c, "controller": name, "seed": 7 + i,
              "overrides": {"duration": 0.3, **o}} for i, (c, name, o) in enumerate(MIXED)]
    rows = runner.run_chunk(specs)
    assert [r["run"] for r in rows] == list(range(len(MIXED)))
    for spec, row in zip(specs, rows, strict=True):
        res = paper.run(spec["case"], spec["controller"], seed=spec["seed"], **spec["overrides"])
        assert (row["status"], row["message"]) == (res.status, res.message)
        if res.status != "ok":
            continue
        summary = res.metrics()
        for key in runner._summary_keys():
            got = np.array([row[f"{key}_j1"], row[f"{key}_j2"]])
            want = np.array([np.nan if x is None else x for x in summary[key]])
            assert got.view(np.uint64).tolist() == want.view(np.uint64).tolist(), key
    assert rows[-2]["status"] == "diverged"
    # Each row depends on its own spec only, not on the company it ran in.
    alone = [runner.run_chunk([spec])[0] for spec in specs[:3]]
    assert [r["rmse_j1"] for r in alone] == [r["rmse_j1"] for r in rows[:3]]


def test_runner_marks_diverged_and_invalid_runs():
    diverged, invalid = runner.run_chunk([
        {"case": 1, "controller": "cntsm", "seed": 0, "overrides": {"M_bar": 2.0,
                                                                   "duration": 0.2}},
        {"case": 1, "controller": "antsm", "seed": 0, "overrides": {"K_min": 5.0,
                                                                   "K_max": 1.0}},
    ])
    assert diverged["status"] == "diverged" and "velocity exceeds" in diverged["message"]
    assert invalid["status"] == "invalid"
    assert invalid["message"].startswith("ANTSM.K_min must be <= K_max")
    for row in (diverged, invalid):
        assert all(math.isnan(row[c]) for c in sweep.metric_columns())


def test_combined_metric_merges_joints_by_kind():
    row = {"rmse_j1": 3.0, "rmse_j2": 4.0, "max_abs_error_j1": 1.0, "max_abs_error_j2": 2.0,
           "iae_j1": 1.5, "iae_j2": 2.5, "K_hat_mean_j1": 2.0, "K_hat_mean_j2": 4.0}
    assert sweep.combined_metric(row, "rmse") == pytest.approx(math.sqrt(12.5))
    assert sweep.combined_metric(row, "max_abs_error") == 2.0
    assert sweep.combined_metric(row, "iae") == 4.0
    assert sweep.combined_metric(row, "K_hat_mean") == 3.0
    assert sweep.combined_metric(row, "iae_j2") == 2.5
    table = {"rmse_j1": np.array([3.0, 0.0]), "rmse_j2": np.array([4.0, 1.0])}
    np.testing.assert_allclose(sweep.combined_metric(table, "rmse"),
                               [math.sqrt(12.5), math.sqrt(0.5)])
    with pytest.raises(ParameterError, match="combined_metric.metric must be one of"):
        sweep.combined_metric(row, "rmse_j9")


def test_metric_columns_follow_the_summary():
    keys = [k for k, val in metrics.summary(paper.run(1, "antsm", duration=0.05)).items()
            if isinstance(val, list)]
    assert sweep.metric_columns() == tuple(f"{k}_j{j}" for k in keys for j in (1, 2))


# -- storing, resuming ----------------------------------------------------------------------

def test_sweep_writes_one_row_per_run_and_a_rerun_does_nothing(tmp_path):
    spec = small_spec()
    report = sweep.run_sweep(spec, tmp_path)
    assert (report.n_runs, report.n_chunks, report.runs_run) == (12, 3, 12)
    files = sorted((tmp_path / "runs").glob("*.parquet"))
    assert [f.name for f in files] == [f"chunk-00000{i}.parquet" for i in range(3)]
    table = sweep.read_results(tmp_path)
    assert table.column("run").to_pylist() == list(range(12))
    assert table.column("status").to_pylist() == ["ok"] * 12
    direct = runner.run_chunk(spec.runs())
    assert bits(table) == bits(type(table).from_pylist(direct, schema=table.schema))
    stamps = [f.stat().st_mtime_ns for f in files]
    again = sweep.run_sweep(spec, tmp_path)
    assert (again.chunks_skipped, again.chunks_run, again.runs_run) == (3, 0, 0)
    assert [f.stat().st_mtime_ns for f in files] == stamps


def test_interrupted_sweep_of_2000_runs_resumes_without_loss_or_duplicates(tmp_path):
    doc = {"sweep": {"name": "big", "chunk_size": 100}, "fixed": {"duration": 0.05},
           "grid": {"eta": [2.0, 5.0, 10.0, 20.0, 50.0],
                    "rho1": [0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0]},
           "monte_carlo": {"runs": 50, "seed": 11}}
    spec = sweep.SweepSpec.from_dict(doc)
    assert spec.n_runs == 2000

    class Stop(Exception):
        pass

    def stop_after_seven(chunk, rows):
        if len(list((tmp_path / "runs").glob("*.parquet"))) == 7:
            raise Stop

    with pytest.raises(Stop):
        sweep.run_sweep(spec, tmp_path, on_chunk=stop_after_seven)
    assert sweep.read_results(tmp_path).num_rows == 700
    resumed = sweep.run_sweep(spec, tmp_path)
    assert (resumed.chunks_skipped, resumed.runs_run) == (7, 1300)
    table = sweep.read_results(tmp_path)
    assert table.num_rows == 2000
    assert table.column("run").to_pylist() == list(range(2000))
    pairs = set(zip(table.column("point").to_pylist(), table.column("mc").to_pylist(),
                    strict=True))
    assert len(pairs) == 2000
    # Rows from before and after the interruption are those of the runner, bit for bit.
    picks = [0, 699, 700, 1999]
    direct = runner.run_chunk([spec.runs(r, r + 1)[0] for r in picks])
    expect = type(table).from_pylist(direct, schema=table.schema)
    assert bits(table.take(picks)) == bits(expect)


def test_killed_sweep_process_resumes(tmp_path):
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(textwrap.dedent("""
        [sweep]
        name = "killed"
        chunk_size = 10
        [fixed]
        duration = 0.5
        [grid]
        eta = [1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0, 256.0, 512.0]
        [monte_carlo]
        runs = 30
    """))
    out = tmp_path / "out"
    code = ("import sys; from tdcontrol.cli import main; "
            f"sys.exit(main(['sweep', {str(spec_file)!r}, '--out', {str(out)!r}, '--no-plots', "
            "'--no-progress']))")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while len(list((out / "runs").glob("*.parquet"))) < 3:
            assert proc.poll() is None, "the sweep ended before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    done = len(list((out / "runs").glob("*.parquet")))
    assert 3 <= done < 30
    report = sweep.run_sweep(sweep.load_spec(spec_file), out)
    assert report.chunks_skipped == done and report.runs_run == 300 - 10 * done
    table = sweep.read_results(out)
    assert table.column("run").to_pylist() == list(range(300))
    assert not list((out / "runs").glob(".*"))


def test_resume_refuses_another_spec_or_chunk_size(tmp_path):
    sweep.run_sweep(small_spec(), tmp_path)
    other = small_spec(grid={"eta": [5.0, 21.0], "K_max": [5.0]})
    with pytest.raises(ParameterError) as info:
        sweep.run_sweep(other, tmp_path)
    assert str(info.value) == (
        f"run_sweep: {tmp_path} holds a different sweep (spec hash {small_spec().hash[:12]}, "
        f"this spec {other.hash[:12]}); choose another output directory or delete it")
    with pytest.raises(ParameterError) as info:
        sweep.run_sweep(small_spec(), tmp_path, chunk_size=4)
    assert str(info.value) == (f"run_sweep.chunk_size must be 5 to resume the sweep in "
                               f"{tmp_path} (its chunks hold 5 runs), got 4")


def test_leftover_temporary_file_is_discarded(tmp_path):
    spec = small_spec()
    (tmp_path / "runs").mkdir(parents=True)
    # What a process killed while writing chunk 1 leaves behind.
    (tmp_path / "runs" / ".chunk-000001.parquet.x1y2.tmp").write_bytes(b"PAR1 half")
    sweep.run_sweep(spec, tmp_path)
    assert not list((tmp_path / "runs").glob(".*"))
    assert sweep.read_results(tmp_path).num_rows == 12


def test_progress_bar_reports_rate_and_time_left(tmp_path):
    stream = io.StringIO()
    sweep.run_sweep(small_spec(), tmp_path, progress=True, stream=stream)
    text = stream.getvalue()
    assert " 12/12 " in text and "runs/s" in text and "left" in text


def test_plots_against_each_parameter_and_over_pairs(tmp_path):
    sweep.run_sweep(small_spec(), tmp_path)
    paths = sweep.plot_sweep(tmp_path)
    names = sorted(p.name for p in paths)
    assert names == sorted(["rmse-vs-eta.png", "rmse-vs-K_max.png", "rmse-eta-K_max.png",
                            "rmse-vs-disturbance_amplitude.png",
                            "rmse-vs-disturbance_phase.png", "rmse-vs-m2.png"])
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_missing_pyarrow_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    with pytest.raises(MissingDependency, match=r"pip install 'tdcontrol\[scale\]'"):
        sweep.run_sweep(small_spec(), tmp_path)


# -- the command line -----------------------------------------------------------------------

def test_cli_runs_a_sweep(tmp_path, capsys):
    spec_file = tmp_path / "s.toml"
    spec_file.write_text('[sweep]\nname = "cli"\n[fixed]\nduration = 0.1\n'
                         '[grid]\nrho1 = [1.0, 2.0, 4.0]\n')
    assert cli.main(["sweep", str(spec_file), "--out", str(tmp_path / "o"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "sweep cli: 3 runs in 1 chunks (0 already done); ran 3 runs" in out
    assert sweep.read_results(tmp_path / "o").num_rows == 3
    assert (tmp_path / "o" / "plots" / "rmse-vs-rho1.png").is_file()


@pytest.mark.parametrize("argv, message", [
    (["missing.toml"], "tdcontrol: error: load_spec: no such file: missing.toml"),
    ([], "tdcontrol: error: the following arguments are required: SPEC.toml "
         "(see 'tdcontrol sweep --help')"),
    (["x.toml", "--chunk-size", "many"],
     "tdcontrol: error: argument --chunk-size: must be a whole number >= 1, got 'many' "
     "(see 'tdcontrol sweep --help')"),
    (["x.toml", "--chunk-size", "0"],
     "tdcontrol: error: argument --chunk-size: must be a whole number >= 1, got '0' "
     "(see 'tdcontrol sweep --help')"),
    (["x.toml", "--dask-local", "2", "--scheduler", "tcp://h:1"],
     "tdcontrol: error: argument --scheduler: not allowed with argument --dask-local "
     "(see 'tdcontrol sweep --help')"),
])
def test_cli_bad_input_is_one_line_and_status_2(argv, message, capsys, tmp_path,
                                                  monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["sweep", *argv]) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == [message]


def test_cli_help_says_what_it_does(capsys):
    assert cli.main(["sweep", "--help"]) == 0
    text = capsys.readouterr().out
    assert "resumes" in text and "Parquet" in text and "default" in text


def test_no_dask_import_in_process():
    code = ("import sys; from tdcontrol.studies import sweep; "
            "spec = sweep.SweepSpec.from_dict({'fixed': {'duration': 0.02}}); "
            "from tdcontrol.studies import runner; runner.run_chunk(spec.runs()); "
            "print('dask' in sys.modules, 'distributed' in sys.modules)")
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True)
    assert res.stdout.split() == ["False", "False"]


def test_resume_under_another_version_warns(tmp_path):
    import json

    sweep.run_sweep(small_spec(), tmp_path)
    manifest = tmp_path / "sweep.json"
    meta = json.loads(manifest.read_text())
    meta["tdcontrol_version"] = "0.0.1"
    manifest.write_text(json.dumps(meta))
    with pytest.warns(UserWarning, match="started with tdcontrol 0.0.1, under tdcontrol "):
        report = sweep.run_sweep(small_spec(), tmp_path)
    assert report.runs_run == 0


def test_cli_bad_scheduler_address(tmp_path, capsys):
    spec_file = tmp_path / "s.toml"
    spec_file.write_text("[fixed]\nduration = 0.05\n")
    out = tmp_path / "o"
    argv = ["sweep", str(spec_file), "--out", str(out), "--scheduler", "localhost:8786"]
    assert cli.main(argv) == 2
    assert capsys.readouterr().err.splitlines() == [
        "tdcontrol: error: map_chunks.scheduler must be an address such as 'tcp://HOST:PORT', "
        "got 'localhost:8786'"]
    assert not out.exists()
