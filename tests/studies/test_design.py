"""tdcontrol.design: M_bar, gains and a verification for a new robot, written as a run file
that tdcontrol run accepts, a figure and a report."""

from __future__ import annotations

import numpy as np
import pytest

from tdcontrol.analysis import suggest_M_bar
from tdcontrol.cases import run_files as config
from tdcontrol.controllers import gains_for_dt

pytest.importorskip("mujoco")

from tdcontrol.studies.design import default_trajectory, design  # noqa: E402

ARM = """
<mujoco model="arm2">
  <compiler angle="radian"/>
  <option timestep="0.005" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="link1">
      <joint name="shoulder" type="hinge" axis="0 -1 0" range="-1.5 1.5" limited="true"
             damping="0.2"/>
      <inertial pos="0.3 0 0" mass="2" diaginertia="1e-2 1e-2 1e-2"/>
      <body name="link2" pos="0.4 0 0">
        <joint name="elbow" type="hinge" axis="0 -1 0" range="-2 2" limited="true"
               damping="0.1"/>
        <inertial pos="0.25 0 0" mass="1" diaginertia="5e-3 5e-3 5e-3"/>
      </body>
    </body>
    <body name="goal" pos="0.5 0 0.3">
      <joint name="goal_x" type="slide" axis="1 0 0"/>
      <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder" gear="40" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="elbow" gear="15" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
</mujoco>
"""


@pytest.fixture(scope="module")
def designed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("design")
    model = folder / "arm2.xml"
    model.write_text(ARM)
    return design(model, dt=0.02, out=folder / "out", duration=6.0, n_samples=200), folder


def test_design_chooses_for_the_actuated_arm_at_dt(designed):
    d, folder = designed
    assert d.plant.joint_names == ("shoulder", "elbow") and d.plant.locked == ("goal_x",)
    np.testing.assert_array_equal(d.tau_max, [40.0, 15.0])
    # The model's 5 ms step is kept: 4 engine steps per 20 ms sample.
    assert d.substeps == 4 and d.plant.model.opt.timestep == 0.005
    again = suggest_M_bar(d.plant, n_samples=200, bounds=d.bounds, dt=0.02)
    np.testing.assert_array_equal(d.M_bar, again.M_bar)
    assert d.suggestion.poles[0] >= -0.5
    assert d.gains == gains_for_dt(d.controller, 0.02) and d.time_scale == pytest.approx(2.0)
    # The default trajectory stays inside the joint limits, with the sampled box around it.
    q = d.trajectory.sample(np.linspace(0.0, 6.0, 601))[0]
    assert np.all(q >= d.plant.joint_limits[:, 0]) and np.all(q <= d.plant.joint_limits[:, 1])
    assert np.all(d.bounds[:, 0] <= q.min(axis=0)) and np.all(d.bounds[:, 1] >= q.max(axis=0))
    for name in ("tdc", "antsm"):
        rec = d.verification[name]
        assert rec["status"] == "ok"
        assert 0.0 <= rec["saturation"] < 0.05
        # Model-free start (tau(-1) = 0): the arm sags under gravity first, then recovers
        # (ANTSM slowly: at 50 Hz its gains are the paper's slowed by T_s = 2).
        res = d.results[name]
        err = np.abs(res.error)
        assert err[res.t >= 5.0].max() < 0.25 * err.max()
    assert np.abs(d.results["tdc"].error[d.results["tdc"].t >= 5.0]).max() < np.deg2rad(3.0)
    # The run file gets the law that tracked best after the start-up.
    after = {k: np.mean(r["rmse_after_1s"]) for k, r in d.verification.items()}
    assert d.controller == min(after, key=after.get)
    assert max(d.verification[d.controller]["rmse_after_1s"]) < np.deg2rad(3.0)


def test_design_writes_a_run_file_that_repeats_the_verification(designed):
    d, folder = designed
    out = folder / "out"
    assert sorted(p.name for p in out.iterdir()) == ["design.png", "design.toml", "report.md"]
    cfg = config.from_file(out / "design.toml")
    assert cfg.controller.name == d.controller and cfg.dt == 0.02 and cfg.substeps == 4
    np.testing.assert_array_equal(np.diag(cfg.controller.M_bar), d.M_bar)
    res = cfg.run()
    np.testing.assert_array_equal(res.q, d.results[d.controller].q)
    text = (out / "report.md").read_text()
    assert "Locked at their reference position: goal_x" in text
    assert f"[{d.suggestion.poles[0]:.4f}, {d.suggestion.poles[1]:.4f}]" in text
    assert "| antsm | ok |" in text and "| tdc | ok |" in text
    assert "## Verdict" in text and f"**{d.verdict.text}**" in text


def test_the_run_file_runs_every_law_of_the_family(designed):
    """--controller switches law on a design's run file without editing it."""
    d, folder = designed
    doc = config.load_document(folder / "out" / "design.toml")
    for name in ("tdc", "ntsm", "cntsm", "antsm"):
        cfg = config.from_document({**doc, "controller": {**doc["controller"], "name": name}},
                                   base_dir=folder / "out")
        assert cfg.controller.name == name
        np.testing.assert_array_equal(np.diag(cfg.controller.M_bar), d.M_bar)
        for key, value in gains_for_dt(name, 0.02).items():
            np.testing.assert_allclose(np.ravel(getattr(cfg.controller, key)), value)


def test_the_verdict_is_that_of_the_simulation(designed):
    """Every joint's verdict is its verification RMSE over t >= 1 s against the tolerance."""
    d, _ = designed
    rec = d.verification[d.controller]
    for j, jv in enumerate(d.verdict.joints):
        assert jv.name == d.joint_names[j]
        assert jv.rmse_after_1s == rec["rmse_after_1s"][j]
        assert jv.met == (rec["rmse_after_1s"][j] <= d.verdict.tolerance)
    assert d.verdict.met == all(jv.met for jv in d.verdict.joints)
    # A tighter tolerance than the run achieved turns the verdict, with a reason per joint.
    from tdcontrol.studies.design import judge

    tight = judge(rec, d.controller, d.joint_names, 1e-9, 0, d.verdict.delay_margin, 0.02,
                  np.diag(d.M_bar))
    assert not tight.met and all(not jv.met and "RMSE after 1 s" in jv.reason
                                 for jv in tight.joints)
    assert tight.advice and "2 of 2 joints above" in tight.reason


def test_default_trajectory_respects_narrow_and_missing_limits():
    class Fake:
        n = 3
        joint_limits = np.array([[-0.2, 0.2], [-np.inf, np.inf], [0.0, 3.0]])
        home = np.array([0.0, 5.0, 3.0])

    traj = default_trajectory(Fake())
    q = traj.sample(np.linspace(0.0, 40.0, 4001))[0]
    assert np.all(q.min(axis=0) >= [-0.2, -np.inf, 0.0])
    assert np.all(q.max(axis=0) <= [0.2, np.inf, 3.0])
    np.testing.assert_allclose(q.max(axis=0) - q.min(axis=0), [0.2, 0.8, 0.8], rtol=1e-3)


def test_design_chooses_M_bar_for_the_kalman_filter_it_runs_with():
    """With velocity="kalman" M_bar and the delay margin come from the analysis of the
    filter: on the two-link arm at 1 kHz the design is met, where the M_bar of backward
    differences (mu up to 1.5, past the filter's critical 0.885) lost both joints."""
    from tdcontrol import TwoLinkArm, analysis
    from tdcontrol.studies.design import report

    d = design(TwoLinkArm(), dt=1e-3, duration=3.0, n_samples=100, velocity="kalman")
    assert d.analysis_velocity == "kalman" and d.analysed
    assert d.suggestion.loop.settings.velocity == "kalman" and d.suggestion.loop.stable
    assert d.verdict.delay_margin.settings.velocity == "kalman"
    again = analysis.suggest_M_bar(d.plant, n_samples=100, bounds=d.bounds, dt=1e-3,
                                   velocity="kalman", velocity_options=d.velocity_options)
    np.testing.assert_array_equal(d.M_bar, again.M_bar)
    for_differences = analysis.suggest_M_bar(d.plant, n_samples=100, bounds=d.bounds, dt=1e-3)
    assert not analysis.loop_poles(d.plant, for_differences.M_bar, velocity="kalman",
                                   dt=1e-3, n_samples=100, bounds=d.bounds).stable
    assert d.verdict.met and all(rec["status"] == "ok" for rec in d.verification.values())
    text = report(d)
    assert "velocity='kalman')" in text and "0.885, 0.562, 0.418, 0.332" in text


def test_design_with_levant_says_its_M_bar_is_the_differences():
    """Levant's differentiator has no linear model: M_bar is the differences', and the
    report, the verdict's advice and the record say so."""
    from tdcontrol import TwoLinkArm, analysis
    from tdcontrol.studies.design import LEVANT_NOTE, report

    d = design(TwoLinkArm(), dt=1e-3, duration=1.5, n_samples=50, velocity="levant",
               compare=("tdc",))
    assert d.analysis_velocity == "difference" and not d.analysed
    again = analysis.suggest_M_bar(d.plant, n_samples=50, bounds=d.bounds, dt=1e-3)
    np.testing.assert_array_equal(d.M_bar, again.M_bar)
    assert LEVANT_NOTE in report(d)
    # That M_bar (mu up to 1.5) diverges with Levant's differentiator on this arm: the
    # verification says so, and the first advice is the smaller M_bar.
    assert d.verification["tdc"]["status"] == "diverged" and not d.verdict.met
    assert d.verdict.advice[0].startswith("a smaller M_bar: it was chosen for backward "
                                          "differences")
