"""vision.uncertainty: finite-difference, sigma-point and Monte Carlo propagation, ellipses."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vision import uncertainty as unc

SETTINGS = settings(max_examples=30, deadline=None)


def _linear_map(a: np.ndarray, b: np.ndarray):
    return lambda rows: rows @ a.T + b


@st.composite
def linear_problems(draw):
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    n = draw(st.integers(1, 6))
    m = draw(st.integers(1, 4))
    a = rng.normal(size=(m, n)) * 10 ** rng.uniform(-2, 2, size=(1, n))
    b = rng.normal(size=m)
    x = rng.normal(size=n) * 100
    sig = 10 ** rng.uniform(-3, 1, size=n)
    return a, b, x, sig


@SETTINGS
@given(linear_problems())
def test_fd_covariance_of_linear_map_is_exact(problem) -> None:
    a, b, x, sig = problem
    lp = unc.linear_covariance(_linear_map(a, b), x, sig)
    np.testing.assert_allclose(lp.jacobian, a, rtol=1e-6, atol=1e-9 * np.abs(a).max())
    expect = a @ np.diag(sig**2) @ a.T
    np.testing.assert_allclose(lp.covariance, expect, rtol=1e-6, atol=1e-12 * expect.max())
    np.testing.assert_allclose(lp.value, a @ x + b, rtol=1e-12)


@SETTINGS
@given(st.floats(-5, 5), st.floats(0.01, 3), st.floats(0.01, 1.0))
def test_central_differences_exact_on_quadratics(mu: float, c: float, scale: float) -> None:
    # f(x) = c x^2: central differences give 2 c x for any step (forward ones would not)
    f = lambda rows: c * rows[:, :1] ** 2  # noqa: E731
    _, jac = unc.central_difference_jacobian(f, [mu], [scale])
    assert jac[0, 0] == pytest.approx(2 * c * mu, abs=1e-9)


def test_zero_sigma_inputs_get_zero_columns_and_no_evaluations() -> None:
    calls = []

    def f(rows):
        calls.append(len(rows))
        return rows[:, :2] * 3.0

    lp = unc.linear_covariance(f, [1.0, 2.0, 3.0], [0.5, 0.0, 0.0])
    assert calls == [3]                         # x, x + h e0, x - h e0
    assert lp.jacobian[0, 0] == pytest.approx(3.0)
    assert np.all(lp.jacobian[:, 1:] == 0.0)


def test_fd_failure_raises() -> None:
    f = lambda rows: np.where(rows[:, :1] > 1.0, np.nan, rows[:, :1])  # noqa: E731
    with pytest.raises(ValueError):
        unc.linear_covariance(f, [1.0], [1.0])


@SETTINGS
@given(linear_problems())
def test_unscented_exact_for_linear_maps(problem) -> None:
    a, b, x, sig = problem
    ut = unc.unscented(_linear_map(a, b), x, sig)
    assert ut.valid
    np.testing.assert_allclose(ut.mean, a @ x + b, rtol=1e-9, atol=1e-9)
    expect = a @ np.diag(sig**2) @ a.T
    np.testing.assert_allclose(ut.covariance, expect, rtol=1e-8, atol=1e-10 * expect.max())


@SETTINGS
@given(st.floats(-3, 3), st.floats(0.05, 2))
def test_unscented_captures_second_order_of_square(mu: float, sigma: float) -> None:
    # x ~ N(mu, s^2): E[x^2] = mu^2 + s^2, Var[x^2] = 4 mu^2 s^2 + 2 s^4 (beta = 2 is exact)
    ut = unc.unscented(lambda rows: rows**2, [mu], [sigma])
    assert ut.mean[0] == pytest.approx(mu**2 + sigma**2, rel=1e-9, abs=1e-12)
    assert ut.covariance[0, 0] == pytest.approx(4 * mu**2 * sigma**2 + 2 * sigma**4, rel=1e-9)
    lin = unc.linear_covariance(lambda rows: rows**2, [mu], [sigma])
    assert lin.covariance[0, 0] == pytest.approx(4 * mu**2 * sigma**2, rel=1e-6, abs=1e-12)


def test_unscented_reports_failure() -> None:
    ut = unc.unscented(lambda rows: np.where(rows > 0.5, np.nan, rows), [0.0], [1.0])
    assert not ut.valid


def test_monte_carlo_is_seeded_and_matches_linear_map() -> None:
    rng_a = np.random.default_rng(7)
    a = rng_a.normal(size=(3, 4))
    x = rng_a.normal(size=4)
    sig = np.array([0.1, 0.5, 1.0, 2.0])
    f = _linear_map(a, np.zeros(3))
    mc1 = unc.monte_carlo(f, x, sig, np.random.default_rng(1), 20000)
    mc2 = unc.monte_carlo(f, x, sig, np.random.default_rng(1), 20000)
    np.testing.assert_array_equal(mc1.samples, mc2.samples)
    expect = a @ np.diag(sig**2) @ a.T
    # sampling error of a variance with 20000 samples is ~1 %; allow 5 %
    np.testing.assert_allclose(np.diag(mc1.covariance), np.diag(expect), rtol=0.05)
    assert np.all(np.abs(mc1.mean - a @ x) <= 4 * np.sqrt(np.diag(expect) / 20000))
    assert mc1.valid_fraction == 1.0


def test_monte_carlo_full_covariance_input() -> None:
    cov = np.array([[1.0, 0.8], [0.8, 1.0]])
    mc = unc.monte_carlo(lambda r: r, [0.0, 0.0], cov, np.random.default_rng(3), 20000)
    np.testing.assert_allclose(mc.covariance, cov, atol=0.05)


def test_monte_carlo_flags_failed_samples() -> None:
    f = lambda rows: np.where(rows > 1.0, np.nan, rows)  # noqa: E731
    mc = unc.monte_carlo(f, [0.0], [1.0], np.random.default_rng(0), 10000)
    assert 0.13 < 1 - mc.valid_fraction < 0.19          # P(x > 1) = 0.159
    assert np.all(np.isnan(mc.samples[~mc.valid]))


def test_calibrated_covariance_gaussian_recovers_covariance() -> None:
    rng = np.random.default_rng(11)
    cov = np.array([[4.0, 1.2, 0.1], [1.2, 1.0, 0.0], [0.1, 0.0, 0.25]])
    d = rng.multivariate_normal(np.zeros(3), cov, size=20000)
    cal, scale = unc.calibrated_covariance(d, 0.95)
    assert unc.containment_fraction(d, cal) == pytest.approx(0.95, abs=0.002)
    # trimming then rescaling recovers a Gaussian's covariance
    np.testing.assert_allclose(np.sqrt(np.diag(cal)), np.sqrt(np.diag(cov)), rtol=0.05)


def test_calibrated_covariance_counts_invalid_samples_as_outside() -> None:
    rng = np.random.default_rng(2)
    d = rng.normal(size=(10000, 2))
    d[:300] = np.nan                                    # 3 % invalid
    cal, _ = unc.calibrated_covariance(d, 0.95)
    valid = np.all(np.isfinite(d), axis=1)
    inside = unc.contains(d[valid], cal).sum() / len(d)
    assert inside == pytest.approx(0.95, abs=0.002)
    d[:600] = np.nan                                    # 6 % invalid: unbounded
    with pytest.raises(ValueError):
        unc.calibrated_covariance(d, 0.95)


def test_calibrated_covariance_heavy_tail_is_tighter_than_sample_covariance() -> None:
    # 1/x of a normal near zero: the sample variance is dominated by a few samples
    rng = np.random.default_rng(5)
    x = 3.0 + rng.normal(size=(20000, 1))
    d = 1.0 / x - 1.0 / 3.0
    cal, _ = unc.calibrated_covariance(d, 0.95)
    assert np.mean(np.abs(d[:, 0]) <= 1.96 * math.sqrt(cal[0, 0])) == pytest.approx(0.95,
                                                                                   abs=0.003)
    assert cal[0, 0] < 0.01 * np.var(d)       # the sample variance is ruled by a few samples


def test_chi2_quantiles() -> None:
    from scipy.stats import chi2

    assert unc.CHI2_95_2DOF == pytest.approx(5.991, abs=1e-3)
    assert unc.CHI2_95_3DOF == pytest.approx(7.815, abs=1e-3)
    for dof in (1, 2, 3):
        assert unc.chi2_quantile(0.95, dof) == pytest.approx(chi2.ppf(0.95, dof), rel=1e-12)
    assert unc.chi2_quantile(0.99, 2) == pytest.approx(chi2.ppf(0.99, 2), rel=1e-12)


def test_error_ellipse_axis_aligned() -> None:
    e = unc.error_ellipse(np.diag([4.0, 1.0]))            # east sigma 2, north sigma 1
    assert e.semi_major_m == pytest.approx(2.0 * math.sqrt(5.991464547107979))
    assert e.semi_minor_m == pytest.approx(math.sqrt(5.991464547107979))
    assert e.orientation_deg == pytest.approx(90.0)       # major axis points east
    e = unc.error_ellipse(np.diag([1.0, 9.0]))
    assert e.orientation_deg == pytest.approx(0.0)        # north
    assert unc.error_ellipse(np.eye(2)).orientation_deg == 0.0


@SETTINGS
@given(st.floats(0.0, 179.9), st.floats(0.1, 10), st.floats(0.01, 1.0))
def test_error_ellipse_orientation_clockwise_from_north(bearing: float, major: float,
                                                        ratio: float) -> None:
    minor = major * ratio
    t = math.radians(bearing)
    u = np.array([math.sin(t), math.cos(t)])            # unit vector at `bearing` (E, N)
    w = np.array([math.cos(t), -math.sin(t)])
    cov = major**2 * np.outer(u, u) + minor**2 * np.outer(w, w)
    e = unc.error_ellipse(cov)
    k = math.sqrt(unc.CHI2_95_2DOF)
    assert e.semi_major_m == pytest.approx(k * major, rel=1e-9)
    assert e.semi_minor_m == pytest.approx(k * minor, rel=1e-6)
    if ratio < 0.99:
        diff = (e.orientation_deg - bearing + 90.0) % 180.0 - 90.0
        assert abs(diff) < 1e-6
    assert 0.0 <= e.orientation_deg < 180.0
    # points just inside / outside the ends of both axes
    ends = np.array([u * e.semi_major_m, w * e.semi_minor_m])
    assert np.all(unc.ellipse_contains(e, ends * 0.999))
    assert not np.any(unc.ellipse_contains(e, ends * 1.001))


def test_ellipse_contains_95_percent_of_gaussian_samples() -> None:
    rng = np.random.default_rng(4)
    cov = np.array([[3.0, -1.5], [-1.5, 2.0]])
    d = rng.multivariate_normal([0.0, 0.0], cov, size=40000)
    frac = float(np.mean(unc.ellipse_contains(unc.error_ellipse(cov), d)))
    assert frac == pytest.approx(0.95, abs=0.004)


def test_nees_and_containment_of_consistent_errors() -> None:
    rng = np.random.default_rng(9)
    cov = np.array([[2.0, 0.3, 0.0], [0.3, 1.0, 0.2], [0.0, 0.2, 0.5]])
    e = rng.multivariate_normal(np.zeros(3), cov, size=20000)
    assert np.mean(unc.nees(e, cov)) == pytest.approx(3.0, rel=0.03)
    per_trial = np.repeat(cov[None], len(e), axis=0)
    np.testing.assert_allclose(unc.nees(e, per_trial), unc.nees(e, cov))
    assert unc.containment_fraction(e, cov) == pytest.approx(0.95, abs=0.005)
    # an overconfident covariance fails the check
    assert unc.containment_fraction(e, cov / 4.0) < 0.6
