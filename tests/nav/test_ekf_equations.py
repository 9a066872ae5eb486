"""NavFilter's predict and updates are the textbook EKF equations.

The filter computes them in closed form for speed (replay re-runs it on every logged
sample): Q from its nonzero entries, S^-1 for 1x1 and 2x2 by hand, the gate's P H^T reused.
Here each step is recomputed independently from the filter's own state before the step,
in the plain dense form (F P F^T + Q; K = P H^T inv(H P H^T + R); x + K y; the Joseph
covariance (I - K H) P (I - K H)^T + K R K^T), and must agree to float rounding.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nav.ekf import BE, BN, DIM_X, DTH, DU, TH, NavFilter, X, Y, motion_model, odometry_model
from nav.frames import wrap_angle_rad
from nav.nav_config import nav_config_from
from nav.samples import PoseEstimate
from tests.nav.nav_scenario import drive

CONFIG = nav_config_from({"ekf": {"gps": {"bias_variance_fraction": 0.3}}}).ekf
RTOL = 1e-11


def _driven_filter() -> tuple[NavFilter, list]:
    """A filter after 4 s of the synthetic drive (a full, correlated covariance), and the
    drive's next samples."""
    scenario = drive(seed=11, duration_s=6.0, odometry_scale=(0.02, -0.03))
    f = NavFilter(CONFIG, PoseEstimate(0.0, 0.0, 0.0, 0.3,
                                       np.diag([0.3 ** 2, 0.3 ** 2, math.radians(2.0) ** 2])))
    samples = scenario.samples
    for s in samples[:200]:
        f.update_odometry(s.step)
        if s.compass is not None:
            f.update_compass(s.compass)
        if s.gps is not None:
            f.update_gps(s.gps[0], s.gps[1], s.t_s, s.gps[2], s.gps[3])
    return f, samples[200:]


def _joseph(x, p, y, h, r):
    s = h @ p @ h.T + r
    k = p @ h.T @ np.linalg.inv(s)
    x_new = x + k @ y
    i_kh = np.eye(DIM_X) - k @ h
    p_new = i_kh @ p @ i_kh.T + k @ r @ k.T
    return x_new, 0.5 * (p_new + p_new.T)


def _close(actual: np.ndarray, expected: np.ndarray) -> None:
    scale = max(1.0, float(np.max(np.abs(expected))))
    np.testing.assert_allclose(actual, expected, rtol=0.0, atol=RTOL * scale)


def test_predict_is_f_p_ft_plus_q() -> None:
    f, _ = _driven_filter()
    x0, p0 = f.state, f.covariance
    t1 = f.t_s + 0.5 * CONFIG.max_predict_step_s  # one sub-step
    dt = t1 - f.t_s
    big_f, q = f._transition(dt)
    assert np.count_nonzero(q) > 20 and np.array_equal(q, q.T)
    f.predict_to(t1)
    phi = math.exp(-dt / CONFIG.gps.bias_tau_s)
    np.testing.assert_array_equal(f.state, motion_model(x0, dt, phi))
    p = big_f @ p0 @ big_f.T + q
    _close(f.covariance, 0.5 * (p + p.T))


def test_compass_update_is_the_joseph_form() -> None:
    f, samples = _driven_filter()
    reading = next(s.compass for s in samples if s.compass is not None)
    f.predict_to(reading.t_s)
    x0, p0 = f.state, f.covariance
    h = np.zeros((1, DIM_X))
    h[0, TH] = 1.0
    r = np.array([[math.radians(CONFIG.sigma_compass_deg) ** 2]])
    y = np.array([wrap_angle_rad(f.compass_yaw_rad(reading) - x0[TH])])
    decision = f.update_compass(reading)
    assert decision.accepted and decision.reason == "accepted"
    d_expected = math.sqrt(float(y @ np.linalg.inv(h @ p0 @ h.T + r) @ y))
    assert decision.mahalanobis == pytest.approx(d_expected, rel=1e-12)
    x, p = _joseph(x0, p0, y, h, r)
    x[TH] = wrap_angle_rad(x[TH])
    _close(f.state, x)
    _close(f.covariance, p)


def test_gps_update_is_the_joseph_form() -> None:
    f, samples = _driven_filter()
    s = next(s for s in samples if s.gps is not None)
    f.predict_to(s.t_s)
    x0, p0 = f.state, f.covariance
    e, n, sigma_e, sigma_n = s.gps
    frac = CONFIG.gps.bias_variance_fraction
    h = np.zeros((2, DIM_X))
    h[0, X] = h[0, BE] = h[1, Y] = h[1, BN] = 1.0
    r = np.diag([(1 - frac) * sigma_e ** 2, (1 - frac) * sigma_n ** 2])
    y = np.array([e, n]) - h @ x0
    decision = f.update_gps(e, n, s.t_s, sigma_e, sigma_n)
    assert decision.accepted and decision.reason == "accepted"
    d_expected = math.sqrt(float(y @ np.linalg.inv(h @ p0 @ h.T + r) @ y))
    assert decision.mahalanobis == pytest.approx(d_expected, rel=1e-12)
    x, p = _joseph(x0, p0, y, h, r)
    _close(f.state, x)
    _close(f.covariance, p)


def test_odometry_update_is_the_joseph_form_then_du_restarts() -> None:
    f, samples = _driven_filter()
    step = samples[0].step
    f.predict_to(step.t_s)
    x0, p0 = f.state, f.covariance
    # The step follows the last one: the aligned form, du and dtheta measured directly.
    hx, h = odometry_model(x0, step.dt_s, aligned=True)
    r = f._odometry_noise(step, aligned=True) + np.diag([1e-10, 1e-10])
    y = np.array([step.d_center_m, step.d_theta_rad]) - hx
    f.update_odometry(step)
    x, p = _joseph(x0, p0, y, h, r)
    x[TH] = wrap_angle_rad(x[TH])
    x[[DU, DTH]] = 0.0
    p[[DU, DTH], :] = 0.0
    p[:, [DU, DTH]] = 0.0
    _close(f.state, x)
    _close(f.covariance, p)


def test_the_comparison_can_fail() -> None:
    # A slip of 1e-9 in one entry of Q (a pair, keeping it symmetric) is caught.
    f, samples = _driven_filter()
    t1 = f.t_s + 0.5 * CONFIG.max_predict_step_s
    big_f, q = f._transition(t1 - f.t_s)
    p0 = f.covariance
    f.predict_to(t1)
    _close(f.covariance, 0.5 * (big_f @ p0 @ big_f.T + q + (big_f @ p0 @ big_f.T + q).T))
    q_slip = q.copy()
    q_slip[X, TH] += 1e-9
    q_slip[TH, X] += 1e-9
    with pytest.raises(AssertionError):
        _close(f.covariance, big_f @ p0 @ big_f.T + q_slip)
