"""The C99 export: it compiles cleanly and replays simulator logs to the same torques as
``Controller.step``, bit for bit (built with ``-ffp-contract=off``: no fused multiply-adds)."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol.controllers import laws, registry
from tdcontrol.deploy import export_c
from tdcontrol.deploy.export_c import replay_input
from tdcontrol.errors import MeasurementError, ParameterError, ParameterTypeError

# Subprocesses, figures, C builds or long runs: outside the quick subset (README).
pytestmark = pytest.mark.slow

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler")
STRICT = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-ffp-contract=off"]
SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all"]


def export(ctrl, out, **kw):
    """``export_c`` of a controller object, ``unlimited`` when it has no torque limit (the
    agreement tests cover both)."""
    return export_c(ctrl, out, unlimited=ctrl.tau_max is None, **kw)


def build(export, tmp_path, flags=STRICT + SANITIZE):
    exe = tmp_path / "replay"
    cmd = [CC, *flags, str(export.source), str(export.replay), "-lm", "-o", str(exe)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return exe


def run_replay(exe, text):
    return subprocess.run([str(exe)], input=text, capture_output=True, text=True)


def parse(stdout, n):
    rows = [[float(x) for x in line.split()] for line in stdout.splitlines()]
    return np.array(rows).reshape(-1, n)


def python_torques(ctrl, t, q, dq, ref):
    """``Controller.step`` on the same inputs (reset with the first ``q``, as replay does)."""
    ctrl.reset(q[0])
    out = np.empty_like(q)
    for k in range(len(t)):
        out[k] = ctrl.step(t[k], q[k], None if dq is None else dq[k], ref[k])
    return out


def chain_mjcf(n):
    """A planar chain of ``n`` hinge links, 0.3 m, 1 kg and 0.1 kg m^2 each, as an MJCF string."""
    body = ""
    for i in reversed(range(n)):
        body = (f'<body name="l{i}" pos="{0 if i == 0 else 0.3} 0 0">'
                f'<joint name="j{i}" type="hinge" axis="0 1 0" damping="0.1"/>'
                f'<inertial pos="0.15 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>{body}</body>')
    return f'<mujoco><worldbody>{body}</worldbody></mujoco>'


def log_of(ctrl, n, *, seconds, noise=0.0, measured=False, seed=1):
    """Closed-loop samples of ``ctrl`` on a plant (the two-link arm, or a MuJoCo chain for
    other ``n``), then measurement noise of ``noise`` rad on the logged positions."""
    traj = tc.Sinusoid(0.4, 0.5, offset=0.2, n=n)
    if n == 2:
        plant = tc.TwoLinkArm()
    else:
        mujoco_plant = pytest.importorskip("tdcontrol.plants.mujoco")
        pytest.importorskip("mujoco")
        plant = mujoco_plant.MujocoPlant(chain_mjcf(n), torque_limit=None)
    res = tc.simulate(plant, ctrl, traj, duration=seconds, substeps=2)
    assert res.ok, res.message
    rng = np.random.default_rng(seed)
    q = res.q + noise * rng.standard_normal(res.q.shape)
    dq = res.dq + noise * rng.standard_normal(res.q.shape) if measured else None
    q_d, dq_d, ddq_d = traj.sample(res.t)
    ref = np.stack([q_d, dq_d, ddq_d], axis=1)
    return res.t, q, dq, ref


CASES = {
    "tdc": lambda n: tc.TDC(n),
    "ntsm": lambda n: tc.NTSM(n),
    "cntsm": lambda n: tc.CNTSM(n),
    "antsm-sat": lambda n: tc.ANTSM(n),
    "antsm-sign": lambda n: tc.ANTSM(n, switching="sign"),
    "antsm-fixed": lambda n: tc.ANTSM(n, adaptive=False, K0=5.0),
    "antsm-filter-L3": lambda n: tc.ANTSM(n, accel_cutoff=40.0, L=0.003),
    "cntsm-full-mbar-saturated": lambda n: tc.CNTSM(
        n, M_bar=0.05 * np.eye(n) + 0.01 * (np.ones((n, n)) - np.eye(n)), tau_max=2.0),
    "tdc-saturated-hold": lambda n: tc.TDC(n, tau_max=3.0, on_bad_measurement="hold"),
    "antsm-continuous-joint": lambda n: tc.ANTSM(n, continuous_joints=[True] + [False] * (n - 1)),
    "tde-sta-saturated": lambda n: tc.controllers.build("tde-sta", n, tau_max=3.0),
    "pid-saturated-hold": lambda n: tc.controllers.build("pid", n, tau_max=3.0,
                                                         on_bad_measurement="hold"),
}


@needs_cc
@pytest.mark.parametrize("case", list(CASES))
def test_replay_two_link_is_bit_identical(case, tmp_path):
    """Every controller of the family, on the two-link arm with noise, saturation and (for
    ``hold``) bad samples: the C torques equal ``Controller.step``'s to the last bit."""
    ctrl = CASES[case](2)
    t, q, dq, ref = log_of(ctrl, 2, seconds=0.4, noise=1e-4)
    if ctrl.on_bad_measurement == "hold":
        q[50, 1] = np.nan
        q[51] = np.inf
    if np.any(ctrl.continuous_joints):
        # An encoder that reports joint 1 a full turn off on some samples: the wrapped error
        # and differences do not see it.
        q[::7, 0] += 2.0 * np.pi
        q[3::11, 0] -= 2.0 * np.pi
    exe = build(export(ctrl, tmp_path / "out"), tmp_path)
    done = run_replay(exe, replay_input(t, q, dq, ref[:, 0], ref[:, 1], ref[:, 2]))
    assert done.returncode == 0, done.stderr
    c_tau = parse(done.stdout, 2)
    py_tau = python_torques(CASES[case](2), t, q, dq, ref)
    assert c_tau.shape == py_tau.shape
    np.testing.assert_array_equal(c_tau, py_tau)
    if ctrl.tau_max is not None:
        assert np.max(np.abs(py_tau)) == ctrl.tau_max[0]  # the limit was reached
    if ctrl.on_bad_measurement == "hold":
        np.testing.assert_array_equal(c_tau[50], c_tau[49])
        np.testing.assert_array_equal(c_tau[51], c_tau[49])


def c_and_python_torques(ctrl, make, tmp_path, n=2, **log):
    """The torques of the C export of ``ctrl`` replaying its own closed-loop log, and those of
    ``Controller.step`` (a fresh ``make()``) on the same samples."""
    t, q, dq, ref = log_of(ctrl, n, **log)
    exe = build(export(ctrl, tmp_path / "out"), tmp_path)
    done = run_replay(exe, replay_input(t, q, dq, ref[:, 0], ref[:, 1], ref[:, 2]))
    assert done.returncode == 0, done.stderr
    return parse(done.stdout, n), python_torques(make(), t, q, dq, ref)


@needs_cc
@pytest.mark.parametrize("code", list(laws.LAWS))
def test_every_law_is_exported_bit_for_bit_or_refused(code, tmp_path):
    """Every law of ``controllers.laws.LAWS`` (each registered controller that runs it): the C
    export writes it, titled as ``LAWS`` says, and its torques are ``Controller.step``'s to the
    last bit; or it refuses it with a ParameterError, by name and as an object. The
    model-based law is refused."""
    spec = laws.LAWS[code]
    for name in [name for name, cls in registry.CONTROLLERS.items() if cls.law == code]:
        try:
            ex = export_c(name, tmp_path / "by-name", n=2, unlimited=True)
        except ParameterError as exc:
            assert "export_c.controller must be one of" in str(exc)
            ctrl = (registry.build(name, 2, model=tc.TwoLinkArm()) if spec.model_based
                    else registry.build(name, 2))
            with pytest.raises(ParameterError, match="must be a controller of the TDC family"):
                export_c(ctrl, tmp_path / "object", unlimited=True)
            continue
        assert not spec.model_based, f"{name}: a model-based law was exported"
        assert f"{ex.prefix}.c: {spec.title}," in ex.source.read_text()
        c_tau, py_tau = c_and_python_torques(registry.build(name, 2),
                                             lambda name=name: registry.build(name, 2),
                                             tmp_path, seconds=0.2, noise=1e-4)
        np.testing.assert_array_equal(c_tau, py_tau)


@needs_cc
@pytest.mark.robots
@pytest.mark.parametrize("n", [1, 7])
@pytest.mark.parametrize("case", ["antsm-sat", "antsm-sign", "antsm-filter-L3", "ntsm",
                                  "tdc-saturated-hold", "cntsm-full-mbar-saturated"])
def test_replay_mujoco_chain_is_bit_identical(case, n, tmp_path):
    """One and seven joints (a MuJoCo chain), with a measured velocity and noise on both."""
    t, q, dq, ref = log_of(CASES[case](n), n, seconds=0.2, noise=1e-4, measured=True)
    exe = build(export(CASES[case](n), tmp_path / "out"), tmp_path)
    done = run_replay(exe, replay_input(t, q, dq, ref[:, 0], ref[:, 1], ref[:, 2]))
    assert done.returncode == 0, done.stderr
    np.testing.assert_array_equal(parse(done.stdout, n),
                                  python_torques(CASES[case](n), t, q, dq, ref))


@needs_cc
def test_bad_sample_with_raise_stops_where_python_raises(tmp_path):
    ctrl = tc.ANTSM(2)
    t, q, dq, ref = log_of(ctrl, 2, seconds=0.1)
    q[40, 0] = np.nan
    exe = build(export(tc.ANTSM(2), tmp_path / "out"), tmp_path)
    done = run_replay(exe, replay_input(t, q, dq, ref[:, 0], ref[:, 1], ref[:, 2]))
    assert done.returncode == 3
    assert "line 41" in done.stderr and "non-finite measurement" in done.stderr
    c_tau = parse(done.stdout, 2)
    assert c_tau.shape == (40, 2)
    with pytest.raises(MeasurementError, match="non-finite measurement"):
        python_torques(tc.ANTSM(2), t, q, dq, ref)
    np.testing.assert_array_equal(c_tau, python_torques(tc.ANTSM(2), t[:40], q[:40], None,
                                                        ref[:40]))


@needs_cc
def test_plain_build_of_the_issue_and_malformed_input(tmp_path):
    """``cc -std=c99 -O2 -Wall -Wextra -Werror DIR/*.c -lm`` builds; a short line exits 2."""
    out = tmp_path / "out"
    export_c("antsm", out, n=3, params={"tau_max": [5.0, 5.0, 2.0]})
    exe = tmp_path / "replay"
    done = subprocess.run(f"{CC} -std=c99 -O2 -Wall -Wextra -Werror {out}/*.c -lm -o {exe}",
                          shell=True, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    bad = run_replay(exe, "0.0 1 2 3\n")
    assert bad.returncode == 2 and "line 1: expected 1 + 5 x 3 = 16 numbers" in bad.stderr
    assert run_replay(exe, "").stdout == ""


def test_export_writes_the_files_and_only_math_h(tmp_path):
    ex = export_c("antsm", tmp_path, n=2, params={"switching": "sign"}, unlimited=True)
    assert {p.name for p in tmp_path.iterdir()} == {"tdc_antsm.h", "tdc_antsm.c", "replay.c",
                                                    "README.md"}
    code = ex.header.read_text() + ex.source.read_text()
    includes = [line for line in code.splitlines() if line.startswith("#include")]
    assert includes == ["#include <math.h>", '#include "tdc_antsm.h"']
    for banned in ("malloc", "static double state", "static int ", "/tmp"):
        assert banned not in code.replace("static int all_finite", "")
    assert ex.lines == code.count("\n") and ex.bytes == len(code.encode())
    # Only the code of the exported law: sign switching needs no sat().
    assert "sgn(s[i])" in ex.source.read_text() and "sat(" not in ex.source.read_text()
    # The gains are exact: every hexadecimal literal reads back to the controller's value.
    assert f"{0.002.hex()} /* 0.002 */" in code
    readme = ex.readme.read_text()
    assert "ros2_control" in readme and "1 kHz" in readme
    assert f"{ex.flops} floating-point" in readme and f"{ex.pow_calls} calls of `pow`" in readme


@needs_cc
def test_readme_memory_figure_is_sizeof_the_state(tmp_path):
    ex = export_c("cntsm", tmp_path / "out", n=7, params={"L": 0.002, "tau_max": 9.0})
    probe = tmp_path / "probe.c"
    probe.write_text('#include <stdio.h>\n#include "tdc_cntsm.h"\n'
                     'int main(void) { printf("%zu", sizeof(tdc_cntsm_state)); return 0; }\n')
    exe = tmp_path / "probe"
    subprocess.run([CC, "-std=c99", f"-I{tmp_path / 'out'}", str(probe), "-o", str(exe)],
                   check=True)
    size = int(subprocess.run([str(exe)], capture_output=True, text=True).stdout)
    assert f"{size} bytes on a 64-bit" in ex.readme.read_text()
    assert size == 8 * ex.state_doubles + 32


def test_operation_count_grows_with_a_full_m_bar(tmp_path):
    diag = export_c("tdc", tmp_path / "a", n=3, unlimited=True)
    full = export_c("tdc", tmp_path / "b", n=3, params={"M_bar": np.eye(3) + 0.1},
                    unlimited=True)
    # TDE and torque: 3 operations per joint each when diagonal, 2 n + 1 when full.
    assert full.flops - diag.flops == 3 * 2 * (2 * 3 + 1 - 3)
    assert diag.pow_calls == 0
    assert export_c("antsm", tmp_path / "c", n=3, unlimited=True).pow_calls == 3 * 4


def test_bad_arguments_are_typed_and_named(tmp_path):
    with pytest.raises(ParameterError, match=r"export_c.controller must be one of"):
        export_c("computed-torque", tmp_path)
    with pytest.raises(ParameterTypeError, match="export_c.controller must be a Controller"):
        export_c(3, tmp_path)
    with pytest.raises(ParameterError, match=r"export_c.n applies only to a controller given "
                                             r"by name; got a TDC object and n = 3"):
        export_c(tc.TDC(2), tmp_path, n=3)
    with pytest.raises(ParameterError, match="unknown"):
        export_c("tdc", tmp_path, params={"kq": 1.0}, unlimited=True)
    with pytest.raises(ParameterError, match=r"ANTSM.a must be in \(1, 2\), got 2.5"):
        export_c("antsm", tmp_path, params={"a": 2.5}, unlimited=True)
    plant = tc.TwoLinkArm()
    with pytest.raises(ParameterError, match="must be a controller of the TDC family"):
        export_c(tc.ComputedTorque(plant), tmp_path)
    with pytest.raises(tc.ShapeError, match=r"replay_input.q_d: expected 3 rows"):
        replay_input(np.zeros(3), np.zeros((3, 2)), None, np.zeros((2, 2)), np.zeros((3, 2)),
                     np.zeros((3, 2)))


def test_the_deployment_page_runs_as_written(tmp_path, monkeypatch):
    """The C export's Python block of docs/deployment.md, in a fresh folder."""
    import re
    from pathlib import Path

    page = (Path(__file__).parents[2] / "docs" / "deployment.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", page, flags=re.S)
    # The C export's block (tests/test_docs_examples.py runs the whole page).
    assert "export_c(" in blocks[0]
    monkeypatch.chdir(tmp_path)
    exec(compile(blocks[0], "deployment.md", "exec"), {})
    assert (tmp_path / "antsm-c" / "tdc_antsm.c").exists()


def test_a_name_with_dt_exports_one_sample_of_delay_at_that_rate(tmp_path):
    ex = export_c("ntsm", tmp_path, n=3, dt=0.002, params={"rho2": [1.0, 2.0, 3.0]},
                  unlimited=True)
    header = ex.header.read_text()
    assert "#define TDC_NTSM_N 3 " in header and "#define TDC_NTSM_L 1 " in header
    assert "#define TDC_NTSM_DT 0.002 " in header
    source = ex.source.read_text()
    assert f"{0.002.hex()} /* 0.002 */, /* dt */" in source
    assert f"{3.0.hex()} /* 3.0 */}}, /* rho2 */" in source
    assert "update_rate` = 500 Hz" in ex.readme.read_text()


@needs_cc
def test_first_step_after_init_performs_the_start_up(tmp_path):
    """Without reset, the first step starts up at its own q, as Controller.step does."""
    ex = export_c("antsm", tmp_path / "out", n=2, unlimited=True)
    probe = tmp_path / "probe.c"
    probe.write_text(
        '#include <stdio.h>\n#include "tdc_antsm.h"\n'
        "int main(void) {\n"
        "    tdc_antsm_state st; double tau[2]; int k;\n"
        "    double q[2] = {0.1, -0.2}, qd[2] = {0.15, -0.1}, dqd[2] = {0.5, 0.2},\n"
        "           ddqd[2] = {1.0, -1.0};\n"
        "    tdc_antsm_init(&st);\n"
        "    for (k = 0; k < 3; ++k) {\n"
        "        tdc_antsm_step(&st, q, 0, qd, dqd, ddqd, tau);\n"
        '        printf("%.17g %.17g\\n", tau[0], tau[1]);\n'
        "        q[0] += 0.001; q[1] -= 0.002;\n"
        "    }\n"
        "    return 0;\n}\n")
    exe = tmp_path / "probe"
    subprocess.run([CC, *STRICT, f"-I{tmp_path / 'out'}", str(probe), str(ex.source), "-lm",
                    "-o", str(exe)], check=True)
    c_tau = parse(subprocess.run([str(exe)], capture_output=True, text=True).stdout, 2)
    ctrl = tc.ANTSM(2)
    q = np.array([0.1, -0.2])
    ref = np.array([[0.15, -0.1], [0.5, 0.2], [1.0, -1.0]])
    py_tau = []
    for _ in range(3):
        py_tau.append(ctrl.step(0.0, q.copy(), None, ref).copy())
        q += [0.001, -0.002]
    np.testing.assert_array_equal(c_tau, np.array(py_tau))


def test_deploy_is_reachable_from_the_package():
    import tdcontrol.deploy

    assert tc.deploy is tdcontrol.deploy and tc.deploy.export_c is export_c


@pytest.mark.parametrize("name", ["pid", "tde-sta"])
def test_the_exported_baselines_by_name_at_another_rate(name, tmp_path):
    """By name with a sample period (PID takes no TDE delay)."""
    ex = export_c(name, tmp_path / "api", n=2, dt=0.002, unlimited=True)
    assert "#define TDC_" in ex.header.read_text() and ex.prefix == "tdc_" + name.replace("-", "_")
    assert "0.002" in ex.header.read_text()
