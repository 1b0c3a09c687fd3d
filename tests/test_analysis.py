"""The TDE stability measure and the M_bar rule, against cases with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from tdcontrol._memo import RecentResults
from tdcontrol.analysis import sample_configurations, suggest_M_bar, tde_condition
from tdcontrol.errors import ParameterError, ShapeError
from tdcontrol.plants.base import Plant
from tdcontrol.plants.two_link import TwoLinkArm


class ConstantInertia(Plant):
    """A plant whose mass matrix does not depend on q."""

    def __init__(self, M, joint_limits=None):
        self.M = np.asarray(M, dtype=float)
        self.n = self.M.shape[0]
        if joint_limits is not None:
            self.joint_limits = np.asarray(joint_limits, dtype=float)

    def mass_matrix(self, q):
        return self.M.copy()

    def bias(self, q, dq):
        return np.zeros(self.n)


def test_constant_diagonal_known_value():
    m = np.array([2.0, 0.5, 4.0])
    plant = ConstantInertia(np.diag(m))
    M_bar = np.array([1.0, 0.9, 1.0])
    res = tde_condition(plant, M_bar, n_samples=20)
    assert res.value == pytest.approx(np.max(np.abs(1.0 - M_bar / m)), abs=1e-14)
    assert res.ok
    np.testing.assert_allclose(res.values, res.value, rtol=0, atol=1e-14)
    assert float(res) == res.value


def test_twice_the_inertia_is_the_boundary():
    M = np.array([[2.0, 0.3], [0.3, 1.0]])
    plant = ConstantInertia(M)
    res = tde_condition(plant, 2.0 * M, n_samples=5)
    assert res.value == pytest.approx(1.0, abs=1e-12)
    assert not res.ok
    assert tde_condition(plant, M, n_samples=5).value == pytest.approx(0.0, abs=1e-12)


def test_scalar_M_bar_is_spread_over_joints():
    plant = ConstantInertia(np.diag([1.0, 3.0]))
    # max(|1 - 0.5 / 1|, |1 - 0.5 / 3|)
    assert tde_condition(plant, 0.5, n_samples=3).value == pytest.approx(5 / 6, abs=1e-14)


def test_two_link_matches_direct_evaluation():
    arm = TwoLinkArm()
    M_bar = np.diag([0.3, 0.2])
    res = tde_condition(arm, M_bar, n_samples=200, seed=4)
    direct = [np.linalg.norm(np.eye(2) - np.linalg.solve(arm.mass_matrix(q), M_bar), 2)
              for q in res.samples]
    np.testing.assert_allclose(res.values, direct, rtol=1e-12)
    assert res.value == pytest.approx(max(direct))
    np.testing.assert_array_equal(res.q_worst, res.samples[int(np.argmax(direct))])
    # Unlimited joints are sampled in [-pi, pi].
    assert res.samples.shape == (200, 2)
    assert np.all(np.abs(res.samples) <= np.pi)


def test_two_link_fixed_elbow_known_value():
    # M depends on q2 only: fixing q2 by the bounds makes every sample the same matrix.
    arm = TwoLinkArm()
    bounds = np.array([[-1.0, 1.0], [0.7, 0.7]])
    res = tde_condition(arm, [0.5, 0.1], n_samples=30, bounds=bounds)
    M = arm.mass_matrix(np.array([0.0, 0.7]))
    expected = np.linalg.norm(np.eye(2) - np.linalg.inv(M) @ np.diag([0.5, 0.1]), 2)
    assert res.value == pytest.approx(expected, rel=1e-12)
    np.testing.assert_allclose(res.samples[:, 1], 0.7)


def test_seed_reproducible_and_joint_limits_respected():
    plant = ConstantInertia(np.eye(2), joint_limits=[[-0.5, 0.25], [1.0, np.inf]])
    a = sample_configurations(plant, 500, seed=11)
    b = sample_configurations(plant, 500, seed=11)
    c = sample_configurations(plant, 500, seed=12)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a[:, 0].min() >= -0.5 and a[:, 0].max() <= 0.25
    # An infinite limit falls back to the pi bound.
    assert a[:, 1].min() >= 1.0 and a[:, 1].max() <= np.pi


def _objective(plant, d, n_samples, seed, criterion, weight=2.0):
    """What suggest_M_bar minimises, by brute force: max_q of max(1 - mu_min, weight
    (mu_max - 1)) ("poles") or of max(||I - M^-1 D||_2, weight (mu_max - 1)) ("norm")."""
    worst = -np.inf
    for q in sample_configurations(plant, n_samples, seed):
        A = np.linalg.solve(plant.mass_matrix(q), np.diag(d))
        mu = np.linalg.eigvals(A).real
        first = (1.0 - mu.min() if criterion == "poles"
                 else np.linalg.norm(np.eye(len(d)) - A, 2))
        worst = max(worst, first, weight * (mu.max() - 1.0))
    return worst


def test_suggest_constant_diagonal_is_the_inertia_itself():
    # With M constant and diagonal, M_bar = M puts every acceleration-error pole at 0: the
    # TDE is exact after one sample. The old continuous-time rule scaled it to (2 - margin) M,
    # a pole at -(1 - margin), where the sampled loop chatters.
    m = np.array([3.0, 0.2])
    res = suggest_M_bar(ConstantInertia(np.diag(m)), margin=0.1, n_samples=10)
    np.testing.assert_allclose(res.M_bar, m, rtol=1e-6)
    assert res.poles == pytest.approx((0.0, 0.0), abs=1e-6)
    assert res.worst_pole == pytest.approx(0.0, abs=1e-6)
    assert res.ok and res.target == 0.9 and res.max_negative_pole == 0.5


def test_suggest_spread_inertia_balances_poles_with_the_negative_side_weighted():
    # M in {1, 4} (scalar, so the norm is |1 - d/m|): the guarded optimum solves
    # 1 - d/4 = 2 (d/1 - 1), d = 12/9:
    # highest pole 1 - 1/3 = 2/3, lowest pole -1/3, never below -1/2.
    class TwoInertias(Plant):
        n = 1
        joint_limits = np.array([[-1.0, 1.0]])

        def mass_matrix(self, q):
            return np.array([[1.0 if q[0] < 0 else 4.0]])

        def bias(self, q, dq):
            return np.zeros(1)

    res = suggest_M_bar(TwoInertias(), n_samples=50, margin=0.02)
    assert res.M_bar[0] == pytest.approx(4.0 / 3.0, rel=1e-8)
    assert res.poles == pytest.approx((-1.0 / 3.0, 2.0 / 3.0), rel=1e-7)
    assert res.worst_pole == pytest.approx(2.0 / 3.0, rel=1e-7)
    # A looser bound on the negative pole lets M_bar grow: max_negative_pole = 1 / weight.
    loose = suggest_M_bar(TwoInertias(), n_samples=50, max_negative_pole=0.9)
    assert loose.M_bar[0] > res.M_bar[0] and loose.poles[0] >= -0.9 - 1e-9


@pytest.mark.parametrize("criterion", ["poles", "norm"])
@pytest.mark.slow
def test_suggest_two_link_is_the_optimum_and_keeps_poles_above_minus_half(criterion):
    arm = TwoLinkArm()
    res = suggest_M_bar(arm, margin=0.02, n_samples=400, seed=1, criterion=criterion)
    assert res.ok
    assert res.poles[0] >= -0.5 and res.poles[1] <= 0.98
    assert res.worst_pole == pytest.approx(max(-res.poles[0], res.poles[1]))
    # The reported pole range is that of the brute-force eigenvalues on the same samples.
    from tdcontrol.analysis import acceleration_poles

    assert acceleration_poles(arm, res.M_bar, n_samples=400, seed=1) == pytest.approx(res.poles)
    # No diagonal on a grid does better on the objective the rule minimises.
    best = _objective(arm, res.M_bar, 400, 1, criterion)
    assert best < 1.0
    for a in np.linspace(0.1, 1.0, 7):
        for b in np.linspace(0.05, 0.3, 6):
            assert _objective(arm, [a, b], 400, 1, criterion) >= best - 1e-6
    again = tde_condition(arm, res.M_bar, n_samples=400, seed=1)
    assert again.value == pytest.approx(res.value, rel=1e-12)
    if criterion == "norm":  # the paper's sufficient condition holds with the guard inactive
        assert again.value <= best + 1e-9


def test_suggest_remembers_its_shape_and_gives_the_same_bits(monkeypatch):
    # A sweep asks for the same M_bar at every run: the second ask finds the shape without
    # solving again, the same bits, and a caller writing into its array changes nothing kept.
    from tdcontrol import analysis

    monkeypatch.setattr(analysis, "_SHAPES", RecentResults(64))
    solved = []
    find = analysis._find_shape
    monkeypatch.setattr(analysis, "_find_shape", lambda *a: solved.append(1) or find(*a))
    arm = TwoLinkArm()
    first = suggest_M_bar(arm, n_samples=200, seed=3)
    again = suggest_M_bar(arm, n_samples=200, seed=3)
    assert len(solved) == 1
    assert np.array_equal(first.M_bar, again.M_bar) and first.poles == again.poles
    analysis._shape(*_shape_args(arm))[0, 0] = -1.0  # the caller's copy
    assert np.array_equal(suggest_M_bar(arm, n_samples=200, seed=3).M_bar, first.M_bar)
    # Other samples, another criterion or another latency: solved again, not looked up.
    other = suggest_M_bar(arm, n_samples=200, seed=4)
    suggest_M_bar(arm, n_samples=200, seed=3, criterion="norm")
    suggest_M_bar(arm, n_samples=200, seed=3, latency_samples=1)
    assert len(solved) == 4 and not np.array_equal(other.M_bar, first.M_bar)
    # What was found with the memory equals what is found without it; none kept is none kept.
    monkeypatch.setattr(analysis, "_SHAPES", RecentResults(0))
    assert np.array_equal(suggest_M_bar(arm, n_samples=200, seed=3).M_bar, first.M_bar)
    assert len(solved) == 5 and len(analysis._SHAPES) == 0


def _shape_args(arm):
    """:func:`analysis._shape`'s arguments for ``suggest_M_bar(arm, n_samples=200, seed=3)``."""
    from tdcontrol import analysis

    Ms = analysis._mass_stack(arm, analysis.sample_configurations(arm, 200, 3, None))
    return 0.5 * (Ms + np.swapaxes(Ms, 1, 2)), "poles", "diagonal", 0.5, False


def test_suggest_unreachable_margin_is_not_ok_but_still_the_optimum():
    arm = TwoLinkArm()
    res = suggest_M_bar(arm, margin=0.5, n_samples=200, seed=2)
    assert not res.ok
    assert res.poles[1] > 0.5 and res.poles[0] >= -0.5
    np.testing.assert_allclose(res.M_bar, suggest_M_bar(arm, margin=0.02, n_samples=200,
                                                        seed=2).M_bar)
    with pytest.raises(ParameterError, match=r"suggest_M_bar.max_negative_pole must be in "
                                             r"\(0, 1\), got 1"):
        suggest_M_bar(arm, max_negative_pole=1.0)


def test_validation():
    arm = TwoLinkArm()
    with pytest.raises(ParameterError, match=r"tde_condition.M_bar must be > 0"):
        tde_condition(arm, [1.0, -1.0])
    with pytest.raises(ShapeError, match="tde_condition.M_bar"):
        tde_condition(arm, np.ones(3))
    with pytest.raises(ParameterError, match="tde_condition.M_bar must be symmetric"):
        tde_condition(arm, [[1.0, 0.2], [0.0, 1.0]])
    with pytest.raises(ParameterError, match="sample_configurations.n_samples"):
        tde_condition(arm, 1.0, n_samples=0)
    with pytest.raises(ShapeError, match="tde_condition.bounds"):
        tde_condition(arm, 1.0, bounds=[0.0, 1.0])
    with pytest.raises(ParameterError, match="suggest_M_bar.margin must be in"):
        suggest_M_bar(arm, margin=1.5)


@pytest.mark.slow
def test_mujoco_robot():
    pytest.importorskip("mujoco")
    from tdcontrol import robots

    panda = robots.load("panda")
    res = tde_condition(panda, 0.005, n_samples=100, seed=0)
    lo, hi = panda.joint_limits[:, 0], panda.joint_limits[:, 1]
    assert np.all(res.samples >= lo) and np.all(res.samples <= hi)
    assert 0.0 < res.value < 1.0
    # Around the home configuration the sampled-loop poles of the suggestion stay inside the
    # unit circle and above -1/2.
    home = np.asarray(panda.home)
    sug = suggest_M_bar(panda, margin=0.02, n_samples=100,
                        bounds=np.stack([home - 0.3, home + 0.3], axis=1))
    assert sug.poles[0] >= -0.5 and sug.worst_pole < 1.0
    # The 2-norm criterion also meets the paper's sufficient condition there.
    by_norm = suggest_M_bar(panda, margin=0.02, n_samples=100, criterion="norm",
                            bounds=np.stack([home - 0.3, home + 0.3], axis=1))
    assert by_norm.value < 1.0 and by_norm.poles[0] >= -0.5
    spectral = tde_condition(panda, sug.M_bar, n_samples=100,
                             bounds=np.stack([home - 0.3, home + 0.3], axis=1),
                             measure="spectral")
    assert spectral.value == pytest.approx(sug.worst_pole, rel=1e-9)
    # The 2-norm bounds the spectral radius from above (and on a coupled 7-joint arm is
    # far above it: the poles, not the norm, are what the sampled loop sees).
    assert spectral.value <= sug.value + 1e-12


# ------------------------------------------------------------------------------------------
# the spectral radius


def test_spectral_constant_matrices():
    m = np.array([2.0, 0.5, 4.0])
    plant = ConstantInertia(np.diag(m))
    M_bar = np.array([1.0, 0.9, 1.0])
    res = tde_condition(plant, M_bar, n_samples=5, measure="spectral")
    assert res.value == pytest.approx(np.max(np.abs(1.0 - M_bar / m)), abs=1e-14)
    assert res.measure == "spectral"
    M = np.array([[2.0, 0.3], [0.3, 1.0]])
    coupled = ConstantInertia(M)
    assert tde_condition(coupled, 2.0 * M, n_samples=3, measure="spectral").value == \
        pytest.approx(1.0, abs=1e-12)
    M_bar = np.diag([0.4, 1.5])
    mu = np.linalg.eigvals(np.linalg.solve(M, M_bar)).real
    assert tde_condition(coupled, M_bar, n_samples=3, measure="spectral").value == \
        pytest.approx(np.max(np.abs(1.0 - mu)), rel=1e-12)


def test_spectral_never_exceeds_norm():
    arm = TwoLinkArm()
    for M_bar in ([0.3, 0.2], [1.0, 0.15], [[0.5, 0.1], [0.1, 0.3]]):
        norm = tde_condition(arm, M_bar, n_samples=300, seed=5)
        spec = tde_condition(arm, M_bar, n_samples=300, seed=5, measure="spectral")
        assert np.all(spec.values <= norm.values + 1e-12)


def test_suggest_reports_the_spectral_measure_when_asked():
    arm = TwoLinkArm()
    res = suggest_M_bar(arm, margin=0.1, n_samples=400, seed=1, measure="spectral")
    assert res.condition.measure == "spectral"
    # The spectral radius of I - M^-1 M_bar is the worst pole.
    assert res.value == pytest.approx(res.worst_pole, rel=1e-9)
    np.testing.assert_allclose(res.M_bar, suggest_M_bar(arm, n_samples=400, seed=1).M_bar)
    with pytest.raises(ParameterError, match="suggest_M_bar.measure must be one of"):
        suggest_M_bar(arm, measure="frobenius")
