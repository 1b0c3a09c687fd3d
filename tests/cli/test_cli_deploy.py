"""``tdcontrol export-c`` and ``tdcontrol rt-check``: arguments, outputs and errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tdcontrol import cli

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def test_export_c_writes_the_files_with_the_gains_given(tmp_path, capsys):
    out = tmp_path / "c"
    assert cli.main(["export-c", "--controller", "cntsm", "--joints", "3", "--dt", "0.002",
                     "--set", "rho1=[1.0,2.0,3.0]", "--set", "on_bad_measurement=hold",
                     "--set", "tau_max=5", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "replay.c", "tdc_cntsm.c",
                                                     "tdc_cntsm.h"]
    text = capsys.readouterr().out
    assert "tdc_cntsm:" in text and "cc -std=c99 -O2 -Wall -Wextra -Werror" in text
    header = (out / "tdc_cntsm.h").read_text()
    assert "#define TDC_CNTSM_N 3 " in header and "#define TDC_CNTSM_DT 0.002 " in header
    source = (out / "tdc_cntsm.c").read_text()
    assert f"{2.0.hex()} /* 2.0 */, {3.0.hex()} /* 3.0 */}}, /* rho1 */" in source
    assert 'on_bad_measurement = "hold"' in source


def test_export_c_from_a_run_file_takes_its_controller(tmp_path, capsys):
    out = tmp_path / "c"
    config = str(EXAMPLES / "case1-step-disturbance.toml")
    # The paper's arm has no torque limit: a motor controller without one is refused.
    assert cli.main(["export-c", "--config", config, "--out", str(out)]) == 2
    assert "--unlimited" in capsys.readouterr().err
    assert not out.exists()
    assert cli.main(["export-c", "--config", config, "--unlimited", "--out", str(out)]) == 0
    assert f"{30.0.hex()} /* 30.0 */, {30.0.hex()} /* 30.0 */}}, /* eta */" in (
        out / "tdc_antsm.c").read_text()  # the file's eta = 30
    assert cli.main(["export-c", "--config", str(EXAMPLES / "case1-step-disturbance.toml"),
                     "--joints", "7", "--out", str(out)]) == 2
    assert capsys.readouterr().err.splitlines()[-1] == (
        "tdcontrol: error: export-c: --joints 7 does not match the run file's 2 joints "
        "(see 'tdcontrol export-c --help')")


@pytest.mark.parametrize("argv, message", [
    (["--out", "x"], "export-c: give --controller NAME or --config RUN.toml"),
    (["--controller", "antsm", "--set", "etaa=3", "--out", "x"],
     "export_c.params: unknown parameter 'etaa'"),
    (["--controller", "computed-torque", "--out", "x"],
     "argument --controller: 'computed-torque' is model-based (handed a model of the arm), "
     "which the C export and rt-check do not carry; valid: antsm, cntsm, ntsm, tdc, pid, "
     "tde-sta (the model-free ones) (see 'tdcontrol export-c --help')"),
    (["--controller", "pd-ndob", "--out", "x"], "argument --controller: 'pd-ndob' is model-based"),
    (["--controller", "pidd", "--out", "x"],
     "argument --controller: unknown controller 'pidd'; valid: antsm, cntsm, ntsm, tdc, pid, "
     "tde-sta (did you mean 'pid'?)"),
    (["--controller", "pid", "--set", "M_bar=0.1", "--out", "x"],
     "export_c.params: unknown parameter 'M_bar'"),
    (["--controller", "antsm", "--set", "eta", "--out", "x"], "--set must be KEY=VALUE"),
    (["--controller", "antsm", "--set", "a=2.5", "--out", "x"],
     "ANTSM.a must be in (1, 2), got 2.5"),
])
def test_export_c_errors_are_one_line(argv, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["export-c", *argv]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("tdcontrol: error: ") and message in err[0]


# -- the model-free baselines (docs/baselines.md) ------------------------------------------------

#: ``--set`` items per baseline: a gain of its own, per joint, and a torque limit the run reaches.
BASELINE_SETS = {"pid": {"Kp": [400.0, 250.0], "Ki": 800.0, "tau_max": 3.0},
                 "tde-sta": {"lam": 12.0, "k2": [3.0, 2.5], "tau_max": 3.0}}


def _sets(gains: dict) -> list[str]:
    return [w for key, val in gains.items() for w in ("--set", f"{key}={val}")]


@pytest.mark.slow
@pytest.mark.parametrize("name", list(BASELINE_SETS))
def test_export_c_of_a_baseline_computes_what_step_computes(name, tmp_path, capsys):
    """``export-c --controller pid`` (``tde-sta``) with ``--set`` gains writes C that builds
    strictly and replays a closed-loop log to the torques of ``Controller.step``, bit for
    bit."""
    from types import SimpleNamespace

    from test_export_c import CC, build, log_of, parse, python_torques, run_replay

    from tdcontrol.controllers import registry
    from tdcontrol.deploy.export_c import replay_input

    if CC is None:
        pytest.skip("no C compiler")
    out = tmp_path / "c"
    assert cli.main(["export-c", "--controller", name, *_sets(BASELINE_SETS[name]),
                     "--out", str(out)]) == 0
    prefix = "tdc_" + name.replace("-", "_")
    assert f"{prefix}:" in capsys.readouterr().out

    def make():
        return registry.build(name, 2, **BASELINE_SETS[name])

    t, q, dq, ref = log_of(make(), 2, seconds=0.3, noise=1e-4)
    exe = build(SimpleNamespace(source=out / f"{prefix}.c", replay=out / "replay.c"), tmp_path)
    done = run_replay(exe, replay_input(t, q, dq, ref[:, 0], ref[:, 1], ref[:, 2]))
    assert done.returncode == 0, done.stderr
    c_tau, py_tau = parse(done.stdout, 2), python_torques(make(), t, q, dq, ref)
    np.testing.assert_array_equal(c_tau, py_tau)
    assert np.max(np.abs(py_tau)) == 3.0  # the limit was reached


def test_export_c_takes_a_baseline_from_a_run_file(tmp_path, capsys):
    run_file = tmp_path / "pid.toml"
    run_file.write_text('case = 1\n[controller]\nname = "pid"\nKp = 400.0\ntau_max = 60.0\n')
    out = tmp_path / "c"
    assert cli.main(["export-c", "--config", str(run_file), "--set", "Kd=[40.0,20.0]",
                     "--out", str(out)]) == 0
    source = (out / "tdc_pid.c").read_text()
    assert f"{400.0.hex()} /* 400.0 */, {400.0.hex()} /* 400.0 */}}, /* Kp */" in source
    assert f"{40.0.hex()} /* 40.0 */, {20.0.hex()} /* 20.0 */}}, /* Kd */" in source
    # A model-based baseline named by the file is refused by name, in one line.
    run_file.write_text('case = 1\n[controller]\nname = "pd-gravity"\ntau_max = 60.0\n')
    capsys.readouterr()
    assert cli.main(["export-c", "--config", str(run_file), "--out", str(tmp_path / "d")]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(f"tdcontrol: error: export-c: {run_file}: the [controller] "
                           "'pd-gravity' is model-based")
    assert not (tmp_path / "d").exists()


def test_export_c_and_rt_check_offer_what_the_export_writes(capsys):
    """Both commands take every controller the C export writes, the registry's model-free
    ones, and the completion script offers them."""
    from tdcontrol.cli._common import exportable_controllers
    from tdcontrol.controllers import registry
    from tdcontrol.deploy.export_c import EXPORTABLE

    names = exportable_controllers()
    assert names == ("antsm", "cntsm", "ntsm", "tdc", "pid", "tde-sta")
    assert set(names) == set(EXPORTABLE) == set(registry.names(model_free=True,
                                                               comparison=None))
    assert cli.main(["completion", "bash"]) == 0
    script = capsys.readouterr().out
    offer = f'--controller) COMPREPLY=($(compgen -W "{" ".join(names)}" -- "$cur")); return;;'
    for command in ("export-c", "rt-check"):
        block = script.split(f"        {command})\n", 1)[1].split("opts=", 1)[0]
        assert offer in block, command


def test_rt_check_runs_a_baseline(capsys):
    assert cli.main(["rt-check", "--controller", "pid", "--rate", "1000", "--duration",
                     "0.02", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["controller"] == "pid" and doc["samples"] == 20 and doc["status"] == "ok"
    assert cli.main(["rt-check", "--controller", "pd-gravity", "--duration", "0.02"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("tdcontrol: error: argument --controller: 'pd-gravity' is "
                           "model-based")


def test_rt_check_json_and_figure(tmp_path, capsys):
    figure = tmp_path / "rt.png"
    assert cli.main(["rt-check", "--controller", "tdc", "--rate", "1000", "--duration",
                     "0.02", "--json", "--figure", str(figure)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {"period_us", "step_us", "missed"} <= set(doc)
    assert set(doc["step_us"]) == {"p50", "p99", "p99.9", "max"}
    assert doc["samples"] == 20 and doc["controller"] == "tdc" and doc["n"] == 2
    assert figure.stat().st_size > 0
    assert cli.main(["rt-check", "--duration", "0.01"]) == 0
    assert "deadline misses" in capsys.readouterr().out


def test_rt_check_errors_are_one_line(capsys):
    assert cli.main(["rt-check", "--rate", "200000", "--duration", "0.1"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "tdcontrol: error: rt_check.rate must be in (0, 100000], got 200000"]
    assert cli.main(["rt-check", "--joints", "3", "--duration", "0.1"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "tdcontrol: error: rt-check: no plant of the catalogue has 3 joints (two-link: 2, ur5: "
        "6, panda and iiwa: 7); give --joints 2, 6 or 7, or --robot NAME (see 'tdcontrol "
        "rt-check --help')"]


def test_rt_check_bounds_the_samples_before_running(capsys):
    import importlib

    cli_module = importlib.import_module("tdcontrol.cli.rt_check")
    lib_module = importlib.import_module("tdcontrol.deploy.rt_check")
    assert cli_module.MAX_SAMPLES == lib_module.MAX_SAMPLES
    assert cli.main(["rt-check", "--duration", "1e9"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "tdcontrol: error: rt-check: --duration 1e+09 at --rate 1000 Hz is 1000000000000 "
        "samples; at most 1000000 (--duration <= 1000) (see 'tdcontrol rt-check --help')"]


@pytest.mark.parametrize("option", ["--robot", "--plant"])
@pytest.mark.parametrize("plant, joints", [("panda", "2"), ("two-link", "7"), ("ur5", "7")])
def test_rt_check_joints_must_match_the_plant(option, plant, joints, capsys):
    assert cli.main(["rt-check", option, plant, "--joints", joints,
                     "--duration", "0.01"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(
        f"tdcontrol: error: rt-check: --joints {joints} does not match --robot {plant}, which "
        "has ")


@pytest.mark.parametrize("option", ["--robot", "--plant"])
def test_rt_check_joints_matching_the_plant_runs(option, capsys):
    assert cli.main(["rt-check", option, "two-link", "--joints", "2",
                     "--duration", "0.01", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["n"] == 2 and doc["plant"] == "two-link"
    assert doc["verdict"].startswith("completed, ") and doc["met"] == (doc["missed"] == 0)


def _fake_rt_check(monkeypatch, missed, status="ok"):
    """``rt-check`` whose measurement is ``missed`` deadline misses out of 10 samples."""
    import tdcontrol.deploy
    from tdcontrol.deploy import RtCheckResult

    def fake(controller, **kwargs):
        empty = np.zeros(0)
        return RtCheckResult(controller, "two-link", 2, 1000.0, 10, empty, empty, empty,
                             empty, missed, status=status)

    monkeypatch.setattr(tdcontrol.deploy, "rt_check", fake)


@pytest.mark.parametrize("missed, strict, status", [(0, False, 0), (0, True, 0),
                                                    (3, False, 0), (3, True, 1)])
def test_rt_check_strict_fails_on_a_missed_deadline(missed, strict, status, monkeypatch,
                                                   capsys):
    _fake_rt_check(monkeypatch, missed)
    argv = ["rt-check", "--duration", "0.01", *(["--strict"] if strict else [])]
    assert cli.main(argv) == status
    captured = capsys.readouterr()
    head = captured.out.splitlines()[0]
    assert head.endswith("(completed, 3 deadlines missed)" if missed else
                         "(completed, no deadline missed)")
    assert captured.err == ("tdcontrol: rt-check --strict: 3 of 10 deadlines missed\n"
                            if status else "")


def test_rt_check_that_stopped_early_exits_1(monkeypatch, capsys):
    _fake_rt_check(monkeypatch, 0, "stopped at sample 4: the plant state became non-finite")
    assert cli.main(["rt-check", "--duration", "0.01", "--json"]) == 1
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert doc["met"] is False and doc["verdict"].startswith("stopped at sample 4")
    assert captured.err == ("tdcontrol: warning: rt-check stopped at sample 4: the plant state "
                            "became non-finite\n")


@pytest.mark.slow
def test_rt_check_figure_in_a_directory_is_written_inside_it(tmp_path, capsys):
    assert cli.main(["rt-check", "--duration", "0.01", "--quiet", "--figure",
                     str(tmp_path)]) == 0
    assert (tmp_path / "rt-check.png").stat().st_size > 0
    assert not tmp_path.with_suffix(".png").exists()
    assert cli.main(["rt-check", "--duration", "0.01", "--quiet", "--figure",
                     str(tmp_path / "plain")]) == 0
    assert (tmp_path / "plain.png").stat().st_size > 0


@pytest.mark.parametrize("name, message", [
    ("rt.pdf", "rt-check: --figure writes a PNG: give FILE.png or a directory, got "),
    ("file/rt.png", "is not a directory"),
])
def test_rt_check_bad_figure_is_refused_before_the_run(name, message, tmp_path, capsys):
    (tmp_path / "file").write_text("")
    assert cli.main(["rt-check", "--duration", "1000", "--figure", str(tmp_path / name)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and message in err[0]


def test_rt_check_header_says_whether_deadlines_were_missed():
    from tdcontrol.deploy import RtCheckResult

    def result(missed, status="ok"):
        empty = np.zeros(0)
        return RtCheckResult("tdc", "two-link", 2, 1000.0, 10, empty, empty, empty, empty,
                             missed, status=status)

    assert "10 samples (completed, no deadline missed)" in result(0).text()
    assert "10 samples (completed, 3 deadlines missed)" in result(3).text()
    assert "(completed, 1 deadline missed)" in result(1).text()
    assert "(ok)" not in result(3).text()
    stopped = result(2, "stopped at sample 10: the plant state became non-finite")
    assert stopped.text().splitlines()[0].endswith(
        "(stopped at sample 10: the plant state became non-finite, 2 deadlines missed before)")


def test_export_c_robot_gives_the_joints_and_the_torque_limits(tmp_path, capsys):
    pytest.importorskip("mujoco")
    from tdcontrol.plants import robots

    try:
        limit = robots.load("ur5").torque_limit
    except ImportError as exc:  # MissingDependency: example-robot-data is absent
        pytest.skip(str(exc))
    out = tmp_path / "ur5"
    assert cli.main(["export-c", "--controller", "antsm", "--robot", "ur5", "--out",
                     str(out)]) == 0
    captured = capsys.readouterr()
    assert "#define TDC_ANTSM_N 6 " in (out / "tdc_antsm.h").read_text()
    source = (out / "tdc_antsm.c").read_text()
    assert ", ".join(f"{x.hex()} /* {x} */" for x in map(float, limit)) + "}, /* tau_max */" in (
        source)
    # The default M_bar is the paper's small arm's: the warning says how to choose one.
    assert "tdcontrol: warning: export-c --robot ur5: M_bar is the controller's default" in (
        captured.err)
    # --set tau_max overrides the model's limits.
    assert cli.main(["export-c", "--controller", "tdc", "--robot", "ur5", "--set",
                     "tau_max=10", "--set", "M_bar=0.5", "--out", str(tmp_path / "t")]) == 0
    assert capsys.readouterr().err == ""
    assert f"{{{', '.join([f'{10.0.hex()} /* 10.0 */'] * 6)}}}, /* tau_max */" in (
        tmp_path / "t" / "tdc_tdc.c").read_text()


def test_export_c_robot_two_link_has_two_joints_and_no_limit(tmp_path, capsys):
    out = tmp_path / "c"
    assert cli.main(["export-c", "--controller", "tdc", "--robot", "two-link", "--out",
                     str(out)]) == 2
    assert "--unlimited" in capsys.readouterr().err and not out.exists()
    assert cli.main(["export-c", "--controller", "tdc", "--robot", "two-link", "--unlimited",
                     "--out", str(out)]) == 0
    assert "#define TDC_TDC_N 2 " in (out / "tdc_tdc.h").read_text()


@pytest.mark.parametrize("argv, message", [
    (["--robot", "panda", "--joints", "6"],
     "export-c: --joints 6 does not match --robot panda, which has 7 joints (leave --joints "
     "out)"),
    (["--robot", "ur5", "--config", str(EXAMPLES / "case1-step-disturbance.toml")],
     "export-c: --robot and --config both choose the plant: give one"),
    (["--robot", "ur55"], "argument --robot: unknown robot 'ur55'; valid: two-link, panda, "
                          "ur5, iiwa (did you mean 'ur5'?)"),
])
def test_export_c_robot_errors_are_one_line(argv, message, tmp_path, capsys):
    assert cli.main(["export-c", "--controller", "tdc", *argv, "--out",
                     str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("tdcontrol: error: ") and message in err[0]


def test_rt_check_space_task_times_the_task_space_form(capsys):
    assert cli.main(["rt-check", "--space", "task", "--controller", "antsm", "--duration",
                     "0.02", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert (doc["controller"], doc["space"], doc["compiled_step"]) == ("task-antsm", "task",
                                                                        True)
    assert np.isfinite(doc["task_error_m"]["max"]) and doc["samples"] == 20
    assert cli.main(["rt-check", "--space", "task", "--controller", "pid", "--duration",
                     "0.02"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "rt-check: --space task takes --controller antsm, cntsm, ntsm, " \
                             "tdc (the model-free task-space forms), got 'pid'" in err[0]
