"""tdcontrol design MODEL --dt DT [--trajectory FILE] --out DIR."""

from __future__ import annotations

import numpy as np
import pytest

from tdcontrol.cases import run_files
from tdcontrol.cli import main

# Subprocesses, figures, C builds or long runs: outside the quick subset (README).
pytestmark = pytest.mark.slow

pytest.importorskip("mujoco")

from test_design import ARM  # noqa: E402


@pytest.fixture
def model(tmp_path):
    path = tmp_path / "arm2.xml"
    path.write_text(ARM)
    return path


def test_design_command_writes_a_run_file_that_tdcontrol_run_accepts(model, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["design", str(model), "--dt", "0.02", "--out", str(out), "--duration", "3",
                 "--samples", "200"]) == 0
    text = capsys.readouterr().out
    assert "arm2: 2 joints (shoulder, elbow) at dt = 0.02 s" in text
    assert "sampled-loop poles in [" in text and "chose " in text
    assert sorted(p.name for p in out.iterdir()) == ["design.png", "design.toml", "report.md"]
    cfg = run_files.from_file(out / "design.toml")
    assert cfg.dt == 0.02 and cfg.duration == 3.0
    assert main(["run", "--config", str(out / "design.toml"), "--out", str(tmp_path / "run")]) == 0


def test_design_command_takes_a_trajectory_file_and_a_controller(model, tmp_path, capsys):
    traj = tmp_path / "traj.toml"
    traj.write_text('[trajectory]\nkind = "quintic"\ntimes = [0.0, 1.0, 2.0]\n'
                    'points_deg = [[0, 0], [20, -20], [0, 0]]\n')
    out = tmp_path / "out"
    assert main(["design", str(model), "--dt", "0.01", "--trajectory", str(traj), "--out",
                 str(out), "--controller", "antsm", "--compare", "tdc", "--samples", "200"]) == 0
    cfg = run_files.from_file(out / "design.toml")
    assert cfg.controller.name == "antsm" and cfg.duration == 2.0
    q = cfg.trajectory.sample(np.array([1.0]))[0]
    np.testing.assert_allclose(np.degrees(q), [[20.0, -20.0]])
    assert "| tdc | ok |" in (out / "report.md").read_text()


def test_design_command_errors_are_one_line(tmp_path, capsys):
    assert main(["design", str(tmp_path / "missing.xml"), "--dt", "0.02", "--out",
                 str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("tdcontrol: error: MujocoPlant.path must be an "
                                               "existing file")
    assert main(["design", "x.xml", "--out", "o"]) == 2
    assert "--dt" in capsys.readouterr().err


# An arm whose first joint is passive (an acrobot-like chain) and whose elbow motor has no
# ctrlrange: the passive joint is welded with a warning, the elbow simulates unlimited.
PASSIVE = ARM.replace('<motor joint="shoulder" gear="40" ctrlrange="-1 1" ctrllimited="true"/>',
                      "").replace('ctrlrange="-1 1" ctrllimited="true"/>\n  </actuator>',
                                  "/>\n  </actuator>")


def test_design_warns_of_a_welded_passive_joint_and_takes_a_motor_without_limit(tmp_path,
                                                                                capsys):
    import json

    path = tmp_path / "passive.xml"
    path.write_text(PASSIVE)
    assert main(["design", str(path), "--dt", "0.01", "--duration", "2", "--samples", "100",
                 "--out", str(tmp_path / "o"), "--json"]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert doc["n"] == 1 and any("'shoulder' is not actuated" in w for w in doc["warnings"])
    assert "tdcontrol: warning: joint 'shoulder' is not actuated" in captured.err
    assert doc["verdict"]["verdict"] in ("met", "not met")
    assert doc["verdict"]["joints"][0]["name"] == "elbow"
    assert isinstance(doc["verdict"]["delay_margin_samples"], int)


def test_design_refuses_unbounded_samples_and_latency(model, tmp_path, capsys):
    for flag, value in (("--samples", "1000000000"), ("--latency-samples", "-1"),
                        ("--latency-samples", "51")):
        assert main(["design", str(model), "--dt", "0.02", flag, value, "--out",
                     str(tmp_path / "o")]) == 2
        assert flag in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_design_selects_joints_by_name_and_judges_strictly(model, tmp_path, capsys):
    import json

    out = tmp_path / "o"
    # One joint of the arm, the other welded; a tolerance no run meets fails under --strict.
    code = main(["design", str(model), "--dt", "0.02", "--joints", "elbow", "--duration", "2",
                 "--samples", "100", "--tolerance", "1e-9", "--strict", "--json", "--out",
                 str(out)])
    doc = json.loads(capsys.readouterr().out)
    assert code == 1 and doc["n"] == 1 and doc["verdict"]["verdict"] == "not met"
    assert doc["verdict"]["joints"][0]["name"] == "elbow"
    assert "RMSE after 1 s" in doc["verdict"]["joints"][0]["reason"]
    cfg = run_files.from_file(out / "design.toml")
    assert cfg.plant.joint_names == ("elbow",)
    # Without --strict the same verdict exits 0 (the run completed).
    assert main(["design", str(model), "--dt", "0.02", "--joints", "elbow", "--duration", "2",
                 "--samples", "100", "--tolerance", "1e-9", "--out", str(out)]) == 0
    assert "verdict: not met" in capsys.readouterr().out


def test_a_design_with_latency_simulates_it_and_its_run_file_repeats_it(model, tmp_path,
                                                                        capsys):
    out = tmp_path / "o"
    assert main(["design", str(model), "--dt", "0.01", "--latency-samples", "2", "--duration",
                 "3", "--samples", "100", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "latency 2 sample(s)" in text and "predicted delay margin" in text
    cfg = run_files.from_file(out / "design.toml")
    assert cfg.measurement_delay == 2
    # The run file switches law with --controller, without editing.
    assert main(["run", "--config", str(out / "design.toml"), "--controller", "tdc", "--out",
                 str(tmp_path / "run")]) == 0


def test_design_takes_the_plant_by_robot_name(tmp_path, capsys):
    # --robot two-link: the paper's arm, whose run file tdcontrol run accepts.
    out = tmp_path / "two-link"
    assert main(["design", "--robot", "two-link", "--dt", "0.01", "--duration", "2",
                 "--samples", "20", "--compare", "tdc", "--out", str(out)]) == 0
    assert "TwoLinkArm: 2 joints" in capsys.readouterr().out
    cfg = run_files.from_file(out / "design.toml")
    assert type(cfg.plant).__name__ == "TwoLinkArm" and cfg.dt == 0.01


@pytest.mark.parametrize("argv, model, out", [
    (["--robot", "panda"], "'panda'", "tdcontrol-design-panda"),
    (["panda"], "'panda'", "tdcontrol-design-panda"),
    (["--robot", "two-link"], "TwoLinkArm(", "tdcontrol-design-two-link"),
    (["two-link"], "TwoLinkArm(", "tdcontrol-design-two-link"),
])
def test_design_robot_is_the_model_argument_spelt_as_run_spells_it(argv, model, out,
                                                                   monkeypatch, capsys):
    import tdcontrol.studies.design as study
    from tdcontrol.errors import ParameterError

    def fake(model, dt, **kwargs):
        raise ParameterError(f"design({model!r}, out={kwargs['out']})")

    monkeypatch.setattr(study, "design", fake)
    assert main(["design", *argv, "--dt", "0.01"]) == 2
    err = capsys.readouterr().err
    assert f"design({model}" in err and f"out={out})" in err


@pytest.mark.parametrize("argv, message", [
    (["--dt", "0.01"], "design: give MODEL (an MJCF or URDF file) or --robot NAME (two-link, "
                       "panda, ur5, iiwa)"),
    (["panda", "--robot", "ur5", "--dt", "0.01"],
     "design: give MODEL or --robot NAME, not both (got 'panda' and --robot ur5)"),
    (["--robot", "pnada", "--dt", "0.01"],
     "argument --robot: unknown robot 'pnada'; valid: two-link, panda, ur5, iiwa (did you "
     "mean 'panda'?)"),
])
def test_design_robot_errors_are_one_line(argv, message, capsys):
    assert main(["design", *argv]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("tdcontrol: error: ") and message in err[0]


def test_design_chooses_M_bar_for_the_estimator_and_says_when_it_cannot(tmp_path, capsys):
    # --velocity kalman: M_bar from the analysis of the filter, and the design is met.
    out = tmp_path / "kalman"
    assert main(["design", "--robot", "two-link", "--dt", "0.001", "--duration", "3",
                 "--samples", "100", "--velocity", "kalman", "--strict", "--out",
                 str(out)]) == 0
    text = capsys.readouterr().out
    assert "(analysis of velocity kalman)" in text and "verdict: met" in text
    # --velocity levant: M_bar for differences, said in the output; its run diverges here.
    out = tmp_path / "levant"
    assert main(["design", "--robot", "two-link", "--dt", "0.001", "--duration", "1.5",
                 "--samples", "50", "--velocity", "levant", "--compare", "tdc", "--out",
                 str(out)]) == 1
    text = capsys.readouterr().out
    assert "(analysis of velocity difference)" in text
    assert "note: M_bar is not from the analysis of velocity='levant'" in text
    assert "try: a smaller M_bar: it was chosen for backward differences" in text
