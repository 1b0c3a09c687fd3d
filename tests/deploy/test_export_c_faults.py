"""The C99 export on every fault path: hostile logs replay to the return codes and torques of
``Controller.step`` under both bad-measurement policies, the build settings that would break
it are refused, the replay reads line by line, and ``export_c`` validates before writing.

Each controller is compiled once for the module (``replays``), with the sanitizers on."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol import cli
from tdcontrol.deploy import export_c
from tdcontrol.deploy.export_c import DEFAULT_MAX_HELD, replay_input
from tdcontrol.errors import MeasurementError, ParameterError, ParameterTypeError

# Subprocesses, figures, C builds or long runs: outside the quick subset (README).
pytestmark = pytest.mark.slow

CC = shutil.which("gcc") or shutil.which("cc")
CXX = shutil.which("g++") or shutil.which("c++")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler")
STRICT = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-ffp-contract=off"]
SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all"]

# The return codes of tdc_NAME_step (the generated header's).
OK, BAD_MEASUREMENT, HELD, BAD_ARGUMENT, BAD_REFERENCE, NOT_FINITE, HOLD_EXPIRED = range(7)

FULL = np.array([[0.05, 0.01, 0.0], [0.01, 0.06, 0.01], [0.0, 0.01, 0.04]])

#: The controllers replayed (name: (joints, factory)): both policies, limited or not, the
#: filter and a delay of several samples, a full M_bar, sign switching and a continuous joint.
FAULT_CASES = {
    "antsm-raise": (2, lambda: tc.ANTSM(2, tau_max=20.0)),
    "antsm-hold-filter-L2": (2, lambda: tc.ANTSM(2, tau_max=[20.0, 10.0], accel_cutoff=40.0,
                                                 L=0.002, on_bad_measurement="hold")),
    "tdc-hold-unlimited": (2, lambda: tc.TDC(2, on_bad_measurement="hold")),
    "cntsm-raise-full-mbar": (3, lambda: tc.CNTSM(3, M_bar=FULL, tau_max=5.0)),
    "antsm-sign-hold-continuous": (2, lambda: tc.ANTSM(
        2, switching="sign", tau_max=15.0, on_bad_measurement="hold",
        continuous_joints=[True, False])),
    "ntsm-raise-unlimited": (2, lambda: tc.NTSM(2)),
    # the model-free baseline with a TDE: its super-twisting integral is state to undo
    "tde-sta-hold": (2, lambda: tc.controllers.build("tde-sta", 2, tau_max=[20.0, 10.0],
                                                     on_bad_measurement="hold")),
    "pid-raise": (2, lambda: tc.controllers.build("pid", 2, tau_max=[30.0, 20.0])),
}


@pytest.fixture(scope="module")
def replays(tmp_path_factory):
    """Every controller of :data:`FAULT_CASES` exported and its replay built, once."""
    if CC is None:
        pytest.skip("no C compiler")
    root = tmp_path_factory.mktemp("faults")
    exes = {}
    for name, (_n, make) in FAULT_CASES.items():
        ctrl = make()
        ex = export_c(ctrl, root / name, unlimited=ctrl.tau_max is None)
        exe = root / name / "replay"
        done = subprocess.run([CC, *STRICT, *SANITIZE, str(ex.source), str(ex.replay), "-lm",
                               "-o", str(exe)], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        exes[name] = (ex, exe)
    return exes


def hostile_log(n, *, measured, samples=90, seed=3):
    """A short log of ``n`` joints with faults on chosen lines: a NaN and an infinite first
    sample (no start-up yet), non-finite and huge references, huge and tiny measurements, a
    NaN measured velocity, a short run of bad samples and, last, a run longer than the hold
    bound."""
    dt = 1e-3
    t = np.arange(samples) * dt
    traj = tc.Sinusoid(0.4, 0.5, offset=0.2, n=n)
    q_d, dq_d, ddq_d = traj.sample(t)
    rng = np.random.default_rng(seed)
    q = q_d + 0.02 * np.sin(7.0 * t)[:, None] + 1e-4 * rng.standard_normal(q_d.shape)
    dq = dq_d + 1e-3 * rng.standard_normal(q_d.shape) if measured else None
    ref = np.stack([q_d, dq_d, ddq_d], axis=1)
    q[0, 0] = np.nan                  # a NaN first sample: nothing to start from
    q[1, n - 1] = -np.inf             # and an infinite one
    ref[10, 2, 0] = np.nan            # ddq_d
    ref[12, 1, n - 1] = np.inf        # dq_d
    ref[14, 0, 0] = -np.inf           # q_d
    q[20, 0] = 1e300                  # huge measurements: the law overflows
    q[22, n - 1] = -1e308
    q[24, 0] = 1e150
    ref[26, 2, 0] = 1e308             # huge but finite references
    ref[28, 0, n - 1] = 1e300
    q[30, 0] = 5e-324                 # tiny: fine
    if measured:
        dq[32, 0] = np.nan
        dq[34, n - 1] = 1e300
    q[40:46, 0] = np.nan              # six bad samples in a row
    q[70:, n - 1] = np.nan            # more than the hold bound, to the end
    return t, q, dq, ref


def python_codes(ctrl, t, q, dq, ref, max_held=DEFAULT_MAX_HELD):
    """The return code and torque of each sample from ``Controller.step`` on a fresh
    controller (no reset, as the replay), the C's bound on held samples applied on top:
    its exceptions as the C's codes, the torque NaN where it gives none. A ``dq`` row of all
    NaN is "no velocity measured", as in the replay's input."""
    n = q.shape[1]
    codes, taus = [], []
    run, expired = 0, False
    for k in range(len(t)):
        tau = np.full(n, np.nan)
        if expired:
            codes.append(HOLD_EXPIRED)
            taus.append(tau)
            continue
        dq_k = None if dq is None or np.all(np.isnan(dq[k])) else dq[k]
        before = ctrl.bad_measurements
        try:
            out = ctrl.step(t[k], q[k], dq_k, ref[k])
        except MeasurementError as exc:
            code = NOT_FINITE if "floating-point range" in str(exc) else BAD_MEASUREMENT
        except ParameterError as exc:  # reset(q0) on the first sample, or the reference
            code = BAD_MEASUREMENT if exc.name == "q0" else BAD_REFERENCE
        else:
            code = HELD if ctrl.bad_measurements > before else OK
            tau = out.copy()
        if code == HELD:
            if run >= max_held:
                code, expired, tau = HOLD_EXPIRED, True, np.full(n, np.nan)
            else:
                run += 1
        elif code == OK:
            run = 0
        codes.append(code)
        taus.append(tau)
    return np.array(codes), np.array(taus)


def c_codes(exe, t, q, dq, ref):
    """The return codes and torques of ``replay --codes`` on the same samples."""
    text = replay_input(t, q, dq, ref[:, 0], ref[:, 1], ref[:, 2])
    done = subprocess.run([str(exe), "--codes"], input=text, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    rows = np.array([[float(x) for x in line.split()] for line in done.stdout.splitlines()])
    return rows[:, 0].astype(int), rows[:, 1:]


@needs_cc
@pytest.mark.parametrize("measured", [False, True], ids=["differences", "measured-dq"])
@pytest.mark.parametrize("case", list(FAULT_CASES))
def test_hostile_log_gives_the_codes_and_torques_of_python(case, measured, replays):
    """Every line of a hostile log: the same return code as ``Controller.step`` (its
    exception, or a held sample) and the same torque to the last bit, under both policies;
    no OK or held torque is non-finite or beyond the limit."""
    n, make = FAULT_CASES[case]
    _ex, exe = replays[case]
    t, q, dq, ref = hostile_log(n, measured=measured)
    c_code, c_tau = c_codes(exe, t, q, dq, ref)
    ctrl = make()
    py_code, py_tau = python_codes(ctrl, t, q, dq, ref)
    np.testing.assert_array_equal(c_code, py_code)
    np.testing.assert_array_equal(c_tau, py_tau)
    written = np.isin(c_code, (OK, HELD))
    assert np.all(np.isfinite(c_tau[written])) and np.all(np.isnan(c_tau[~written]))
    if ctrl.tau_max is not None:
        assert np.all(np.abs(c_tau[written]) <= ctrl.tau_max)
    assert c_code[0] == c_code[1] == BAD_MEASUREMENT and c_code[2] == OK  # start-up at line 3
    if ctrl.on_bad_measurement == "hold":
        assert set(c_code) == {OK, BAD_MEASUREMENT, HELD, HOLD_EXPIRED}
        first_expired = int(np.argmax(c_code == HOLD_EXPIRED))
        assert first_expired == 70 + DEFAULT_MAX_HELD and np.all(c_code[first_expired:] == 6)
    else:
        assert {OK, BAD_MEASUREMENT, BAD_REFERENCE} <= set(c_code) <= {
            OK, BAD_MEASUREMENT, BAD_REFERENCE, NOT_FINITE}
        if tc.ANTSM in type(ctrl).__mro__ or ctrl.name in ("ntsm", "cntsm"):
            assert NOT_FINITE in c_code  # q = 1e300 overflows the sliding variable


@needs_cc
def test_a_refused_sample_leaves_the_state_unchanged(replays):
    """A log with a NaN reference, a huge measurement and a NaN first sample, against the same
    log without those lines: the torques of every other line are identical (``raise``)."""
    _ex, exe = replays["antsm-raise"]
    t, q, _dq, ref = hostile_log(2, measured=False, samples=40)
    q[40:] = 0.0
    bad = [0, 1, 10, 12, 14, 20, 22]
    c_code, c_tau = c_codes(exe, t, q, None, ref)
    assert np.all(c_code[bad] != OK) and np.all(np.isnan(c_tau[bad]))
    keep = np.setdiff1d(np.arange(len(t)), bad)
    clean_code, clean_tau = c_codes(exe, t[keep], q[keep], None, ref[keep])
    assert np.all(clean_code == OK)
    np.testing.assert_array_equal(c_tau[keep], clean_tau)


@needs_cc
def test_without_codes_the_replay_stops_at_the_first_refused_sample(replays):
    _ex, exe = replays["antsm-raise"]
    t, q, _dq, ref = hostile_log(2, measured=False, samples=40)
    q[:2] = 0.1  # a good start
    text = replay_input(t, q, None, ref[:, 0], ref[:, 1], ref[:, 2])
    done = subprocess.run([str(exe)], input=text, capture_output=True, text=True)
    assert done.returncode == 3
    assert "line 11 (t = 0.01" in done.stderr and "non-finite reference" in done.stderr
    assert len(done.stdout.splitlines()) == 10


@needs_cc
def test_hold_is_bounded_then_an_error_until_reset(replays):
    """``hold`` repeats the last torque for TDC_NAME_MAX_HELD consecutive samples, then
    returns HOLD_EXPIRED for good; a good sample in between restarts the count."""
    ex, exe = replays["tdc-hold-unlimited"]
    assert f"#define TDC_TDC_MAX_HELD {DEFAULT_MAX_HELD} " in ex.header.read_text()
    t, q, _dq, ref = hostile_log(2, measured=False, samples=60)
    q[:] = 0.2
    q[5:5 + DEFAULT_MAX_HELD, 0] = np.nan            # exactly the bound: all held
    q[30:30 + DEFAULT_MAX_HELD + 1, 1] = np.inf      # one more: expired
    code, tau = c_codes(exe, t, q, None, ref)
    assert np.all(code[5:5 + DEFAULT_MAX_HELD] == HELD)
    np.testing.assert_array_equal(tau[5:5 + DEFAULT_MAX_HELD], np.repeat(tau[4:5], 10, 0))
    assert code[5 + DEFAULT_MAX_HELD] == OK and np.all(code[30:30 + DEFAULT_MAX_HELD] == HELD)
    assert np.all(code[30 + DEFAULT_MAX_HELD:] == HOLD_EXPIRED)  # good samples too


def test_max_held_is_exported_and_checked(tmp_path):
    ex = export_c("tdc", tmp_path / "a", params={"on_bad_measurement": "hold"}, unlimited=True,
                  max_held=3)
    assert "#define TDC_TDC_MAX_HELD 3 " in ex.header.read_text() and ex.max_held == 3
    with pytest.raises(ParameterError, match=r"export_c.max_held must be an integer in"):
        export_c("tdc", tmp_path / "b", unlimited=True, max_held=0)
    with pytest.raises(ParameterTypeError, match="export_c.max_held must be an integer"):
        export_c("tdc", tmp_path / "b", unlimited=True, max_held=2.5)
    assert not (tmp_path / "b").exists()


PROBE = r"""
#include <math.h>
#include <stdio.h>
#include "tdc_antsm.h"

int main(void)
{
    tdc_antsm_state st;
    double q[2] = {0.1, -0.2}, qd[2] = {0.15, -0.1}, dqd[2] = {0.5, 0.2}, ddqd[2] = {1.0, -1.0};
    double bad[2] = {NAN, 0.0}, tau[2];
    int k, code;
    tdc_antsm_init(&st);
    printf("%d %d %d\n", tdc_antsm_reset(&st, bad), tdc_antsm_reset(0, q),
           tdc_antsm_reset(&st, 0));
    printf("%d %d %d\n", tdc_antsm_step(&st, 0, 0, qd, dqd, ddqd, tau),
           tdc_antsm_step(0, q, 0, qd, dqd, ddqd, tau),
           tdc_antsm_step(&st, q, 0, qd, dqd, ddqd, 0));
    for (k = 0; k < 6; ++k) {
        if (k == 3) st.samples = 0; /* what a 32-bit counter shows after 49.7 days at 1 kHz */
        code = tdc_antsm_step(&st, q, 0, qd, dqd, ddqd, tau);
        printf("%d %.17g %.17g\n", code, tau[0], tau[1]);
        q[0] += 0.001;
        q[1] -= 0.002;
    }
    return 0;
}
"""


@needs_cc
def test_null_arguments_a_bad_reset_and_a_wrapped_counter(replays, tmp_path):
    """``reset`` refuses a non-finite ``q0`` and NULL; ``step`` refuses NULL arrays; a sample
    counter back at 0 does not restart the controller (the first sample has its own flag)."""
    ex, _exe = replays["antsm-raise"]
    probe = tmp_path / "probe.c"
    probe.write_text(PROBE)
    exe = tmp_path / "probe"
    done = subprocess.run([CC, *STRICT, *SANITIZE, f"-I{ex.header.parent}", str(probe),
                           str(ex.source), "-lm", "-o", str(exe)], capture_output=True,
                          text=True)
    assert done.returncode == 0, done.stderr
    lines = subprocess.run([str(exe)], capture_output=True, text=True,
                           check=True).stdout.splitlines()
    assert lines[0].split() == [str(BAD_MEASUREMENT), str(BAD_ARGUMENT), str(BAD_ARGUMENT)]
    assert lines[1].split() == [str(BAD_ARGUMENT)] * 3
    rows = np.array([[float(x) for x in line.split()] for line in lines[2:]])
    assert np.all(rows[:, 0] == OK)
    ctrl = FAULT_CASES["antsm-raise"][1]()
    q = np.array([0.1, -0.2])
    ref = np.array([[0.15, -0.1], [0.5, 0.2], [1.0, -1.0]])
    py = []
    for _ in range(6):
        py.append(ctrl.step(0.0, q.copy(), None, ref).copy())
        q += [0.001, -0.002]
    np.testing.assert_array_equal(rows[:, 1:], np.array(py))


@needs_cc
@pytest.mark.parametrize("flags", [["-O3", "-ffast-math"], ["-Ofast"],
                                   ["-O2", "-ffinite-math-only"]])
def test_builds_that_drop_the_finiteness_checks_are_refused(flags, replays, tmp_path):
    ex, _exe = replays["antsm-raise"]
    done = subprocess.run([CC, "-std=c99", *flags, "-c", str(ex.source), "-o",
                           str(tmp_path / "x.o")], capture_output=True, text=True)
    assert done.returncode != 0
    assert "#error" in done.stderr and "must not be built with -ffast-math" in done.stderr
    plain = subprocess.run([CC, "-std=c99", "-O3", "-c", str(ex.source), "-o",
                            str(tmp_path / "y.o")], capture_output=True, text=True)
    assert plain.returncode == 0, plain.stderr


@needs_cc
@pytest.mark.skipif(CXX is None, reason="no C++ compiler")
def test_the_header_links_from_cpp_without_a_wrapper(replays, tmp_path):
    ex, _exe = replays["antsm-raise"]
    main = tmp_path / "main.cpp"
    main.write_text('#include "tdc_antsm.h"\n#include <cstdio>\n'
                    "int main() {\n  tdc_antsm_state st;\n  tdc_antsm_init(&st);\n"
                    "  double q[2] = {0.1, 0.2}, z[2] = {0.0, 0.0}, tau[2];\n"
                    "  int code = tdc_antsm_step(&st, q, nullptr, q, z, z, tau);\n"
                    '  std::printf("%d %.17g\\n", code, tau[0]);\n  return code;\n}\n')
    obj = tmp_path / "ctrl.o"
    subprocess.run([CC, *STRICT, "-c", str(ex.source), "-o", str(obj)], check=True)
    exe = tmp_path / "cpp"
    done = subprocess.run([CXX, "-std=c++17", "-Wall", "-Wextra", "-Werror",
                           f"-I{ex.header.parent}", str(main), str(obj), "-lm", "-o", str(exe)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert subprocess.run([str(exe)], capture_output=True, text=True).stdout.startswith("0 ")


def test_the_source_and_readme_state_the_build_settings(replays):
    ex, _exe = replays["antsm-raise"]
    source, header, readme = (ex.source.read_text(), ex.header.read_text(),
                              ex.readme.read_text())
    assert "#if defined(__FAST_MATH__)" in source and "__FINITE_MATH_ONLY__" in source
    assert "unsigned long long samples;" in header and "int first;" in header
    assert '#ifdef __cplusplus\nextern "C" {' in header
    for text in ("-msse2 -mfpmath=sse", "-ffp-contract=off", "`#error`", "-ffast-math",
                 "-Ofast", "Every fault path", "TDC_ANTSM_NOT_FINITE"):
        assert text in readme, text


# -- the replay's input -------------------------------------------------------------------------

def good_line(n=2):
    return " ".join(["0.0"] + ["0.1"] * n + ["nan"] * n + ["0.0"] * (3 * n))


@needs_cc
@pytest.mark.parametrize("text, line, got", [
    ("".join(f"{k} 0.1 nan 0 0 0\n" for k in range(11)), 1, 6),  # a 1-joint log
    (good_line() + "\n" + " ".join(["0"] * 10) + "\n" + good_line() + "\n", 2, 10),
    (good_line() + "\n" + good_line() + " 7\n", 2, 12),
    (good_line() + "\n" + good_line() + "\n" + good_line() + " " + good_line() + "\n", 3, 22),
])
def test_replay_reads_line_by_line(text, line, got, replays):
    """A line with another number of columns is an error naming it and the count expected,
    whatever the total count of numbers; the samples before it are replayed."""
    _ex, exe = replays["antsm-raise"]
    done = subprocess.run([str(exe)], input=text, capture_output=True, text=True)
    assert done.returncode == 2
    assert (f"replay: line {line}: expected 1 + 5 x 2 = 11 numbers (t q dq q_d dq_d ddq_d), "
            f"got {got}") in done.stderr
    assert len(done.stdout.splitlines()) == line - 1


@needs_cc
def test_replay_input_errors_and_blank_lines(replays):
    _ex, exe = replays["antsm-raise"]
    run = lambda text, *args: subprocess.run([str(exe), *args], input=text,  # noqa: E731
                                             capture_output=True, text=True)
    ok = run("\n" + good_line() + "\r\n   \n" + good_line())  # CRLF, blanks, no final newline
    assert ok.returncode == 0 and len(ok.stdout.splitlines()) == 2
    bad = run(good_line() + "\n0.0 0.1 abc" + " 0" * 8 + "\n")
    assert bad.returncode == 2 and "line 2: column 3 is not a number" in bad.stderr
    bad = run(good_line().replace("0.1", "0.1x", 1) + "\n")
    assert bad.returncode == 2 and "line 1: column 2 is not a number" in bad.stderr
    long = run("0 " * 100000 + "\n")
    assert long.returncode == 2 and "line 1: longer than" in long.stderr
    usage = run("", "--bogus")
    assert usage.returncode == 2 and "usage: replay [--codes]" in usage.stderr


# -- export_c's own arguments -------------------------------------------------------------------

def test_a_torque_limit_is_required_unless_unlimited(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(ParameterError, match=r"no torque limit; give tau_max .* unlimited=True"):
        export_c("antsm", out)
    with pytest.raises(ParameterError, match=r"unlimited=True, but the controller has tau_max"):
        export_c("antsm", out, params={"tau_max": 5.0}, unlimited=True)
    with pytest.raises(ParameterTypeError, match="export_c.unlimited must be True or False"):
        export_c("antsm", out, unlimited="yes")
    assert not out.exists()
    limited = export_c("antsm", out, params={"tau_max": [5.0, 3.0]})
    assert "p->tau_max[i]" in limited.source.read_text()
    free = export_c("antsm", tmp_path / "free", unlimited=True)
    assert "p->tau_max" not in free.source.read_text()


def test_nothing_is_written_unless_everything_is_valid(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(ParameterError, match="export_c.dt must be a sample period whose rate"):
        export_c("antsm", out, dt=5e-324, params={"tau_max": 5.0})
    assert not out.exists() or list(out.iterdir()) == []
    out.mkdir()
    (out / "README.md").write_text("old")
    with pytest.raises(ParameterError):
        export_c("antsm", out, dt=5e-324, params={"tau_max": 5.0})
    assert [p.name for p in out.iterdir()] == ["README.md"]
    assert (out / "README.md").read_text() == "old"


@pytest.mark.parametrize("kwargs, exc, message", [
    ({"controller": "antsm", "out_dir": None}, ParameterTypeError,
     "export_c.out_dir must be a folder name (str or path), got None"),
    ({"controller": "antsm", "out_dir": 3}, ParameterTypeError, "export_c.out_dir must be"),
    ({"controller": "antsm", "out_dir": b"x"}, ParameterTypeError, "export_c.out_dir must be"),
    ({"controller": "antsm", "out_dir": ""}, ParameterError, "export_c.out_dir must name"),
    ({"controller": "antsm", "out_dir": "x", "params": [1]}, ParameterTypeError,
     "export_c.params must be a mapping"),
    ({"controller": "antsm", "out_dir": "x", "params": "tau_max=3"}, ParameterTypeError,
     "export_c.params must be a mapping"),
])
def test_odd_arguments_are_typed_errors(kwargs, exc, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(exc) as info:
        export_c(kwargs.pop("controller"), kwargs.pop("out_dir"), **kwargs)
    assert message in str(info.value)
    assert list(tmp_path.iterdir()) == []


def test_an_out_dir_that_is_a_file_is_refused(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(ParameterError, match="export_c.out_dir must be a folder"):
        export_c("antsm", tmp_path / "f", unlimited=True)


# -- the command line ---------------------------------------------------------------------------

def test_cli_validates_before_writing_and_requires_a_limit(tmp_path, capsys):
    out = tmp_path / "c"
    assert cli.main(["export-c", "--controller", "antsm", "--set", "tau_max=5",
                     "--dt", "5e-324", "--out", str(out)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "export_c.dt must be a sample period" in err[0]
    assert "internal error" not in err[0] and not out.exists()
    assert cli.main(["export-c", "--controller", "antsm", "--out", str(out)]) == 2
    assert "--unlimited" in capsys.readouterr().err and not out.exists()
    assert cli.main(["export-c", "--controller", "antsm", "--unlimited", "--max-held", "4",
                     "--set", "on_bad_measurement=hold", "--out", str(out)]) == 0
    assert "#define TDC_ANTSM_MAX_HELD 4 " in (out / "tdc_antsm.h").read_text()


@needs_cc
@pytest.mark.parametrize("name", ["it's a $HOME [x]*", "-dash"])
def test_cli_build_command_is_safe_to_paste(name, tmp_path, capsys, monkeypatch):
    """A folder with a space, a quote, a dollar and glob characters, or one that starts with a
    dash: the printed command builds ``replay`` there as it stands."""
    monkeypatch.chdir(tmp_path)
    assert cli.main(["export-c", "--controller", "tdc", "--set", "tau_max=9",
                     f"--out={name}"]) == 0
    build = next(line for line in capsys.readouterr().out.splitlines()
                 if line.startswith("build and check: "))
    command = build.removeprefix("build and check: ")
    done = subprocess.run(command, shell=True, capture_output=True, text=True)
    assert done.returncode == 0, (command, done.stderr)
    assert (tmp_path / name / "replay").exists()


@pytest.mark.robots
def test_cli_takes_the_limit_of_the_model(tmp_path, capsys):
    """A run file on a robot of the catalogue without a tau_max: the model's effort limits."""
    pytest.importorskip("mujoco")
    from tdcontrol.plants import robots

    run = tmp_path / "run.toml"
    run.write_text('[plant]\nkind = "robot"\nname = "panda"\n\n[run]\nduration = 1.0\n\n'
                   '[controller]\nname = "tdc"\n\n[trajectory]\nkind = "sinusoid"\n'
                   'amplitude = 0.1\nfrequency = 0.5\n')
    out = tmp_path / "c"
    code = cli.main(["export-c", "--config", str(run), "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    limit = robots.load("panda").torque_limit
    source = (out / "tdc_tdc.c").read_text()
    assert ", ".join(f"{float(x).hex()} /* {float(x)!r} */" for x in limit) in source
