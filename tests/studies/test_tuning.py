"""Tuning: the scan rules, the Remark 1 procedure step by step, Optuna studies, the CLI."""

from __future__ import annotations

import csv
import math
import sys

import numpy as np
import pytest

from tdcontrol import cli
from tdcontrol.cases import paper
from tdcontrol.cases import run_files as config
from tdcontrol.errors import MissingDependency, ParameterError
from tdcontrol.studies import runner, sweep, tuning

pytestmark = pytest.mark.scale

INF = math.inf


# -- scan rules -----------------------------------------------------------------------------

@pytest.mark.parametrize("objective, degrade, expected", [
    ([5.0, 4.0, 3.0, 3.2, 3.4, 2.0], 0.1, (2, 5)),   # 3.4 > 1.1 * 3: stop, 2.0 never seen
    ([5.0, 4.0, 3.0, 3.2, 3.29, 2.0], 0.1, (5, 6)),  # within 10 % all the way: best is last
    ([INF, INF, 5.0, 4.0], 0.1, (3, 4)),              # leading failures are skipped
    ([3.0, INF, 1.0], 0.1, (0, 2)),                   # a failure after a finished run stops
    ([1.0, 1.0, 1.0], 0.0, (0, 3)),                   # ties keep the first
])
def test_scan_best(objective, degrade, expected):
    assert tuning.scan_best(objective, degrade) == expected


def test_scan_best_skips_and_stops_at_chattering_values():
    obj = [1.0, 5.0, 4.0, 3.0, 2.0]
    calm = [False, True, True, False, True]
    assert tuning.scan_best(obj, 0.1, calm) == (2, 4)


@pytest.mark.parametrize("objective, expected", [
    ([1.0, 1.05, 1.08, 1.2, 1.0], (2, 4)),  # 1.2 > 1.1 * 1.0: keep the value before it
    ([1.0, 0.9, 0.95, 0.98], (3, 4)),       # never degrades: the lowest value of the grid
    ([1.0, INF, 0.5], (0, 2)),
])
def test_scan_lowest(objective, expected):
    assert tuning.scan_lowest(objective, 0.1) == expected


@pytest.mark.parametrize("tv, reference, expected", [
    ([10.0, 12.0, 19.0, 25.0, 30.0], 10.0, (2, 4)),
    ([10.0, 12.0, 19.0, 25.0, 30.0], None, (2, 4)),   # reference: the first value
    ([10.0, 12.0, 14.0], 10.0, (2, 3)),
    ([10.0, INF, 11.0], 10.0, (0, 2)),
    ([30.0, 40.0], 10.0, (0, 1)),                      # the first already chatters
])
def test_scan_chatter(tv, reference, expected):
    assert tuning.scan_chatter(tv, 2.0, reference) == expected


def test_scan_without_any_finished_run_raises():
    with pytest.raises(ParameterError) as info:
        tuning.scan_best([INF, INF])
    assert str(info.value) == ("scan_best: no value of the sweep gave a finished run without "
                               "chattering; widen or move the grid")


def test_objectives_of_a_row():
    row = {"status": "ok", "rmse_j1": 3.0, "rmse_j2": 4.0, "tau_total_variation_j1": 10.0,
           "tau_total_variation_j2": 5.0}
    assert tuning.objective_value(row) == pytest.approx(math.sqrt(12.5))
    assert tuning.chatter_value(row) == 15.0
    assert tuning.objective_value({**row, "status": "diverged"}) == INF
    assert tuning.chatter_value({**row, "status": "invalid"}) == INF


def test_zero_adaptive_gain_is_controller_2():
    # Why steps 1-3 run CNTSM: ANTSM with K_hat frozen at (almost) zero is the same law.
    antsm = paper.run(1, "antsm", duration=0.5, K_min=1e-12, K_max=1e-12, adaptive=False)
    cntsm = paper.run(1, "cntsm", duration=0.5)
    np.testing.assert_allclose(antsm.tau, cntsm.tau, rtol=0, atol=1e-9)
    assert np.abs(cntsm.tau).max() > 1.0


# -- Remark 1 -------------------------------------------------------------------------------

SMALL_GRIDS = {"M_bar": [0.02, 0.05, 0.1, 2.0], "k": [2.0, 1.0, 0.5], "a": [1.01, 1.3, 1.6],
               "rho1": [1.0, 5.0], "rho2": [1.0, 5.0], "K_max": [1.0, 5.0, 20.0],
               "K_min": [1.0, 0.5, 0.2], "eta": [5.0, 50.0], "Delta": [1e-3, 1e-2]}


@pytest.fixture(scope="module")
def small_remark1(tmp_path_factory):
    out = tmp_path_factory.mktemp("remark1")
    lines = []
    res = tuning.remark1(1, grids=SMALL_GRIDS, out=out, log=lines.append)
    return res, out, lines


def test_remark1_runs_the_six_steps_in_order(small_remark1):
    res, _, lines = small_remark1
    assert [(s.step, s.parameter) for s in res.steps] == [
        (1, "M_bar"), (2, "k"), (2, "a"), (3, "rho1"), (3, "rho2"), (4, "K_max"),
        (5, "K_min"), (6, "eta"), (6, "Delta")]
    assert [s.rule for s in res.steps] == ["best"] * 5 + ["chatter", "lowest", "best", "best"]
    assert len(lines) == 10 and lines[0].startswith("step 1: M_bar = ")
    assert res.n_runs == sum(len(v) for v in SMALL_GRIDS.values()) + 2


def test_remark1_holds_what_each_step_prescribes(small_remark1):
    res, _, _ = small_remark1
    s = {(st.step, st.parameter): st for st in res.steps}
    first = s[1, "M_bar"]
    for row, x in zip(first.rows, first.values, strict=True):
        assert row["controller"] == "cntsm"
        assert (row["k"], row["a"], row["rho1"], row["rho2"], row["M_bar"]) == (1.0, 1.01, 1.0,
                                                                                1.0, x)
    for row in s[2, "k"].rows:
        assert row["M_bar"] == first.chosen and row["a"] == 1.01
    for row in s[3, "rho2"].rows:
        assert row["rho1"] == s[3, "rho1"].chosen and row["a"] == s[2, "a"].chosen
    for row, x in zip(s[4, "K_max"].rows, s[4, "K_max"].values, strict=True):
        assert row["controller"] == "antsm" and row["adaptive"] is False
        assert row["K0"] == row["K_min"] == row["K_max"] == x
    K_max = s[4, "K_max"].chosen
    for row, x in zip(s[5, "K_min"].rows, s[5, "K_min"].values, strict=True):
        assert row["adaptive"] is False and row["K0"] == row["K_min"] == x
        assert row["K_max"] == K_max
    assert s[5, "K_min"].values == tuple(K_max * f for f in SMALL_GRIDS["K_min"])
    for row in s[6, "eta"].rows:
        assert "adaptive" not in row and "K0" not in row  # adapting, from K_hat(0) = K_min
        assert row["K_min"] == s[5, "K_min"].chosen and row["Delta"] == 0.002
    for row in s[6, "Delta"].rows:
        assert row["eta"] == s[6, "eta"].chosen


def test_remark1_choices_follow_the_rules(small_remark1):
    res, _, _ = small_remark1
    ref = res.steps[0].chatter[0]
    assert all(st.chatter_reference == ref for st in res.steps)
    for st in res.steps:
        if st.rule == "chatter":
            expect = tuning.scan_chatter(st.chatter, 2.0, ref)
        else:
            calm = [x <= 2.0 * ref for x in st.chatter]
            expect = {"best": tuning.scan_best, "lowest": tuning.scan_lowest}[st.rule](
                st.objective, 0.1, calm)
        assert (st.chosen_index, st.scanned) == expect
        assert st.chosen == st.values[st.chosen_index]
    # M_bar = 2 diverges: it must be where step 1 stopped, not chosen.
    assert res.steps[0].rows[3]["status"] == "diverged"
    assert res.steps[0].chosen != 2.0


def test_remark1_final_parameters_and_their_objective(small_remark1):
    res, _, _ = small_remark1
    s = {(st.step, st.parameter): st.chosen for st in res.steps}
    assert res.params == {
        "k": s[2, "k"], "a": s[2, "a"], "rho1": s[3, "rho1"], "rho2": s[3, "rho2"],
        "beta": 0.5, "eta": s[6, "eta"], "Delta": s[6, "Delta"], "K_min": s[5, "K_min"],
        "K_max": s[4, "K_max"], "phi": 0.05, "M_bar": s[1, "M_bar"], "L": 1e-3}
    direct = paper.run(1, "antsm", **res.params)
    assert res.final_value == tuning.objective_value({"status": "ok", **{
        f"rmse_j{j + 1}": val for j, val in enumerate(direct.metrics()["rmse"])}})
    assert res.paper_value == tuning.objective_value(
        runner.run_chunk([{"case": 1, "controller": "antsm", "seed": 0, "overrides": {}}])[0])
    assert res.final_value < res.paper_value


def test_remark1_writes_tables_plots_and_a_run_file(small_remark1):
    res, out, _ = small_remark1
    for i, st in enumerate(res.steps, start=1):
        with open(out / f"{i:02d}_{st.label}.csv") as fh:
            rows = list(csv.DictReader(fh))
        assert [float(r["value"]) for r in rows] == list(st.values)
        assert [r["chosen"] for r in rows].count("True") == 1
        assert (out / f"{i:02d}_{st.label}.png").read_bytes()[:4] == b"\x89PNG"
    with open(out / "steps.csv") as fh:
        summary = list(csv.DictReader(fh))
    assert [float(r["chosen"]) for r in summary] == [st.chosen for st in res.steps]
    cfg = config.from_file(out / "remark1.toml")
    assert cfg.case == 1 and cfg.controller.name == "antsm"
    assert cfg.controller.k.tolist() == [res.params["k"]] * 2
    assert cfg.controller.K_max.tolist() == [res.params["K_max"]] * 2
    assert cfg.controller.M_bar[0, 0] == res.params["M_bar"]
    assert (out / "remark1.toml").read_text().startswith("# ANTSM parameters tuned by the "
                                                         "Remark 1 procedure on case 1")


def test_remark1_rejects_bad_settings():
    with pytest.raises(ParameterError, match=r"remark1.grids: unknown parameter 'kk'"):
        tuning.remark1(grids={"kk": [1.0]})
    with pytest.raises(ParameterError, match=r"remark1.a_start must be in \(1, 2\), got 1"):
        tuning.remark1(a_start=1.0)
    with pytest.raises(ParameterError, match=r"remark1.chatter must be > 1, got 0.5"):
        tuning.remark1(chatter=0.5)


# -- Optuna ---------------------------------------------------------------------------------

optuna = pytest.importorskip("optuna")


def test_robust_objective():
    rows = [{"status": "ok", "rmse_j1": x, "rmse_j2": x, "tau_total_variation_j1": 1.0,
             "tau_total_variation_j2": 2.0} for x in (1.0, 2.0, 3.0)]
    r = tuning.robust_objective(rows, kappa=2.0)
    assert r["mean"] == pytest.approx(2.0)
    assert r["std"] == pytest.approx(math.sqrt(2.0 / 3.0))
    assert r["J"] == pytest.approx(2.0 + 2.0 * math.sqrt(2.0 / 3.0))
    assert r["tv_mean"] == 3.0 and r["n_failed"] == 0
    failed = tuning.robust_objective(rows + [{"status": "diverged"}])
    assert failed["J"] == INF and failed["n_failed"] == 1


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("optuna")
    res = tuning.optimize(1, trials=4, mc_runs=2, duration=0.3, out=out, seed=1)
    return res, out


def test_optuna_first_trial_is_the_paper_and_is_scored_robustly(study):
    res, out = study
    assert res.n_trials == 4
    loaded = optuna.load_study(study_name=res.study_name, storage=res.storage)
    first = loaded.trials[0]
    assert first.params == {"k": 1.0, "a": 1.2, "rho1": 2.0, "rho2": 2.0, "beta": 0.5,
                            "eta": 20.0, "Delta": 0.002, "K_min": 2.0, "K_extra": 8.0,
                            "phi": 0.05, "M_bar": 0.05}
    specs = []
    for draw in sweep.draw_scenarios(2, 0):
        draw = dict(draw)
        seed = draw.pop("seed")
        specs.append({"case": 1, "controller": "antsm", "seed": seed,
                      "overrides": {"duration": 0.3, **paper.PAPER_GAINS, **draw}})
    expect = tuning.robust_objective(runner.run_chunk(specs), 1.0)
    assert first.value == expect["J"] == res.start[0]
    assert res.best[0] <= res.start[0]
    for t in loaded.trials:
        assert t.params["K_min"] <= t.params["K_min"] + t.params["K_extra"]
    cfg = config.from_file(out / "optuna.toml")
    assert cfg.controller.K_max.tolist() == [res.best_params["K_max"]] * 2
    assert (out / "history.png").read_bytes()[:4] == b"\x89PNG"
    with open(out / "trials.csv") as fh:
        assert len(list(csv.DictReader(fh))) == 4


def test_optuna_rerun_continues_the_study(study):
    res, out = study
    again = tuning.optimize(1, trials=2, mc_runs=2, duration=0.3, out=out, seed=1)
    assert again.n_trials == 6 and again.start == res.start
    loaded = optuna.load_study(study_name=res.study_name, storage=res.storage)
    paper_like = [t for t in loaded.trials if t.params["k"] == 1.0 and t.params["a"] == 1.2]
    assert len(paper_like) == 1  # the starting point is enqueued once, not per run
    with pytest.raises(ParameterError) as info:
        tuning.optimize(1, trials=1, mc_runs=3, duration=0.3, out=out)
    assert "was made with other settings (mc_runs: 2)" in str(info.value)


@pytest.mark.parametrize(("controller", "start"), [
    ("pid", {"Kp": 300.0, "Ki": 1000.0, "Kd": 30.0}),
    ("tde-sta", {"lam": 10.0, "k1": 2.121320343559643, "k2": 2.2, "M_bar": 0.05}),
])
def test_optuna_tunes_the_model_free_baselines_from_their_defaults(tmp_path, controller,
                                                                    start):
    """The baselines are tuned like the paper's laws: the first trial is their default gains
    (docs/baselines.md), the best ones go to a run file that runs."""
    res = tuning.optimize(1, controller=controller, trials=3, mc_runs=1, duration=0.3,
                          out=tmp_path, seed=2)
    loaded = optuna.load_study(study_name=res.study_name, storage=res.storage)
    assert loaded.trials[0].params == pytest.approx(start, rel=1e-12)
    assert set(res.best_params) == set(start)
    cfg = config.from_file(tmp_path / "optuna.toml")
    assert cfg.controller.name == controller
    assert res.best[0] <= res.start[0]
    assert tuning.start_label(1, controller) == "default gains"
    assert "(default gains " in (tmp_path / "optuna.toml").read_text()
    # No task-space form: the task-space scenario refuses them by name (nothing is run).
    with pytest.raises(ParameterError, match=r"optimize\(case='panda-circle'\).controller "
                                             r"must be one of 'antsm', 'cntsm', 'ntsm', 'tdc'"):
        tuning.optimize("panda-circle", controller=controller, trials=1, out=tmp_path)


def _centre(lo: float, hi: float, log_scale: bool) -> float:
    return math.sqrt(lo * hi) if log_scale else 0.5 * (lo + hi)


@pytest.mark.parametrize("case", ["panda-payload", "ur5-tracking"])
def test_tde_sta_on_a_robot_is_searched_around_the_scenarios_gains(case):
    """Its ranges are centred on the scenario's gains (time-scaled: ``lam = 20`` at the
    robots' ``T_s = 0.5``, not the two-link arm's 10), as wide in decades as SEARCH_SPACE's;
    M_bar stays the scenario's."""
    from tdcontrol.cases import scenarios

    gains = scenarios.scenario_gains(case, "tde-sta")
    ranges = tuning.search_space(case, "tde-sta")
    assert set(ranges) == {"lam", "k1", "k2"} and gains["lam"] == 20.0
    for name, (lo, hi, log_scale) in ranges.items():
        assert _centre(lo, hi, log_scale) == pytest.approx(gains[name], rel=1e-12), name
        base_lo, base_hi, _ = tuning.SEARCH_SPACE[name]
        assert hi / lo == pytest.approx(base_hi / base_lo, rel=1e-12)
    assert tuning.gain_scale(case, "tde-sta") == {}
    # A range given is kept as given; the paper's cases keep SEARCH_SPACE.
    assert tuning.search_space(case, "tde-sta", {"lam": (1.0, 50.0, True)})["lam"] == (
        1.0, 50.0, True)
    assert tuning.search_space(1, "tde-sta")["lam"] == tuning.SEARCH_SPACE["lam"]


@pytest.mark.robots
@pytest.mark.parametrize("case", ["panda-payload", "ur5-tracking"])
def test_pid_on_a_robot_is_searched_per_unit_inertia_around_the_scenarios_gains(case):
    """PID's torque gains are searched per unit inertia, centred on the scenario's, and each
    joint's range is that times the joint's inertia (the nominal M_ii at the start of the
    reference): centred on the gains the scenario runs by default, which differ per robot."""
    from tdcontrol import robots
    from tdcontrol.cases import scenarios

    spec = scenarios.info(case)
    inertia = np.diag(robots.load(spec.robot).nominal().mass_matrix(np.array(spec.points[0])))
    unit = scenarios.scenario_gains(case, "pid")
    ranges, scale = tuning.search_space(case, "pid"), tuning.gain_scale(case, "pid")
    assert set(ranges) == set(scale) == {"Kp", "Ki", "Kd"}
    for name, (lo, hi, log_scale) in ranges.items():
        np.testing.assert_allclose(scale[name], inertia, rtol=1e-12)
        centre = _centre(lo, hi, log_scale) * scale[name]  # per joint [N m/rad], ...
        np.testing.assert_allclose(centre, unit[name] * inertia, rtol=1e-12)
        assert lo * scale[name].min() < unit[name] * inertia.min()  # every joint's default
        assert hi * scale[name].max() > unit[name] * inertia.max()  # lies inside


def _draw_rows(case, controller, params, mc, duration):
    """The runner's rows of ``robots.run`` over the Monte Carlo draws of a tuning."""
    from tdcontrol import robots

    rows = []
    for draw in sweep.draw_scenarios(mc, 0, draws=sweep._case_draws(case)):
        draw = dict(draw)
        seed = draw.pop("seed")
        metrics = robots.run(case, controller, duration=duration, seed=seed, **draw,
                             **params).metrics()
        rows.append({"status": "ok", **{f"{key}_j{j + 1}": float(x)
                                        for key in ("rmse", "tau_total_variation")
                                        for j, x in enumerate(metrics[key])}})
    return rows


@pytest.mark.robots
def test_pid_tuned_on_a_robot_starts_at_its_defaults_and_reports_gains_that_rerun(tmp_path):
    """The first trial's runs are the scenario's default runs (the same J, bit for bit), and
    the reported per-joint gains, run again with robots.run, give the best trial's J."""
    res = tuning.optimize("ur5-tracking", controller="pid", trials=3, mc_runs=2,
                          duration=0.1, out=tmp_path, seed=3)
    assert res.study_name == "ur5-tracking-pid" and res.n_trials == 3
    assert res.start[0] == tuning.robust_objective(
        _draw_rows("ur5-tracking", "pid", {}, 2, 0.1))["J"]
    assert res.best[0] <= res.start[0]
    assert {k: len(v) for k, v in res.best_params.items()} == {"Kp": 6, "Ki": 6, "Kd": 6}
    assert res.best[0] == tuning.robust_objective(
        _draw_rows("ur5-tracking", "pid", res.best_params, 2, 0.1))["J"]
    import json

    best = json.loads((tmp_path / "best.json").read_text())
    assert best["params"] == res.best_params and "(scenario's gains " in best["comment"][1]


def test_optuna_multi_objective_pareto_front(tmp_path):
    res = tuning.optimize(1, trials=4, mc_runs=1, duration=0.2, out=tmp_path,
                          multi_objective=True, storage=f"sqlite:///{tmp_path / 'mo.db'}")
    assert (tmp_path / "mo.db").is_file() and not (tmp_path / "optuna.db").exists()
    assert len(res.start) == len(res.best) == 2
    loaded = optuna.load_study(study_name="case1-antsm-mo", storage=res.storage)
    front = {t.number for t in loaded.best_trials}
    assert res.best_number in front
    assert (tmp_path / "pareto.png").read_bytes()[:4] == b"\x89PNG"


def test_optuna_tv_ceiling_makes_chattering_trials_infeasible(tmp_path):
    res = tuning.optimize(1, trials=5, mc_runs=1, duration=0.2, out=tmp_path, max_tv=60.0,
                          controller="tdc")
    loaded = optuna.load_study(study_name="case1-tdc", storage=res.storage)
    feasible = [t for t in loaded.trials if t.user_attrs["tv_mean"] <= 60.0]
    if feasible:
        assert res.best_feasible
        assert res.best[0] == min(t.value for t in feasible)
        assert res.best_tv <= 60.0
    else:
        assert not res.best_feasible


def test_optuna_bad_storage_and_missing_package(tmp_path, monkeypatch):
    with pytest.raises(ParameterError, match="optimize: cannot open the Optuna storage"):
        tuning.optimize(trials=1, out=tmp_path, storage="nosuchdb://x/y")
    with pytest.raises(ParameterError, match=r"optimize.storage must be a database URL"):
        tuning.optimize(trials=1, out=tmp_path, storage="optuna.db")
    monkeypatch.setitem(sys.modules, "optuna", None)
    with pytest.raises(MissingDependency, match=r"pip install 'tdcontrol\[scale\]'"):
        tuning.optimize(trials=1, out=tmp_path)


# -- command line ---------------------------------------------------------------------------

def test_cli_remark1(tmp_path, capsys):
    import json

    assert cli.main(["tune", "--procedure", "remark1", "--duration", "3", "--out",
                        str(tmp_path), "--quiet"]) == 0
    assert capsys.readouterr().out == ""  # --quiet: no line per step, no summary
    assert config.from_file(tmp_path / "remark1.toml").controller.name == "antsm"
    assert cli.main(["tune", "--procedure", "remark1", "--duration", "3", "--out",
                        str(tmp_path / "j"), "--json"]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)  # the step lines went to stderr
    assert doc["procedure"] == "remark1" and doc["case"] == 1 and doc["n_runs"] > 0
    assert doc["files"]["remark1.toml"].endswith("remark1.toml")
    assert captured.err.strip()  # the line per step, on standard error


def test_cli_optuna(tmp_path, capsys):
    assert cli.main(["tune", "--procedure", "optuna", "--trials", "2", "--mc-runs", "1",
                        "--duration", "0.2", "--out", str(tmp_path),
                        "--study-name", "cli"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith("trial 0: J = ")
    assert "optuna study 'cli': 2 completed trials" in out


@pytest.mark.parametrize("argv, message", [
    ([], "tdcontrol: error: the following arguments are required: --procedure "
         "(see 'tdcontrol tune --help')"),
    (["--procedure", "optuna", "--trials", "-1"],
     "tdcontrol: error: argument --trials: must be a whole number >= 0, got '-1' "
     "(see 'tdcontrol tune --help')"),
    (["--procedure", "remark1", "--dask-local", "0"],
     "tdcontrol: error: argument --dask-local: must be a whole number >= 1, got '0' "
     "(see 'tdcontrol tune --help')"),
    (["--procedure", "remark1", "--duration", "-3"],
     "tdcontrol: error: argument --duration: must be a finite number > 0, got '-3' "
     "(see 'tdcontrol tune --help')"),
    (["--procedure", "remark1", "--degrade", "-1"],
     "tdcontrol: error: remark1.degrade must be >= 0, got -1"),
])
def test_cli_bad_input_is_one_line_and_status_2(argv, message, capsys, tmp_path,
                                                  monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["tune", *argv]) == 2
    assert capsys.readouterr().err.splitlines() == [message]


@pytest.mark.parametrize("argv, message", [
    (["--procedure", "optuna", "--robot", "panda", "--case", "1"],
     "tdcontrol: error: tune: --case and --robot panda both choose the case: give one "
     "(--robot panda is the case panda-payload) (see 'tdcontrol tune --help')"),
    (["--procedure", "optuna", "--scenario", "payload"],
     "tdcontrol: error: tune: --scenario names a robot scenario: give it with --robot panda, "
     "ur5 or iiwa (or give --case NAME) (see 'tdcontrol tune --help')"),
    (["--procedure", "remark1", "--robot", "ur5"],
     "tdcontrol: error: --procedure remark1 runs on the paper's cases 1, 2, 3 (its grids are "
     "the paper arm's), got --robot ur5; --procedure optuna takes any case"),
    (["--procedure", "optuna", "--robot", "ur5", "--scenario", "payload"],
     "tdcontrol: error: scenario_name('ur5').kind must be one of 'tracking', got 'payload'"),
    (["--procedure", "optuna", "--robot", "panda", "--scenario", "circle", "--controller",
      "pid"],
     "tdcontrol: error: optimize(case='panda-circle').controller must be one of 'antsm', "
     "'cntsm', 'ntsm', 'tdc', got 'pid'"),
])
def test_cli_robot_choices_are_one_line(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["tune", *argv]) == 2
    assert capsys.readouterr().err.splitlines() == [message]


def test_cli_names_a_baselines_start_its_default_gains(tmp_path, capsys):
    assert cli.main(["tune", "--procedure", "optuna", "--controller", "pid", "--trials", "1",
                     "--mc-runs", "1", "--duration", "0.1", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "robust objective: default gains " in out and "paper's parameters" not in out


@pytest.mark.robots
def test_cli_tunes_a_baseline_on_a_robot(tmp_path, capsys):
    import json

    assert cli.main(["tune", "--procedure", "optuna", "--robot", "ur5", "--controller",
                     "tde-sta", "--trials", "1", "--mc-runs", "1", "--duration", "0.05",
                     "--out", str(tmp_path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["study_name"] == "ur5-tracking-tde-sta" and doc["n_trials"] == 1
    best = json.loads((tmp_path / "best.json").read_text())
    assert best["case"] == "ur5-tracking" and set(best["params"]) == {"lam", "k1", "k2"}


def test_cli_bad_choice_is_one_line(capsys):
    assert cli.main(["tune", "--procedure", "grid"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("tdcontrol: error: argument --procedure: invalid choice: 'grid'")


def test_cli_help_says_what_it_does_and_its_defaults(capsys):
    assert cli.main(["tune", "--help"]) == 0
    text = capsys.readouterr().out
    assert "Remark 1" in text and "Optuna" in text
    assert "(default: 0.1)" in text and "(default: 8)" in text
