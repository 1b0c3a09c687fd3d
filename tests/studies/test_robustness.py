"""The robustness study (``tdcontrol robustness``, :mod:`tdcontrol.studies.robustness`): the
breaking rule, the study on the two-link arm, its document, its files and its command."""

from __future__ import annotations

import json
import math

import pytest

import tdcontrol as tc
from conftest import run_cli
from tdcontrol.cases import paper
from tdcontrol.errors import ParameterError, ParameterTypeError
from tdcontrol.studies import robustness as rs
from tdcontrol.studies.robustness import Cell, Ladder, RobustnessStudy, breaking_index

# -- the breaking rule ---------------------------------------------------------------------


def test_a_law_breaks_at_the_first_level_beyond_ten_times_its_ideal_rmse():
    assert breaking_index([1e-3, 2e-3, 1.2e-2, 5e-3, 2e-2]) == 2  # the first, not the worst
    assert breaking_index([1e-3, 9e-3, 1e-2]) is None  # exactly 10 x holds
    assert breaking_index([1e-3, 2e-3, None, 1e-3]) == 2  # a diverged run is broken
    assert breaking_index([1e-3, float("nan")]) == 1
    assert breaking_index([1e-3, float("inf")]) == 1
    assert breaking_index([None, 1e-3]) == 0  # the ideal run itself diverged
    assert breaking_index([1e-3]) is None  # only the ideal level
    assert breaking_index([1e-3, 3e-3, 6e-3], threshold=5.0) == 2


def _study(table, statuses=None, effect="latency"):
    """A study of hand-made RMSE rows ``{law: [ideal, level 1, ...]}`` (None: diverged)."""
    n = len(next(iter(table.values())))
    ladder = Ladder(effect, "measurement_delay", "samples", tuple(range(n)), "test")
    cells = {}
    for law, row in table.items():
        status = (statuses or {}).get(law)
        out = []
        for i, x in enumerate(row):
            if status == "not run" and i > 0:
                out.append(Cell("not run", message="refused"))
            elif x is None:
                out.append(Cell("diverged", message="diverged at t = 1 s"))
            else:
                out.append(Cell("ok", x, (x, x), None, 1.0))
        cells[law] = {effect: tuple(out)}
    return RobustnessStudy(robot="two-link", scenario=None, controllers=tuple(table),
                           ladders={effect: ladder}, cells=cells, duration=1.0, dt=1e-3)


def test_breaking_levels_and_winners_of_a_hand_made_table():
    st = _study({"a": [1e-3, 2e-3, 2e-2, 3e-2],      # breaks at 2
                 "b": [5e-3, 6e-3, 8e-3, 4e-2],      # holds throughout, the only one at 3
                 "c": [2e-3, 1e-3, None, None],      # diverges at 2
                 "d": [1e-3, 1e-3, 1e-3, 1e-3]}, statuses={"d": "not run"})
    assert st.breaking("a", "latency") == 2 and st.breaking_level("a", "latency") == 2
    assert st.breaking("b", "latency") is None
    assert st.breaking("c", "latency") == 2
    assert st.breaking("d", "latency") is None and st.not_run("d", "latency") == "refused"
    w = st.winners()["latency"]
    assert w["level_index"] == 3 and w["winner"] == "b" and w["survivors"] == ["b"]
    assert w["never_break"] == ["b"]
    # In absolute terms a is better at the last level, although broken; d did not run.
    assert w["lowest"] == "a" and w["lowest_rmse_rad"] == 3e-2
    doc = st.to_dict()
    rec = doc["results"]["c"]["latency"]
    assert rec["status"] == ["ok", "ok", "diverged", "diverged"]
    assert rec["rmse_rad"][2] is None and rec["breaking_level"] == 2
    assert doc["results"]["d"]["latency"]["not_run"] == "refused"
    assert doc["results"]["d"]["latency"]["breaking_level"] is None


def test_winners_note_ties_and_the_harshest_level_where_any_law_holds():
    st = _study({"a": [1e-3, 2e-3, 5e-2], "b": [1e-3, 2.05e-3, 6e-2],
                 "c": [1e-3, 4e-3, None]})
    w = st.winners()["latency"]
    assert w["level_index"] == 1 and w["winner"] == "a" and w["ties"] == ["b"]
    lines = rs.winner_lines(st.to_dict())
    assert "tied within 5% with b" in lines[0] and "harshest level at which" in lines[0]


def test_the_csv_has_a_row_per_law_effect_and_level():
    st = _study({"a": [1e-3, 2e-3, 2e-2], "b": [1e-3, None, None]})
    rows = st.csv_rows()
    assert len(rows) == 6 and set(rows[0]) == set(rs.CSV_COLUMNS)
    assert [r["broken"] for r in rows if r["controller"] == "a"] == [0, 0, 1]
    assert [r["status"] for r in rows if r["controller"] == "b"] == ["ok", "diverged",
                                                                     "diverged"]


def test_bad_arguments_are_typed_errors_naming_what_is_allowed():
    with pytest.raises(ParameterError, match="effects.*'latency'"):
        rs.robustness(effects=["latncy"])
    with pytest.raises(ParameterError, match="controllers"):
        rs.robustness(controllers=["no-such-law"])
    with pytest.raises(ParameterError, match="robot"):
        rs.robustness("no-such-robot")
    with pytest.raises(ParameterError, match="duration"):
        rs.robustness(duration=20.0, effects=["latency"])
    with pytest.raises(ParameterTypeError, match="levels"):
        rs.robustness(levels={"latency": (1.5,)})
    with pytest.raises(ParameterError, match="levels"):
        rs.robustness(levels={"latency": (0,)})
    with pytest.raises(ParameterError, match="levels"):
        rs.robustness(levels={"noise": ()})


def test_the_command_keeps_the_study_s_names():
    from tdcontrol.cli import robustness as command

    assert command.EFFECTS == rs.EFFECTS
    assert command.DEFAULT_DURATION == rs.DEFAULT_DURATION
    assert tuple(rs.ladders()) == rs.EFFECTS == tuple(rs.ladders("panda"))
    for ladder in rs.ladders().values():
        assert ladder.label(0) == "ideal" and len(ladder.levels) >= 6


def test_an_effect_the_plant_refuses_is_recorded_as_not_run(monkeypatch):
    real = rs._TwoLinkRig.run

    def refusing(self, law, effect, value):
        if effect == "lag":  # as simulate() refuses plant effects on a plant without them
            raise ParameterError("simulate.effects: actuator_bandwidth not supported on X",
                                 owner="simulate", name="effects")
        if effect == "noise":
            raise ParameterError("something else", owner="simulate", name="noise")
        return real(self, law, effect, value)

    monkeypatch.setattr(rs._TwoLinkRig, "run", refusing)
    st = rs.robustness(controllers=["tdc"], effects=["lag", "latency"], duration=0.05,
                       levels={"lag": (100.0, 50.0), "latency": (1,)})
    assert [c.status for c in st.cells["tdc"]["lag"]] == ["ok", "not run", "not run"]
    assert "actuator_bandwidth not supported" in st.not_run("tdc", "lag")
    assert st.breaking("tdc", "lag") is None and st.not_run("tdc", "latency") is None
    doc = st.to_dict()
    assert "actuator_bandwidth" in doc["results"]["tdc"]["lag"]["not_run"]
    assert "lag" not in doc["winners"] and "latency" in doc["winners"]
    assert rs.break_text(doc, "tdc", "lag") == "not run"
    with pytest.raises(ParameterError, match="something else"):  # any other error is raised
        rs.robustness(controllers=["tdc"], effects=["noise"], duration=0.05,
                      levels={"noise": (1e-4,)})


# -- the study on the two-link arm ---------------------------------------------------------


@pytest.fixture(scope="module")
def short_study():
    return rs.robustness(controllers=["tdc", "antsm"], effects=["latency", "payload", "lag"],
                         duration=1.0, levels={"latency": (2, 4, 5), "payload": (0.5, 2.0),
                                               "lag": (200.0,)})


@pytest.mark.slow
def test_rmse_grows_with_latency_and_the_ideal_level_is_the_plain_run(short_study):
    rmse = short_study.rmse("tdc", "latency")
    assert len(rmse) == 4 and all(b > a for a, b in zip(rmse, rmse[1:], strict=False))
    plain = tc.simulate(paper.arm(), paper.controller("tdc"), paper.trajectory(1),
                        duration=1.0, disturbance=tc.SineDisturbance(1.0, 0.5))
    per_joint = plain.metrics()["rmse"]
    ideal = short_study.cells["tdc"]["latency"][0]
    assert ideal.rmse_per_joint == tuple(per_joint)  # the same numbers, bit for bit
    assert ideal.rmse == math.sqrt((per_joint[0] ** 2 + per_joint[1] ** 2) / 2)
    # One ideal run per law, shared by every ladder.
    assert short_study.cells["tdc"]["payload"][0] is ideal
    # The payload ladder (a batch) gives the serial runs' numbers to rounding.
    heavy = tc.simulate(paper.arm(payload=2.0), paper.controller("tdc"), paper.trajectory(1),
                        duration=1.0, disturbance=tc.SineDisturbance(1.0, 0.5))
    got = short_study.cells["tdc"]["payload"][2].rmse_per_joint
    assert got == pytest.approx(heavy.metrics()["rmse"], rel=1e-12)
    # ANTSM breaks at 5 samples of latency on this run, TDC holds (RMSE < 10 x ideal).
    assert short_study.breaking_level("antsm", "latency") == 5
    assert short_study.breaking_level("tdc", "latency") is None


@pytest.mark.slow
def test_the_json_document_has_the_levels_rmse_and_breaking_level_per_law_and_effect(
        short_study):
    doc = json.loads(json.dumps(short_study.to_dict(), allow_nan=False))
    assert doc["format"] == rs.FORMAT and doc["robot"] == "two-link"
    assert doc["controllers"] == ["tdc", "antsm"] and doc["threshold"] == 10.0
    assert list(doc["effects"]) == ["lag", "latency", "payload"]  # in the order of EFFECTS
    assert doc["effects"]["lag"]["unit"] == "rad/s" and doc["effects"]["lag"]["levels"] == [
        None, 200.0]
    for law in doc["controllers"]:
        assert set(doc["results"][law]) == set(doc["effects"])
        for effect, rec in doc["results"][law].items():
            levels = doc["effects"][effect]["levels"]
            assert rec["levels"] == levels and rec["unit"] == doc["effects"][effect]["unit"]
            for key in ("rmse_rad", "status", "saturation", "torque_tv_Nm", "ratio_to_ideal"):
                assert len(rec[key]) == len(levels)
            assert rec["breaking_level"] is None or rec["breaking_level"] in levels
            assert rec["ratio_to_ideal"][0] == 1.0 and rec["not_run"] is None
            assert all(x is None for x in rec["saturation"])  # the arm has no torque limit
            assert all(x > 0 for x in rec["torque_tv_Nm"])
    assert set(doc["winners"]) == set(doc["effects"])
    assert doc["results"]["antsm"]["latency"]["breaking_level"] == 5
    # robustness.json read back is the same study.
    again = RobustnessStudy.from_dict(doc).to_dict()
    assert json.loads(json.dumps(again)) == doc


@pytest.mark.slow
def test_the_study_writes_its_four_files(short_study, tmp_path):
    from conftest import png_size

    paths = short_study.write(tmp_path / "out")
    for key in ("csv", "md", "json"):
        assert paths[key].is_file()
    assert [p.name for p in paths["figures"]] == ["robustness.png"]
    assert png_size(paths["figures"][0])[0] > 1000
    md = paths["md"].read_text()
    assert "Where each law breaks" in md and "](robustness.png)" in md
    assert "antsm | holds to 200 rad/s" in md
    lines = paths["csv"].read_text().splitlines()
    assert lines[0] == ",".join(rs.CSV_COLUMNS) and len(lines) == 1 + 2 * (2 + 4 + 3)
    assert json.loads(paths["json"].read_text())["robot"] == "two-link"


@pytest.mark.slow
def test_the_figure_marks_diverged_runs_and_refused_effects(tmp_path):
    from tdcontrol.plotting import save_figure
    from tdcontrol.plotting.robustness import robustness_figure

    st = _study({"a": [1e-3, 2e-3, 2e-2, 3e-2], "b": [5e-3, 6e-3, None, None],
                 "c": [1e-3, 1e-3, 1e-3, 1e-3]}, statuses={"c": "not run"})
    fig = robustness_figure(st.to_dict())
    assert len(fig.axes) == 2
    assert save_figure(fig, tmp_path / "fig")[0].is_file()
    refused = _study({"a": [1e-3, 2e-3]}, statuses={"a": "not run"})
    fig = robustness_figure(refused.to_dict())
    assert "not run on this plant" in fig.axes[0].texts[0].get_text()


# -- the command ---------------------------------------------------------------------------


@pytest.mark.slow
def test_the_command_writes_its_four_files_and_one_json_document(tmp_path):
    out = tmp_path / "rob"
    status, stdout, err = run_cli(["robustness", "--duration", "0.3", "--controllers",
                                   "tdc,computed-torque", "--effects", "latency,quantisation",
                                   "--out", str(out), "--json"])
    assert status == 0, err
    for name in ("robustness.csv", "robustness.md", "robustness.json", "robustness.png"):
        assert (out / name).is_file(), name
    doc = json.loads(stdout)
    assert doc["command"] == "robustness" and doc["controllers"] == ["tdc", "computed-torque"]
    rec = doc["results"]["tdc"]["latency"]
    assert len(rec["rmse_rad"]) == len(rec["levels"]) == 6 and "breaking_level" in rec
    status, stdout, _ = run_cli(["robustness", "--duration", "0.3", "--controllers", "tdc",
                                 "--effects", "noise", "--out", str(tmp_path / "q"),
                                 "--quiet"])
    assert status == 0 and stdout == ""


@pytest.mark.parametrize("argv, option, value", [
    (["--effects", "latency,frictoin"], "--effects", "frictoin"),
    (["--effects", "latency,"], "--effects", ""),
    (["--controllers", "tdc,foo"], "--controllers", "foo"),
])
def test_a_bad_name_is_a_clear_error_and_status_2(argv, option, value, tmp_path):
    status, out, err = run_cli(["robustness", *argv, "--out", str(tmp_path / "x")])
    assert status == 2 and out == ""
    assert err.startswith(f"tdcontrol: error: robustness {option}: unknown ")
    assert repr(value) in err and "valid: " in err and err.count("\n") == 1
    assert not (tmp_path / "x").exists()
    if value == "frictoin":
        assert "did you mean 'friction'?" in err
        assert "friction, quantisation, lag, latency, noise, payload" in err


def test_a_bad_robot_is_a_usage_error():
    status, _, err = run_cli(["robustness", "--robot", "pandaa"])
    assert status == 2 and "unknown robot 'pandaa'" in err


@pytest.mark.slow
def test_reproduce_robustness_adds_the_section_to_the_report(tmp_path):
    out = tmp_path / "repro"
    status, stdout, err = run_cli(["reproduce", "--case", "1", "--noise-variant", "A",
                                   "--duration", "0.2", "--controllers", "antsm",
                                   "--robustness", "--out", str(out), "--json"])
    assert status == 0, err
    doc = json.loads(stdout)
    assert doc["robustness"]["breaking_levels"]["tdc"].keys() == set(rs.EFFECTS)
    for name in ("robustness.csv", "robustness.md", "robustness.json", "robustness.png"):
        assert (out / "robustness" / name).is_file(), name
    md = (out / "report.md").read_text()
    assert "## Robustness to plant effects" in md and "(robustness/robustness.png)" in md
    assert "`robustness/robustness.csv`" in md
    html = (out / "report.html").read_text()
    assert "Robustness to plant effects" in html and "data:image/png;base64," in html
    rob = json.loads((out / "robustness" / "robustness.json").read_text())
    assert rob["duration_s"] == 0.2 and rob["controllers"] == list(rs.default_controllers())


# -- a robot of the catalogue --------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.robots
def test_the_panda_runs_latency_and_records_refused_effects_as_not_run():
    pytest.importorskip("mujoco")
    st = rs.robustness("panda", controllers=["tdc"], effects=["friction", "latency"],
                       duration=0.3, levels={"friction": (0.01,), "latency": (2,)})
    assert st.scenario == "panda-payload"
    latency = st.cells["tdc"]["latency"]
    assert [c.status for c in latency] == ["ok", "ok"] and latency[0].saturation is not None
    friction = st.cells["tdc"]["friction"]
    if friction[1].status == "not run":  # the MuJoCo plant does not take plant effects yet
        assert "effects" in friction[1].message and st.breaking("tdc", "friction") is None
        assert "not run" in rs.break_text(st.to_dict(), "tdc", "friction")
    else:
        assert friction[1].status in ("ok", "diverged")
