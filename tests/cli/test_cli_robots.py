"""The command line on robot arms: ``run --robot``, ``reproduce --robots``, ``check-mbar``,
the n-joint figures, and atomic output files."""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

import tdcontrol
from conftest import make_result, pixels, png_size, run_cli
from tdcontrol import Result, TwoLinkArm, _atomic, analysis, plotting
from tdcontrol.studies import documents, report
from tdcontrol.studies import reproduce as study

SHORT = 0.6  # [s] of simulated time per robot run


def no_temporary_files(directory: Path):
    return [p.name for p in Path(directory).rglob("*") if p.name.startswith(".")]


def overall_deg(values):
    return math.degrees(math.sqrt(sum(x * x for x in values) / len(values)))


@pytest.fixture(scope="module")
def engine():
    pytest.importorskip("mujoco")
    from tdcontrol import robots

    try:
        robots.load("panda")
        robots.load("ur5")
    except ImportError as exc:  # MissingDependency: example-robot-data is absent
        pytest.skip(str(exc))


# ------------------------------------------------------------------------------------------
# run --robot


@pytest.fixture(scope="module")
def robot_run(engine, tmp_path_factory):
    out = tmp_path_factory.mktemp("robot-run")
    # The payload comes at 0.4 s so that the short run has both windows.
    status, stdout, stderr = run_cli(["run", "--robot", "panda", "--scenario", "payload",
                                      "--duration", str(SHORT), "--set", "payload_time=0.4",
                                      "--out", str(out)])
    return out, status, stdout, stderr


@pytest.mark.robots
def test_run_robot_exits_0_and_writes_every_artefact(robot_run):
    out, status, stdout, stderr = robot_run
    assert status == 0, stderr
    assert stderr == ""
    for name in ("metrics.json", "metrics.csv", "report.md", "report.html",
                 "panda-payload-antsm-overview.png", "panda-payload-antsm-zoom.png",
                 "results/antsm.npz"):
        assert (out / name).is_file(), name
    assert not (out / "run.toml").exists()  # a robot run is repeated by its command line
    assert no_temporary_files(out) == []
    for token in ("panda-payload", "antsm", "before payload", "after payload"):
        assert token in stdout


@pytest.mark.robots
def test_run_robot_metrics_json_has_the_scenario_schema(robot_run):
    from tdcontrol.cases import scenarios

    out = robot_run[0]
    doc = json.loads((out / "metrics.json").read_text())
    assert set(doc) == {"scenario", "label", "case", "title", "settings", "controllers",
                        "tdcontrol_version"}
    assert doc["scenario"] == doc["label"] == "panda-payload" and doc["case"] is None
    assert doc["tdcontrol_version"] == tdcontrol.__version__
    assert list(doc["controllers"]) == ["antsm"]
    rec = doc["controllers"]["antsm"]
    for key in ("rmse", "max_abs_error", "iae", "rms_torque", "tau_total_variation",
                "tde_error_rms", "K_hat_mean", "K_hat_max", "saturation_fraction"):
        assert isinstance(rec[key], list) and len(rec[key]) == 7, key
    assert list(rec["windows"]) == list(scenarios.WINDOW_NAMES)
    assert doc["settings"]["windows"] == {"before payload": [0.2, 0.4],
                                          "after payload": [0.4, SHORT]}
    assert rec["status"] == "ok" and 0.0 <= min(rec["saturation_fraction"])
    settings = doc["settings"]
    assert settings["overrides"] == {"duration": SHORT, "payload_time": 0.4}
    assert settings["command"].startswith("tdcontrol run --robot panda --scenario payload")
    assert settings["shortened"] is True and settings["full_duration"] == 10.0
    assert len(settings["tde"]["M_bar"]) == 7
    # The document is the metrics of the saved run, recomputed here.
    loaded = Result.load(out / "results" / "antsm.npz")
    again = json.loads(json.dumps(documents.scenario_document({"antsm": loaded},
                                                              "panda-payload")))
    assert doc["controllers"] == again["controllers"]


@pytest.mark.robots
def test_run_robot_saved_result_round_trips_and_matches_a_fresh_run(robot_run):
    from tdcontrol.cases import scenarios

    loaded = Result.load(robot_run[0] / "results" / "antsm.npz")
    fresh = scenarios.run_scenario("panda-payload", "antsm", duration=SHORT, payload_time=0.4)
    assert loaded.status == "ok" and loaded.n == 7
    assert loaded.t[-1] == pytest.approx(SHORT)
    for name in ("t", "q", "tau", "K_hat", "h_hat", "s", "error"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(fresh, name))
    assert loaded.info.scenario["payload_time"] == 0.4


@pytest.mark.robots
def test_run_robot_figures_are_png_images_of_the_documented_size(robot_run):
    out = robot_run[0]
    assert png_size(out / "panda-payload-antsm-overview.png") == pixels(14.0, 1.0 + 1.75 * 7)
    # Three windows: before, at and after the payload.
    assert png_size(out / "panda-payload-antsm-zoom.png") == pixels(0.9 + 3.4 * 3,
                                                                    1.0 + 1.55 * 7)


@pytest.mark.robots
def test_run_robot_csv_and_report(robot_run):

    out = robot_run[0]
    doc = json.loads((out / "metrics.json").read_text())
    lines = (out / "metrics.csv").read_text().splitlines()
    assert lines[0] == ",".join(documents.CSV_COLUMNS)
    assert len(lines) - 1 == len(study.metrics_rows(doc))
    row = next(ln.split(",") for ln in lines[1:]
               if ln.startswith("panda-payload,,,antsm,windows,after payload,4,"))
    assert float(row[7]) == doc["controllers"]["antsm"]["windows"]["after payload"][3]
    md = (out / "report.md").read_text()
    for line in report.blocks_to_markdown(report._rmse_table_blocks(doc)).splitlines():
        if line.startswith("| antsm"):
            assert line in md
    assert doc["settings"]["command"] in md
    assert "(panda-payload-antsm-overview.png)" in md and "M_bar = diag(" in md
    html = (out / "report.html").read_text()
    assert html.count('src="data:image/png;base64,') == 2
    assert "<table>" in html and "before payload" in html


# ------------------------------------------------------------------------------------------
# reproduce --robots


@pytest.fixture(scope="module")
def reproduced(engine, tmp_path_factory):
    out = tmp_path_factory.mktemp("robots") / "results"
    status, stdout, stderr = run_cli(["reproduce", "--robots", "--case", "1", "--duration",
                                      str(SHORT), "--out", str(out), "--no-progress"])
    return out, status, stdout, stderr


@pytest.mark.robots
def test_reproduce_robots_writes_the_scenarios_beside_the_case(reproduced):
    out, status, stdout, stderr = reproduced
    assert status == 0, stderr
    assert stderr == ""
    assert (out / "case1" / "case1-overview.png").is_file()
    for name, n in (("panda-payload", 7), ("ur5-tracking", 6)):
        d = out / name
        assert png_size(d / f"{name}-overview.png") == pixels(14.0, 1.0 + 1.75 * n)
        # The payload comes at 5 s: a 0.6 s run has no payload phase and no zoom figure.
        assert not (d / f"{name}-zoom.png").exists()
        assert sorted(p.stem for p in (d / "results").glob("*.npz")) == sorted(
            study.ROBOT_CONTROLLERS)
        doc = json.loads((d / "metrics.json").read_text())
        assert doc["scenario"] == name and list(doc["controllers"]) == list(
            study.ROBOT_CONTROLLERS)
        assert doc["settings"]["windows"] == {} and doc["settings"]["shortened"] is True
        res = Result.load(d / "results" / "antsm.npz")
        assert res.n == n and res.t[-1] == pytest.approx(SHORT)
        assert name in stdout
    combined = (out / "metrics.csv").read_text()
    assert "\npanda-payload,,,antsm,rmse,,7," in combined
    assert "\nur5-tracking,,A,tdc,rmse,,6," in combined
    assert no_temporary_files(out) == []


@pytest.mark.robots
def test_reproduce_robots_report_names_the_winner_from_the_numbers(reproduced):
    out = reproduced[0]
    md = (out / "report.md").read_text()
    section = md.split("## Robots")[1].split("\n## ")[0]
    for name in ("panda-payload", "ur5-tracking"):
        doc = json.loads((out / name / "metrics.json").read_text())
        rmse = {c: overall_deg(rec["rmse"]) for c, rec in doc["controllers"].items()}
        best = min(rmse, key=rmse.get)
        part = section.split(f"### {name}")[1].split("### ")[0]
        assert f"Over the whole run: **{best}** has the smallest RMSE over all joints, " \
               f"{rmse[best]:.4g} deg" in part
        assert "after the end of this run" in part or name == "ur5-tracking"
        assert f"({name}/{name}-overview.png)" in part
    html = (out / "report.html").read_text()
    assert html.count('src="data:image/png;base64,') == len(list(out.rglob("*.png")))


@pytest.mark.slow
def test_reproduce_without_robots_has_no_robot_section(tmp_path):
    out = tmp_path / "plain"
    status, _, stderr = run_cli(["reproduce", "--case", "1", "--duration", "0.2",
                                 "--controllers", "antsm", "--out", str(out), "--no-progress"])
    assert status == 0, stderr
    assert "## Robots" not in (out / "report.md").read_text()
    assert sorted(p.name for p in out.iterdir()) == ["case1", "claims.json", "metrics.csv",
                                                     "report.html", "report.md"]


def test_reproduce_robots_without_mujoco_is_one_line_naming_the_extra(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # "import mujoco" now fails
    out = tmp_path / "never"
    status, stdout, stderr = run_cli(["reproduce", "--robots", "--case", "1", "--duration",
                                      "0.1", "--out", str(out)])
    assert status == 2
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("tdcontrol: error: reproduce --robots: ")
    assert "pip install 'tdcontrol[robots]'" in lines[0]
    assert not out.exists()  # checked before the paper's cases ran


@pytest.mark.parametrize("argv", [["run", "--robot", "panda", "--duration", "0.1"],
                                  ["check-mbar", "--robot", "ur5"]])
def test_robot_commands_without_mujoco_are_one_line_naming_the_extra(monkeypatch, tmp_path,
                                                                    argv):
    monkeypatch.setitem(sys.modules, "mujoco", None)
    monkeypatch.chdir(tmp_path)
    status, _, stderr = run_cli(argv)
    assert status == 2
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("tdcontrol: error: ")
    assert "pip install 'tdcontrol[robots]'" in lines[0]
    # Two-link needs no engine.
    assert run_cli(["check-mbar", "--robot", "two-link", "--samples", "20"])[0] == 0


# ------------------------------------------------------------------------------------------
# the controller ranking


def winners_document():
    deg = math.radians
    rec = {
        # antsm wins before the payload, tdc after; cntsm has no value after it (diverged).
        "antsm": {"rmse": [deg(0.02), deg(0.02)], "rmse_after_1s": [deg(0.01), deg(0.01)],
                  "windows": {"before payload": [deg(0.01), deg(0.01)],
                              "after payload": [deg(0.05), deg(0.03)]}},
        "tdc": {"rmse": [deg(0.03), deg(0.01)], "rmse_after_1s": [None, None],
                "windows": {"before payload": [deg(0.02), deg(0.02)],
                            "after payload": [deg(0.01), deg(0.04)]}},
        "cntsm": {"rmse": [None, None], "rmse_after_1s": [None, None],
                  "windows": {"before payload": [deg(0.04), deg(0.005)]}},
    }
    return {"controllers": rec,
            "settings": {"windows": {"before payload": [1.0, 5.0],
                                     "after payload": [5.0, 10.0]}}}


def test_scenario_winners_ranks_by_the_rms_over_joints_in_each_window():
    w = {e["window"]: e for e in report.scenario_winners(winners_document())}
    assert list(w) == ["whole run", "t >= 1 s", "before payload", "after payload"]
    before = w["before payload"]
    assert before["winner"] == "antsm" and before["runner_up"] == "tdc"
    assert before["ratio"] == pytest.approx(2.0)
    assert before["joints_won"] == {"antsm": 1, "tdc": 0, "cntsm": 1}
    assert before["span"] == [1.0, 5.0]
    after = w["after payload"]
    # tdc: sqrt((0.01^2 + 0.04^2) / 2) = 0.02915 < antsm: sqrt((0.05^2 + 0.03^2) / 2) = 0.04123
    assert after["winner"] == "tdc" and after["left_out"] == ["cntsm"]
    assert math.degrees(after["ranking"][0][1]) == pytest.approx(math.sqrt(0.00085))
    assert w["t >= 1 s"]["ranking"] == [["antsm", pytest.approx(math.radians(0.01))]]


def test_winner_sentences_follow_the_numbers():
    lines = report._winner_sentences(report.scenario_winners(winners_document()))
    after = next(s for s in lines if s.startswith("After the payload (5-10 s)"))
    assert "**tdc** has the smallest RMSE over all joints, 0.02915 deg" in after
    assert "1.41 times below the runner-up antsm (0.04123 deg)" in after
    assert "the proposed antsm ranks 2 of 2" in after and "no value for cntsm" in after
    before = next(s for s in lines if s.startswith("Before the payload (1-5 s)"))
    assert "**antsm**" in before and "best on 1 of 2 joints (cntsm on 1)" in before
    assert "ranks" not in before


# ------------------------------------------------------------------------------------------
# check-mbar


def check_mbar(*argv):
    status, stdout, stderr = run_cli(["check-mbar", *argv])
    assert status == 0, stderr
    return stdout


def test_check_mbar_two_link_matches_tde_condition():
    arm = TwoLinkArm()
    doc = json.loads(check_mbar("--robot", "two-link", "--M-bar", "0.05", "0.06",
                                "--samples", "300", "--seed", "3", "--json"))
    want = analysis.tde_condition(arm, [0.05, 0.06], n_samples=300, seed=3)
    assert doc["condition"] == want.value and doc["ok"] == (want.value < 1.0)
    assert doc["q_worst"] == want.q_worst.tolist()
    assert doc["M_bar"] == {"source": "given", "matrix": [[0.05, 0.0], [0.0, 0.06]],
                            "diagonal": [0.05, 0.06]}
    sug = analysis.suggest_M_bar(arm, n_samples=300, seed=3, criterion="norm")
    assert doc["suggestion"]["M_bar"] == sug.M_bar.tolist()
    assert doc["suggestion"]["value"] == sug.value and doc["suggestion"]["ok"] == sug.ok


def test_check_mbar_defaults_to_the_suggestion_and_reports_a_failing_M_bar():
    arm = TwoLinkArm()
    doc = json.loads(check_mbar("--robot", "two-link", "--samples", "200", "--json"))
    sug = analysis.suggest_M_bar(arm, n_samples=200, seed=0, criterion="norm")
    assert doc["M_bar"]["source"] == "suggestion"
    assert doc["M_bar"]["diagonal"] == sug.M_bar.tolist()
    assert doc["condition"] == analysis.tde_condition(arm, sug.M_bar, n_samples=200).value
    bad = analysis.tde_condition(arm, 3.0, n_samples=200)
    assert not bad.ok  # an M_bar far above the arm's inertia breaks the condition
    text = check_mbar("--robot", "two-link", "--M-bar", "3", "--samples", "200")
    assert f"= {bad.value:.6f}, not below 1: the TDE condition fails" in text
    assert "worst configuration q [rad]: " + " ".join(f"{x:.4f}" for x in bad.q_worst) in text


def test_check_mbar_bounds_and_measure_reach_the_analysis():
    arm = TwoLinkArm()
    bounds = [[-1.0, 1.0], [-0.5, 0.5]]
    doc = json.loads(check_mbar("--robot", "two-link", "--M-bar", "0.2", "--samples", "100",
                                "--bounds", "-1", "1", "-0.5", "0.5", "--measure", "spectral",
                                "--json"))
    want = analysis.tde_condition(arm, 0.2, n_samples=100, bounds=bounds, measure="spectral")
    assert doc["bounds"] == bounds and doc["measure"] == "spectral"
    assert doc["condition"] == want.value
    assert np.all(np.abs(doc["q_worst"]) <= [1.0, 0.5])


@pytest.mark.robots
def test_check_mbar_panda(engine):
    from tdcontrol import robots
    from tdcontrol.cases import scenarios

    doc = json.loads(check_mbar("--robot", "panda", "--samples", "150", "--bounds",
                                "scenario", "--json"))
    bounds = scenarios.scenario_bounds("panda-payload")
    assert doc["n"] == 7 and doc["bounds"] == bounds.tolist()
    sug = analysis.suggest_M_bar(robots.load("panda"), n_samples=150, bounds=bounds,
                                criterion="norm")
    assert doc["suggestion"]["M_bar"] == sug.M_bar.tolist()
    assert doc["condition"] == sug.value and doc["ok"] == (sug.value < 1.0)
    lo, hi = bounds[:, 0], bounds[:, 1]
    assert np.all((lo <= doc["q_worst"]) & (np.array(doc["q_worst"]) <= hi))


# ------------------------------------------------------------------------------------------
# bad input: one line, status 2


BAD = [
    (["run", "--robot", "xyz"],
     "argument --robot: unknown robot 'xyz'; valid: two-link, panda, ur5, iiwa "
     "(see 'tdcontrol run --help')"),
    (["run", "--robot", "pnada"], "(did you mean 'panda'?)"),
    (["run", "--robot", "two-link", "--scenario", "payload"],
     "run: --robot two-link is the paper's arm: choose the case with --case N"),
    (["run", "--robot", "ur5", "--scenario", "payload"],
     "run: robot 'ur5' has no scenario 'payload'; valid: tracking (ur5-tracking)"),
    (["run", "--scenario", "nope"],
     "run: unknown scenario 'nope'; valid: panda-payload, ur5-tracking"),
    (["run", "--scenario", "payload"], "the short name 'payload' needs --robot"),
    (["run", "--robot", "panda", "--case", "1"],
     "run: a robot scenario (--robot/--scenario) cannot be combined with --case or --config"),
    (["run", "--robot", "panda", "--set", "etaa=3"],
     "--set: unknown key 'etaa'; valid: Delta, Fc, Fv"),
    (["check-mbar", "--robot", "xyz"],
     "argument --robot: unknown robot 'xyz'; valid: two-link, panda, ur5, iiwa "
     "(see 'tdcontrol check-mbar --help')"),
    (["check-mbar"], "the following arguments are required: --robot"),
    (["check-mbar", "--robot", "two-link", "--bounds", "1", "2", "3"],
     "check-mbar: --bounds takes two numbers per joint (4 for two-link), got 3"),
    (["check-mbar", "--robot", "two-link", "--bounds", "scenario"],
     "check-mbar: robot 'two-link' has no scenario"),
    (["check-mbar", "--robot", "two-link", "--M-bar", "fast"],
     "check-mbar: --M-bar must be numbers, got 'fast'"),
    (["check-mbar", "--robot", "two-link", "--M-bar", "0.1", "0.2", "0.3"],
     "tde_condition.M_bar: expected a scalar or shape (2,), got shape (3,)"),
    (["check-mbar", "--robot", "two-link", "--margin", "2"],
     "suggest_M_bar.margin must be in (0, 1), got 2"),
    # Bounded up front as design's --samples: a billion would run for hours, then fail.
    (["check-mbar", "--robot", "two-link", "--samples", "1000000000"],
     "argument --samples: must be from 1 to 100000, got 1000000000"),
    (["check-mbar", "--robot", "two-link", "--samples", "0"],
     "argument --samples: must be from 1 to 100000, got 0"),
]


@pytest.mark.parametrize("argv, message", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_robot_input_is_one_error_line_and_status_2(argv, message):
    status, _, stderr = run_cli(argv)
    assert status == 2
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("tdcontrol: error: ")
    assert message in lines[0]


@pytest.mark.robots
def test_run_robot_duration_beyond_the_scenario_is_one_line(engine):
    status, _, stderr = run_cli(["run", "--robot", "panda", "--duration", "20"])
    assert status == 2
    assert stderr.splitlines() == ["tdcontrol: error: run_scenario.duration must be in "
                                   "(0, 10], got 20"]


# ------------------------------------------------------------------------------------------
# n-joint figures (no engine needed)


@pytest.fixture(scope="module")
def seven():
    t = np.arange(3001) * 1e-3
    n = 7
    e = 1e-3 * np.column_stack([np.sin(t + j) for j in range(n)])
    tau = np.column_stack([(10.0 if j == 1 else 1.0) * np.cos(t) for j in range(n)])
    K = 8.0 + 10.0 * np.abs(np.column_stack([np.sin(t)] * n))
    return {"antsm": make_result(t, e, tau=tau, K_hat=K, K_bounds=(8.0, 40.0)),
            "tdc": make_result(t, 2 * e, tau=tau, K_bounds=(8.0, 40.0))}


def texts(ax):
    """A panel's notes: the lines of its right-hand title and any text inside."""
    return [t.get_text() for t in ax.texts] + ax.get_title(loc="right").splitlines()


def test_joint_overview_has_a_row_per_joint_and_four_columns(seven):
    limit = [12.0, 12.0] + [87.0] * 5
    fig = plotting.joint_overview_figure(seven, title="seven joints", torque_limit=limit,
                                         events={"payload picked up": 1.5})
    assert isinstance(fig, Figure)
    axes = fig.axes
    assert len(axes) == 7 * 4
    heads = [ax.get_title(loc="left").rstrip("\n") for ax in axes[:4]]
    assert heads == ["tracking error $e = q_d - q$", "control torque $\\tau$",
                     "TDE error $h - \\hat h$", "adaptive gain $\\hat K$, eq. (10)"]
    assert all(ax.get_title(loc="left") == "" for ax in axes[4:])
    assert [axes[4 * j].get_ylabel().splitlines()[0] for j in range(7)] == [
        f"joint {j + 1}" for j in range(7)]
    # Joint 2's torque (amplitude 10 N m) comes within half of its 12 N m limit: in view.
    lo, hi = axes[4 * 1 + 1].get_ylim()
    assert lo <= -12.0 and hi >= 12.0
    assert not any("limit" in s for s in texts(axes[4 * 1 + 1]))
    # Joint 3's 1 N m stays far from 87 N m: the view fits the torque and says so.
    lo, hi = axes[4 * 2 + 1].get_ylim()
    assert hi < 87.0 and "limit ±87 N m not in view (peak 1%)" in texts(axes[4 * 2 + 1])
    # The payload line is in every panel; the legend names it and both controllers.
    for ax in axes:
        assert any(list(line.get_xdata()) == [1.5, 1.5] for line in ax.lines)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels[:2] == [plotting.STYLE["antsm"]["label"], plotting.STYLE["tdc"]["label"]]
    assert "payload picked up ($t$ = 1.5 s)" in labels and "torque limit" in labels
    # K_hat panels are bounded by K_min and K_max; only antsm adapts.
    gain = axes[3]
    assert gain.get_ylim()[0] < 8.0 and gain.get_ylim()[1] > 40.0
    assert len([ln for ln in gain.lines if ln.get_label() == plotting.STYLE["antsm"]["label"]]) == 1


def test_joint_overview_leaves_the_start_up_out_of_view_and_says_so():
    t = np.arange(5001) * 1e-3
    e = 1e-3 * np.column_stack([np.sin(5 * t)] * 3)
    e[t < 0.2] += 0.5  # a start-up transient 500 times the rest
    fig = plotting.joint_overview_figure({"tdc": make_result(t, e, K_bounds=(8.0, 40.0))})
    assert len(fig.axes) == 3 * 3  # no adaptive gain: no K_hat column
    ax = fig.axes[0]
    assert ax.get_ylim()[1] < 0.5
    assert any(s.startswith("start-up (t < 1 s) outside view: max 28.7") for s in texts(ax))


def test_joint_zoom_rows_are_joints_and_columns_windows(seven):
    wins = {"before payload": (0.5, 1.5), "at the payload": (1.25, 2.5),
            "after payload": (1.5, 3.0)}
    fig = plotting.joint_zoom_figure(seven, wins, events={"payload picked up": 1.5})
    axes = fig.axes
    assert len(axes) == 7 * 3
    assert [ax.get_xlim() for ax in axes[:3]] == list(wins.values())
    assert axes[0].get_title(loc="left") == "before payload: $t \\in [0.5, 1.5]$ s"
    # The event is drawn only where it lies inside the window.
    def has_event(ax):
        return any(list(line.get_xdata()) == [1.5, 1.5] for line in ax.lines)

    assert [has_event(ax) for ax in axes[:3]] == [False, True, False]
    with pytest.raises(tdcontrol.errors.ParameterError, match="selects no sample"):
        plotting.joint_zoom_figure(seven, [(5.0, 6.0)])


# ------------------------------------------------------------------------------------------
# atomic output


def test_interrupted_figure_write_leaves_no_partial_file(tmp_path, monkeypatch):
    fig = Figure()
    fig.add_subplot().plot([0, 1], [1, 0])
    target = tmp_path / "fig.png"

    def interrupted(self, fh, **kwargs):
        fh.write(b"\x89PNG half an image")
        raise KeyboardInterrupt

    monkeypatch.setattr(Figure, "savefig", interrupted)
    with pytest.raises(KeyboardInterrupt):
        plotting.save_figure(fig, tmp_path / "fig")
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    monkeypatch.undo()
    plotting.save_figure(fig, tmp_path / "fig")
    good = target.read_bytes()
    monkeypatch.setattr(Figure, "savefig", interrupted)
    with pytest.raises(KeyboardInterrupt):
        plotting.save_figure(fig, tmp_path / "fig")
    assert target.read_bytes() == good  # the previous figure survives whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.png"]


def test_interrupted_text_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "run.toml"
    _atomic.write_text(target, "case = 1\n")

    def interrupted(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(_atomic.os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        _atomic.write_text(target, "case = 2\n")
    monkeypatch.undo()
    assert target.read_text() == "case = 1\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.toml"]


def test_run_writes_its_run_file_atomically(tmp_path, monkeypatch):
    written = []
    original = _atomic.write_text

    def spy(path, text):
        written.append(Path(path).name)
        return original(path, text)

    monkeypatch.setattr(_atomic, "write_text", spy)
    status, _, stderr = run_cli(["run", "--case", "1", "--duration", "0.05", "--out",
                                 str(tmp_path / "out")])
    assert status == 0, stderr
    assert "run.toml" in written
    assert (tmp_path / "out" / "run.toml").read_text().startswith("case = 1")
    assert no_temporary_files(tmp_path / "out") == []


# ------------------------------------------------------------------------------------------
# the run table names the joints, for any number of them

ARM3 = """
<mujoco model="arm3">
  <option timestep="0.001" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="l1">
      <joint name="waist" type="hinge" axis="0 0 1"/>
      <inertial pos="0.1 0 0" mass="1" diaginertia="1e-2 1e-2 1e-2"/>
      <body name="l2" pos="0.2 0 0">
        <joint name="shoulder" type="hinge" axis="0 -1 0"/>
        <inertial pos="0.1 0 0" mass="1" diaginertia="1e-2 1e-2 1e-2"/>
        <body name="l3" pos="0.2 0 0">
          <joint name="elbow" type="hinge" axis="0 -1 0"/>
          <inertial pos="0.1 0 0" mass="0.5" diaginertia="5e-3 5e-3 5e-3"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _mujoco_run_file(tmp_path, joints: int) -> Path:
    pytest.importorskip("mujoco")
    model = tmp_path / "arm3.xml"
    model.write_text(ARM3)
    lock = "" if joints == 3 else 'lock = ["waist"]\n'
    run = tmp_path / "arm.toml"
    run.write_text(f'label = "arm"\n[run]\nduration = 0.02\ndt = 1e-3\nsubsteps = 1\n'
                   f'[controller]\nname = "tdc"\nM_bar = 0.01\n'
                   f'[plant]\nkind = "mujoco"\nfile = "arm3.xml"\n{lock}'
                   f'[trajectory]\nkind = "sinusoid"\namplitude = 0.05\nfrequency = 0.5\n')
    return run


@pytest.mark.robots
def test_run_table_of_more_joints_has_a_row_per_joint_by_name(tmp_path):
    status, stdout, stderr = run_cli(["run", "--config", str(_mujoco_run_file(tmp_path, 3)),
                                      "--out", str(tmp_path / "out")])
    assert status == 0, stderr
    lines = stdout.splitlines()
    assert "j1/j2" not in stdout
    assert lines[0] == "arm, tdc, 3 joints, ok"
    assert lines[1].split() == ["joint", "RMSE", "[deg]", "RMSE", "t>=1s", "[deg]",
                                "max|tau|", "[N", "m]"]
    assert [line.split()[0] for line in lines[3:6]] == ["waist", "shoulder", "elbow"]
    # The model file is relative to the run file; the run.toml written elsewhere finds it.
    from tdcontrol.cases import run_files

    assert run_files.from_file(tmp_path / "out" / "run.toml").plant.n == 3


@pytest.mark.robots
def test_run_table_of_two_named_joints_says_their_names(tmp_path):
    status, stdout, stderr = run_cli(["run", "--config", str(_mujoco_run_file(tmp_path, 2)),
                                      "--out", str(tmp_path / "out")])
    assert status == 0, stderr
    header = stdout.splitlines()[0]
    assert "RMSE shoulder/elbow [deg]" in header and "max|tau| shoulder/elbow [N m]" in header


def test_per_joint_headers_name_every_joint():
    from tdcontrol.cli._common import joint_labels, per_joint_header

    assert per_joint_header("RMSE", "deg", 2) == "RMSE j1/j2 [deg]"
    assert per_joint_header("max|tau|", "N m", 7) == "max|tau| j1/j2/j3/j4/j5/j6/j7 [N m]"
    assert per_joint_header("RMSE", "deg", 2, ("q1", "q2")) == "RMSE q1/q2 [deg]"
    # Names that are not one per joint are not used.
    assert joint_labels(3, ("a", "b")) == ("j1", "j2", "j3")
    assert joint_labels(2, ("a", " ")) == ("j1", "j2")
