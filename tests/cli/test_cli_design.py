"""tdcontrol design MODEL --dt DT [--trajectory FILE] --out DIR."""

from __future__ import annotations

import numpy as np
import pytest

from tdcontrol.cases import run_files
from tdcontrol.cli import main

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
