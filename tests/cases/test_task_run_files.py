"""Run files of the task-space cases (``case = "case1-cartesian"`` / ``"panda-circle"``): they
run what the catalogue's case runs, bit for bit, write and read back the same, and refuse by
name what does not apply."""

from __future__ import annotations

import numpy as np
import pytest

from tdcontrol import cases, cli
from tdcontrol.cases import run_files as rf
from tdcontrol.cases import task_space as ts
from tdcontrol.errors import ParameterError, ParameterTypeError


def _same(a, b):
    assert a.status == b.status and a.t.shape == b.t.shape
    for key in ("q", "tau", "x", "x_d", "s", "K_hat"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)


def test_the_task_cases_are_the_catalogues():
    assert rf.TASK_CASES == cases.available(tag="task-space")


def test_a_cartesian_run_file_round_trips_and_runs_the_case_bit_for_bit(tmp_path):
    gains = {"damping": 0.02, "posture_kp": 20.0, "eta": 30.0, "duration": 0.1,
             "disturbance_amplitude": 0.5, "l2": 0.9}
    case = cases.load("case1-cartesian", "antsm", **gains)
    doc = rf.task_document(case)
    assert doc == {"case": "case1-cartesian",
                   "controller": {"name": "antsm", "damping": 0.02, "posture_kp": 20.0,
                                  "eta": 30.0},
                   "run": {"duration": 0.1}, "disturbance": {"amplitude": 0.5},
                   "plant": {"l2": 0.9}}
    path = tmp_path / "run.toml"
    path.write_text(rf.dumps(doc))
    cfg = rf.from_file(path)
    assert isinstance(cfg, rf.TaskRunConfig) and cfg.label == "case1-cartesian-antsm"
    assert dict(cfg.overrides) == gains and cfg.duration == 0.1
    assert rf.task_document(cfg.load()) == doc
    direct = ts.run_cartesian(1, "antsm", **gains)
    _same(cfg.run(), direct)
    _same(case.run(), direct)


def test_the_command_line_runs_a_task_run_file_and_writes_one_that_repeats_it(tmp_path,
                                                                              capsys):
    path = tmp_path / "c.toml"
    path.write_text('case = "case1-cartesian"\n[controller]\nname = "tdc"\n[run]\n'
                    'duration = 0.05\n')
    out = tmp_path / "out"
    assert cli.main(["run", "--config", str(path), "--set", "damping=0.03", "--out",
                     str(out), "--quiet"]) == 0
    written = rf.from_file(out / "run.toml")
    assert (written.case, written.controller, dict(written.overrides)) == (
        "case1-cartesian", "tdc", {"damping": 0.03, "duration": 0.05})
    saved = np.load(out / "results" / "tdc.npz")
    direct = ts.run_cartesian(1, "tdc", damping=0.03, duration=0.05)
    np.testing.assert_array_equal(saved["tau"], direct.tau)
    assert (out / "metrics.json").exists()


@pytest.mark.parametrize("doc, exc, name, message", [
    ({"case": "case1-cartesain"}, ParameterError, "case",
     r"case must be 1, 2 or 3 \(a paper case\) or the name of a task-space case "
     r"\('case1-cartesian', 'panda-circle'\) \(did you mean 'case1-cartesian'\?\)"),
    ({"case": "case1-cartesian", "controller": {"name": "pid"}}, ParameterError, "name",
     r"controller.name must be one of 'antsm', 'cntsm', 'ntsm', 'tdc', got 'pid'"),
    ({"case": "case1-cartesian", "controller": {"rho": 3.0}}, ParameterError, "rho",
     r"controller \(case1-cartesian\): unknown key 'rho'; valid: .*\(did you mean 'rho2'\?\)"),
    ({"case": "case1-cartesian", "trajectory": {"kind": "quintic"}}, ParameterError, "kind",
     r"trajectory.kind: case 'case1-cartesian' with 'antsm' takes no \[trajectory\] keys "
     r"\(its Cartesian reference is the case's\)"),
    ({"case": "case1-cartesian", "controller": {"name": "tdc", "eta": 3.0}}, ParameterError,
     "eta", r"controller \(case1-cartesian\): unknown key 'eta'"),
    ({"case": "case1-cartesian", "run": {"windows": [[0, 1]]}}, ParameterError, "windows",
     r"run \(case1-cartesian\): unknown key 'windows'"),
    ({"case": "panda-circle", "noise": {"sigma": 1e-3}}, ParameterError, "sigma",
     r"noise.sigma: case 'panda-circle' with 'antsm' takes no \[noise\] keys \(it runs "
     r"without measurement noise\)"),
    ({"case": "panda-circle", "controller": {"kp": 3.0}}, ParameterError, "kp",
     r"controller \(panda-circle\): unknown key 'kp'"),
    ({"case": "case1-cartesian", "plant": 3}, ParameterTypeError, "plant",
     r"plant must be a table, got 3"),
])
def test_what_does_not_apply_is_refused_by_name(doc, exc, name, message):
    with pytest.raises(exc, match=message) as info:
        rf.from_document(doc)
    assert info.value.name == name


def test_bare_set_keys_go_to_the_tables_of_the_case():
    doc = {"case": "case1-cartesian", "controller": {"name": "antsm"}}
    assert rf.set_value(doc, "damping=0.05")["controller"]["damping"] == 0.05
    assert rf.set_value(doc, "noise_sigma=1e-3")["noise"] == {"sigma": 1e-3}
    assert rf.set_value(doc, "m2=3")["plant"] == {"m2": 3}
    with pytest.raises(ParameterError, match=r"--set: unknown key 'radius'"):
        rf.set_value(doc, "radius=0.1")
    with pytest.raises(ParameterError, match="be a task-space case"):
        rf.task_document(cases.load("case1", "antsm"))


@pytest.mark.robots
def test_a_panda_circle_run_file_runs_the_case_bit_for_bit():
    pytest.importorskip("mujoco")
    overrides = {"damping": 0.02, "duration": 0.03, "radius": 0.04, "payload_mass": 1.0,
                 "payload_time": 0.01, "eta": 25.0}
    doc = {"case": "panda-circle",
           "controller": {"name": "antsm", "damping": 0.02, "eta": 25.0},
           "run": {"duration": 0.03}, "trajectory": {"radius": 0.04},
           "plant": {"payload_mass": 1.0, "payload_time": 0.01}}
    cfg = rf.from_document(doc)
    assert dict(cfg.overrides) == overrides
    assert rf.task_document(cases.load("panda-circle", "antsm", **overrides)) == doc
    _same(cfg.run(), ts.run_panda_circle("antsm", **overrides))
